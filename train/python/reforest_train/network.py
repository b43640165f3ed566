"""The policy network, in plain JAX (parameters are a dict of arrays).

camera [B,1,16,16] -> per-pixel 1x1 convolution to C channels, ReLU -> 2x2 average pool
-> C*64 -> dense 64, ReLU; concat with the vector [B,30] -> dense H, ReLU -> dense H, ReLU (shared trunk)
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


# The per-pixel layer starts as ramps relu(w * (v - t)) at thresholds t spread over the grey
# scale, half rising and half falling, so the layers above can tell canopy from grass from
# bare ground pixel by pixel. A dense layer on pooled raw greys cannot: one canopy pixel moves
# a pooled value by less than the texture of the grass around it, and the first policies
# trained without this layer learned to drop at a distance from the station instead of where
# the camera shows trees (train/runs/README.md).
RAMP_SLOPE = 6.0


def _pixel_ramps(channels):
    t = jnp.linspace(0.1, 0.9, channels)
    w = jnp.where(jnp.arange(channels) % 2 == 0, -RAMP_SLOPE, RAMP_SLOPE).astype(jnp.float32)
    return {"w": w, "b": (-w * t).astype(jnp.float32)}


def init(key, hidden=128, camera_pool=2, pixel_channels=8):
    """camera_pool: 2 averages 2x2 blocks of the per-pixel features; 1 keeps every pixel.
    pixel_channels: channels of the per-pixel layer (0 = none, the raw greys are pooled)."""
    ks = jax.random.split(key, 6)
    per_pixel = max(pixel_channels, 1)
    params = {
        "cam": _dense(ks[0], per_pixel * CAMERA_PIXELS // camera_pool ** 2, 64, jnp.sqrt(2.0)),
        "h1": _dense(ks[1], 64 + 30, hidden, jnp.sqrt(2.0)),
        "h2": _dense(ks[2], hidden, hidden, jnp.sqrt(2.0)),
        "mu": _dense(ks[3], hidden, 3, 0.01),
        "logits": _rare_actions(_dense(ks[4], hidden, 4, 0.01)),
        "value": _dense(ks[5], hidden, 1, 1.0),
        "log_std": jnp.zeros((3,), jnp.float32),  # std 1, as ML-Agents initialises it
    }
    if pixel_channels > 0:
        params["pix"] = _pixel_ramps(pixel_channels)
    return params


def pixel_channels(params):
    """Channels of the per-pixel layer; 0 when the model has none."""
    return params["pix"]["w"].shape[0] if "pix" in params else 0


def camera_pool(params):
    """The pooling factor the camera layer was built for, read from its weights' shape."""
    per_pixel = CAMERA_PIXELS * max(pixel_channels(params), 1)
    return {per_pixel: 1, per_pixel // 4: 2}[params["cam"]["w"].shape[0]]


def pixels(params, camera):
    """[B,1,16,16] -> [B,C,16,16]: the per-pixel layer (a 1x1 convolution, ReLU), or the
    camera itself when the model has none."""
    if "pix" not in params:
        return camera
    w, b = params["pix"]["w"], params["pix"]["b"]
    return jax.nn.relu(camera * w[None, :, None, None] + b[None, :, None, None])


def pool(x, k):
    """[B,C,16,16] -> [B,C*256/k^2]: k x k average pooling, then flattening channel-major
    and row-major (as ONNX's Flatten does)."""
    b, c, side = x.shape[0], x.shape[1], 16 // k
    x = x.reshape(b, c, side, k, side, k).mean(axis=(3, 5))
    return x.reshape(b, c * side * side)


def trunk(params, camera, vector):
    x = pool(pixels(params, camera), camera_pool(params))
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
