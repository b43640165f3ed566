"""The policy network, in plain JAX (parameters are a dict of arrays).

camera [B,1,16,16] -> 2x2 average pool -> 64 -> dense 64, ReLU
concat with the vector [B,30] -> dense H, ReLU -> dense H, ReLU (shared trunk)
heads: continuous mean mu [B,3] with a learned log-std [3]; discrete logits [B,4] (two
branches of two); value [B].

ML-Agents' action convention: a continuous sample u ~ N(mu, std) is sent as clip(u,-3,3)/3,
the deterministic action as clip(mu,-3,3)/3. The ONNX export (export.py) writes the same graph.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

CAMERA_PIXELS = 256  # 16 x 16


def _dense(key, fan_in, fan_out, scale=1.0):
    w = jax.random.normal(key, (fan_in, fan_out), jnp.float32) * (scale / jnp.sqrt(fan_in))
    return {"w": w, "b": jnp.zeros((fan_out,), jnp.float32)}


# Initial log-odds of "do it" for the two discrete actions. A drop at even odds empties the
# seed within two steps of every take-off, next to the pad where no drop is worth anything,
# and no drone ever carries a seed to the forest to find out what a drop is worth. Starting
# rare (about 1 step in 150 for a drop, 1 in 20 for a save) lets exploration reach the forest
# edge with the seed still on board. It is a prior on the policy, not a change to the reward.
RARE_DROP_LOGIT = -5.0
RARE_SAVE_LOGIT = -3.0


def _rare_actions(layer):
    layer["b"] = jnp.array([0.0, RARE_DROP_LOGIT, 0.0, RARE_SAVE_LOGIT], jnp.float32)
    return layer


def init(key, hidden=128, camera_pool=2):
    """camera_pool: 2 averages 2x2 blocks of the camera first; 1 keeps every pixel (tried for
    cloning the scripted pilot's per-pixel tests: no better, and slower)."""
    ks = jax.random.split(key, 6)
    return {
        "cam": _dense(ks[0], CAMERA_PIXELS // camera_pool ** 2, 64, jnp.sqrt(2.0)),
        "h1": _dense(ks[1], 64 + 30, hidden, jnp.sqrt(2.0)),
        "h2": _dense(ks[2], hidden, hidden, jnp.sqrt(2.0)),
        "mu": _dense(ks[3], hidden, 3, 0.01),
        "logits": _rare_actions(_dense(ks[4], hidden, 4, 0.01)),
        "value": _dense(ks[5], hidden, 1, 1.0),
        "log_std": jnp.zeros((3,), jnp.float32),  # std 1, as ML-Agents initialises it
    }


def camera_pool(params):
    """The pooling factor the camera layer was built for, read from its weights' shape."""
    return {CAMERA_PIXELS: 1, CAMERA_PIXELS // 4: 2}[params["cam"]["w"].shape[0]]


def pool(camera, k):
    """[B,1,16,16] -> [B,256/k^2]: k x k average pooling, then row-major flatten (as ONNX does)."""
    b, side = camera.shape[0], 16 // k
    x = camera.reshape(b, side, k, side, k).mean(axis=(2, 4))
    return x.reshape(b, side * side)


def trunk(params, camera, vector):
    x = pool(camera, camera_pool(params))
    c = jax.nn.relu(x @ params["cam"]["w"] + params["cam"]["b"])
    x = jnp.concatenate([c, vector], axis=1)
    x = jax.nn.relu(x @ params["h1"]["w"] + params["h1"]["b"])
    return jax.nn.relu(x @ params["h2"]["w"] + params["h2"]["b"])


def forward(params, camera, vector):
    """Returns (mu [B,3], logits [B,4], value [B])."""
    h = trunk(params, camera, vector)
    mu = h @ params["mu"]["w"] + params["mu"]["b"]
    logits = h @ params["logits"]["w"] + params["logits"]["b"]
    value = (h @ params["value"]["w"] + params["value"]["b"])[:, 0]
    return mu, logits, value


def deterministic(params, camera, vector):
    """What the exported model's deterministic outputs are: (continuous [B,3], discrete [B,2])."""
    mu, logits, _ = forward(params, camera, vector)
    cont = jnp.clip(mu, -3.0, 3.0) / 3.0
    disc = jnp.stack([jnp.argmax(logits[:, 0:2], axis=1), jnp.argmax(logits[:, 2:4], axis=1)], 1)
    return cont, disc
