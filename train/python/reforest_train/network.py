"""The policy network, in plain JAX (parameters are a dict of arrays).

camera [B,1,16,16] -> fixed per-pixel ramps (1x1 convolution to 6 channels, ReLU; not trained)
-> 2x2 average pool -> 6*64 -> dense 64, ReLU; concat with the vector -> dense H, ReLU
-> dense H, ReLU (shared trunk)

The vector is `paper-v1`'s [B,30] as it is, or `paper-v2`'s [B,48] read by message passing:
the own features of both frames [B,24] go to the trunk as they are; each neighbour message
slot [present, forward, right, up] goes through one shared encoder (dense 4 -> 16, ReLU),
times its presence flag, and the slots of a frame are summed (a permutation-invariant pooling:
who is nearest does not matter, what they say does), [B, 2 frames x 16]. Parameters with a
"msg" layer are `paper-v2`'s.
heads: continuous mean mu [B,3] with a learned log-std [3]; discrete logits [B,4] (two
branches of two); value [B].

Optionally (``init(normalize=True)``, ML-Agents' ``network_settings.normalize``) the own
features (`paper-v1`'s whole vector, `paper-v2`'s 24 own features) are standardised by
running statistics before the trunk: ``(x - mean) / std``, the "norm" parameters, which PPO
sets from what the rollouts saw (ppo.py) and no gradient moves. Not clipped, so that the
export folds them into the first trunk layer's weights exactly (``fold_norm``).

ML-Agents' action convention: a continuous sample u ~ N(mu, std) is sent as clip(u,-3,3)/3,
the deterministic action as clip(mu,-3,3)/3. The ONNX export (export.py) writes the same graph.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import observation as ob
from .observation import CAMERA_PIXELS, CAMERA_SHAPE, V2_LAYOUT

CAMERA_SIDE = CAMERA_SHAPE[1]  # the camera is square, row-major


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


# Initial mean of the forward action, before ML-Agents' clip(u, -3, 3) / 3: 1.5 flies at half
# speed (5 m/s) from the first update. Gaussian actions of mean 0 are white noise at 10
# decisions a second, so a drone from scratch jitters in place near the pad, where no drop pays
# (no planting within 25 m of the station), until the battery RTL: it never carries a seed to
# the forest to find out what a drop is worth. Flying forward with random turns reaches the
# forest edge within a minute. Like the rare-action logits, a prior on the policy, not a
# change to the reward; PPO moves it where it pays.
FORWARD_PRIOR = 1.5


def _forward_prior(layer):
    layer["b"] = jnp.array([FORWARD_PRIOR, 0.0, 0.0], jnp.float32)
    return layer


def _rare_actions(layer):
    layer["b"] = jnp.array([0.0, RARE_DROP_LOGIT, 0.0, RARE_SAVE_LOGIT], jnp.float32)
    return layer


# The per-pixel layer: fixed ramps relu(w * (v - t)), falling and rising by turns, with knots
# t placed on the camera's grey scale (sim/src/camera.rs: off-map 0, canopy 0.18, grass 0.5,
# bare 0.8, pad 1, all shaded): at the off-map edge, three around the canopy/grass boundary
# where shaded canopy and mixed edge pixels fall, at the grass/bare boundary and below the
# pad. The layers above are linear after the pooling, so they can weigh any piecewise-linear
# function of each pixel's grey with those knots, such as "this pixel is canopy", and count
# it over a block. A dense layer on pooled raw greys cannot: one canopy pixel moves a pooled
# value by less than the texture of the grass around it. Clones of the scripted baseline,
# scored on seeds 100-102 (train/runs/README.md): raw greys 59 per drone, 55% of drops paying;
# these ramps 96 and 86%; four knots at the class boundaries only 56 and 50%; eight learned
# ramps 101 and 85%, but learning them triples the update's time on 2 cores.
RAMP_KNOTS = (0.09, 0.26, 0.34, 0.42, 0.65, 0.9)
RAMP_SLOPE = 6.0


def _pixel_ramps():
    t = jnp.asarray(RAMP_KNOTS, jnp.float32)
    w = jnp.where(jnp.arange(len(RAMP_KNOTS)) % 2 == 0, -RAMP_SLOPE, RAMP_SLOPE).astype(jnp.float32)
    return {"w": w, "b": -w * t}


# `paper-v2`'s message encoder: features per message after the shared dense layer.
MESSAGE_ENCODING = 16


def trunk_vector_len(layout):
    """Width of what the vector part gives the trunk under ``layout``."""
    if layout == V2_LAYOUT:
        return ob.FRAME_STACK * (ob.V2_OWN_FEATURES + MESSAGE_ENCODING)
    return ob.vector_len(layout)


def own_len(layout):
    """How many of the vector's features reach the trunk as they are (the ones a normaliser
    standardises): `paper-v1`'s all, `paper-v2`'s own features of both frames."""
    return len(ob.V2_OWN) if layout == V2_LAYOUT else ob.vector_len(layout)


def own_features(vector, layout):
    """The features of `vector` [B,L] that reach the trunk as they are (``own_len`` of them)."""
    return vector[:, ob.V2_OWN] if layout == V2_LAYOUT else vector


def init(key, hidden=128, camera_pool=2, pixel_ramps=True, layout=ob.LAYOUT, normalize=False):
    """camera_pool: 2 averages 2x2 blocks of the per-pixel features; 1 keeps every pixel.
    pixel_ramps: the fixed per-pixel layer first (False: the raw greys are pooled, as the
    first bundled models did). layout: the vector observation's, `paper-v1` or `paper-v2`.
    normalize: standardise the own features first (mean 0, std 1 until PPO sets them)."""
    ks = jax.random.split(key, 7)
    per_pixel = len(RAMP_KNOTS) if pixel_ramps else 1
    params = {
        "cam": _dense(ks[0], per_pixel * CAMERA_PIXELS // camera_pool ** 2, 64, jnp.sqrt(2.0)),
        "h1": _dense(ks[1], 64 + trunk_vector_len(layout), hidden, jnp.sqrt(2.0)),
        "h2": _dense(ks[2], hidden, hidden, jnp.sqrt(2.0)),
        "mu": _forward_prior(_dense(ks[3], hidden, 3, 0.01)),
        "logits": _rare_actions(_dense(ks[4], hidden, 4, 0.01)),
        "value": _dense(ks[5], hidden, 1, 1.0),
        "log_std": jnp.zeros((3,), jnp.float32),  # std 1, as ML-Agents initialises it
    }
    if pixel_ramps:
        params["pix"] = _pixel_ramps()
    if layout == V2_LAYOUT:
        params["msg"] = _dense(ks[6], ob.V2_MESSAGE_FEATURES, MESSAGE_ENCODING, jnp.sqrt(2.0))
    if normalize:
        n = own_len(layout)
        params["norm"] = {"mean": jnp.zeros((n,), jnp.float32), "std": jnp.ones((n,), jnp.float32)}
    return params


def fold_norm(params):
    """The same function without "norm": the standardisation folded into the first trunk
    layer, whose rows after the camera's features read the own features (W' = W / std,
    b' = b - (mean / std) W). What the export writes."""
    if "norm" not in params:
        return params
    mean, std = params["norm"]["mean"], params["norm"]["std"]
    w, b = params["h1"]["w"], params["h1"]["b"]
    cam = params["cam"]["w"].shape[1]  # the camera features come first
    rows = slice(cam, cam + mean.shape[0])
    own = w[rows] / std[:, None]
    folded = {k: v for k, v in params.items() if k != "norm"}
    folded["h1"] = {"w": w.at[rows].set(own), "b": b - (mean @ own)}
    return folded


def layout(params):
    """The observation layout the parameters read: `paper-v2` when they have a message encoder."""
    return V2_LAYOUT if "msg" in params else ob.LAYOUT


def vector_len(params):
    """Length of the vector observation the parameters read."""
    return ob.vector_len(layout(params))


def messages(params, vector):
    """`paper-v2` [B,48] -> [B, 2 x MESSAGE_ENCODING]: every present message through the
    shared encoder, summed over the slots of each frame (oldest frame first)."""
    m = vector[:, ob.V2_SLOTS].reshape(vector.shape[0], ob.FRAME_STACK, ob.V2_MESSAGES,
                                       ob.V2_MESSAGE_FEATURES)
    present = vector[:, ob.V2_PRESENT].reshape(vector.shape[0], ob.FRAME_STACK, ob.V2_MESSAGES, 1)
    h = jax.nn.relu(m @ params["msg"]["w"] + params["msg"]["b"]) * present
    return h.sum(axis=2).reshape(vector.shape[0], -1)


def trunk_vector(params, vector):
    """What the trunk reads of the vector: `paper-v1`'s as it is; `paper-v2`'s own features and
    its pooled messages. The own features standardised first when the model normalises."""
    own = own_features(vector, layout(params))
    if "norm" in params:
        norm = jax.lax.stop_gradient(params["norm"])
        own = (own - norm["mean"]) / norm["std"]
    if "msg" not in params:
        return own
    return jnp.concatenate([own, messages(params, vector)], axis=1)


def pixel_channels(params):
    """Channels of the per-pixel layer; 0 when the model has none."""
    return params["pix"]["w"].shape[0] if "pix" in params else 0


def camera_pool(params):
    """The pooling factor the camera layer was built for, read from its weights' shape."""
    per_pixel = CAMERA_PIXELS * max(pixel_channels(params), 1)
    return {per_pixel: 1, per_pixel // 4: 2}[feature_size(params)]


def pixels(params, camera):
    """[B,1,16,16] -> [B,C,256]: the per-pixel layer (a 1x1 convolution, ReLU), or the camera
    itself, flattened, when the model has none. `camera_features` keeps it from training."""
    x = camera.reshape(camera.shape[0], 1, CAMERA_PIXELS)
    if "pix" not in params:
        return x
    w, b = params["pix"]["w"][None, :, None], params["pix"]["b"][None, :, None]
    return jax.nn.relu(x * w + b)


def pool(x, k):
    """[B,C,256] -> [B,C*256/k^2]: k x k average pooling of each channel, then flattening
    channel-major and row-major (as ONNX's AveragePool and Flatten do). Written as a sum of
    k^2 strided slices, which XLA fuses into one pass: on 2 CPU cores three times faster than
    a pooling matrix (whose product is almost all zeros) and than a reshaped mean."""
    if k == 1:
        return x.reshape(x.shape[0], -1)
    img = x.reshape(x.shape[0], x.shape[1], CAMERA_SIDE, CAMERA_SIDE)
    total = sum(img[:, :, r::k, c::k] for r in range(k) for c in range(k))
    return (total * (1.0 / (k * k))).reshape(x.shape[0], -1)


def feature_size(params):
    """Length of `camera_features`: the first trained layer's input."""
    return params["cam"]["w"].shape[0]


def camera_features(params, camera):
    """[B,1,16,16] -> [B, C*256/k^2]: the camera's path up to the first trained layer (the
    fixed per-pixel ramps, the pooling). Nothing in it is trained, so PPO computes it once per
    observation, in the rollout, rather than again in every epoch of the update."""
    return jax.lax.stop_gradient(pool(pixels(params, camera), camera_pool(params)))


def forward_features(params, features, vector):
    """`forward` from `camera_features`: returns (mu [B,3], logits [B,4], value [B])."""
    c = jax.nn.relu(features @ params["cam"]["w"] + params["cam"]["b"])
    x = jnp.concatenate([c, trunk_vector(params, vector)], axis=1)
    x = jax.nn.relu(x @ params["h1"]["w"] + params["h1"]["b"])
    h = jax.nn.relu(x @ params["h2"]["w"] + params["h2"]["b"])
    mu = h @ params["mu"]["w"] + params["mu"]["b"]
    logits = h @ params["logits"]["w"] + params["logits"]["b"]
    value = (h @ params["value"]["w"] + params["value"]["b"])[:, 0]
    return mu, logits, value


def forward(params, camera, vector):
    """Returns (mu [B,3], logits [B,4], value [B])."""
    return forward_features(params, camera_features(params, camera), vector)


def deterministic(params, camera, vector):
    """What the exported model's deterministic outputs are: (continuous [B,3], discrete [B,2])."""
    mu, logits, _ = forward(params, camera, vector)
    cont = jnp.clip(mu, -3.0, 3.0) / 3.0
    disc = jnp.stack([jnp.argmax(logits[:, 0:2], axis=1), jnp.argmax(logits[:, 2:4], axis=1)], 1)
    return cont, disc
