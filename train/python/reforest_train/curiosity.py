"""An intrinsic curiosity reward (random network distillation), for training only.

The paper trains with ML-Agents' curiosity signal (strength 0.1 beside the extrinsic 0.9;
encoding size 256). This is the simpler RND form of the same idea: a fixed random network
embeds each observation (the pooled camera and the vector, normalised by running statistics);
a predictor learns to match it; the prediction error is large on observations unlike those
seen before. Drones that fly somewhere new are paid a little for it, which is what gets them
far enough from the pad to find the forest edge. It never reaches the exported policy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import network
from .observation import VECTOR_LEN

#: The camera's features (2x2 pooled greys) beside the vector's.
CAMERA_FEATURES = network.CAMERA_PIXELS // 4


def _mlp(key, sizes):
    ks = jax.random.split(key, len(sizes) - 1)
    return [{"w": jax.random.normal(k, (a, b)) * jnp.sqrt(2.0 / a), "b": jnp.zeros((b,))}
            for k, a, b in zip(ks, sizes[:-1], sizes[1:])]


def _apply(layers, x):
    for i, l in enumerate(layers):
        x = x @ l["w"] + l["b"]
        if i < len(layers) - 1:
            x = jax.nn.relu(x)
    return x


def features(camera, vector):
    return jnp.concatenate([network.pool(camera.reshape(camera.shape[0], 1, -1), 2), vector], axis=1)


class Curiosity:
    def __init__(self, key, encoding=256, lr=3e-4, vector_len=VECTOR_LEN):
        width = CAMERA_FEATURES + vector_len
        k1, k2 = jax.random.split(key)
        self.target = _mlp(k1, [width, encoding, encoding])
        self.predictor = _mlp(k2, [width, encoding, encoding, encoding])
        self.tx = optax.adam(lr)
        self.opt = self.tx.init(self.predictor)
        self.mean = np.zeros(width, np.float32)
        self.var = np.ones(width, np.float32)
        self.count = 1e-4
        self.ret_var, self.ret_count = 1.0, 1e-4

        def err(pred, target, x):
            return ((_apply(pred, x) - _apply(target, x)) ** 2).mean(axis=1)

        self._err = jax.jit(err)

        def loss(pred, target, x):
            return err(pred, target, x).mean()

        @jax.jit
        def step(pred, opt, target, x):
            l, g = jax.value_and_grad(loss)(pred, target, x)
            u, opt = self.tx.update(g, opt, pred)
            return optax.apply_updates(pred, u), opt, l

        self._step = step

    def state(self):
        """What `load` needs to go on (numpy values)."""
        as_np = lambda tree: jax.tree_util.tree_map(np.asarray, tree)
        return {"target": as_np(self.target), "predictor": as_np(self.predictor),
                "opt": as_np(self.opt), "mean": self.mean, "var": self.var, "count": self.count,
                "ret_var": self.ret_var, "ret_count": self.ret_count}

    def load(self, state):
        as_jnp = lambda tree: jax.tree_util.tree_map(jnp.asarray, tree)
        self.target, self.predictor = as_jnp(state["target"]), as_jnp(state["predictor"])
        self.opt = as_jnp(state["opt"])
        self.mean, self.var, self.count = state["mean"], state["var"], state["count"]
        self.ret_var, self.ret_count = state["ret_var"], state["ret_count"]

    def _norm(self, f):
        return np.clip((f - self.mean) / np.sqrt(self.var + 1e-8), -5, 5).astype(np.float32)

    def observe_stats(self, f):
        """Running mean and variance of the features (Welford over batches)."""
        b_mean, b_var, b = f.mean(0), f.var(0), f.shape[0]
        delta, tot = b_mean - self.mean, self.count + b
        self.mean = self.mean + delta * b / tot
        self.var = (self.var * self.count + b_var * b + delta ** 2 * self.count * b / tot) / tot
        self.count = tot

    def reward(self, camera, vector):
        """Intrinsic reward per observation, unscaled."""
        f = np.asarray(features(jnp.asarray(camera), jnp.asarray(vector)))
        return np.asarray(self._err(self.predictor, self.target, jnp.asarray(self._norm(f))))

    def normalise(self, r_int):
        """Divides by the running std of the intrinsic rewards."""
        b_var, b = float(r_int.var()), r_int.size
        tot = self.ret_count + b
        self.ret_var = (self.ret_var * self.ret_count + b_var * b) / tot
        self.ret_count = tot
        return r_int / np.sqrt(self.ret_var + 1e-8)

    def train(self, camera, vector, rng, minibatch=1024):
        """Fits the predictor to these observations (statistics already observed)."""
        f = np.asarray(features(jnp.asarray(camera), jnp.asarray(vector)))
        x = self._norm(f)
        idx = rng.permutation(len(x))
        loss = 0.0
        for s in range(0, len(x) - minibatch + 1, minibatch):
            self.predictor, self.opt, loss = self._step(self.predictor, self.opt, self.target,
                                                        jnp.asarray(x[idx[s:s + minibatch]]))
        return float(loss)
