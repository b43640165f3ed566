"""Behaviour cloning from the scripted baseline, to warm-start PPO.

PPO from scratch never carries a seed to the forest in our world (see train/runs/). The
scripted baseline does, from the same observations. Cloning it first gives PPO a policy that
already plants, which it can then improve on: a warm start, not a change to the reward.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import network


def collect(env, steps):
    """Runs the teacher for `steps` env steps; returns arrays of observations and actions."""
    camera, vector = env.reset()
    cams, vecs, conts, discs = [], [], [], []
    for _ in range(steps):
        c, d = env.scripted_actions()
        cams.append(camera)
        vecs.append(vector)
        conts.append(c)
        discs.append(d)
        camera, vector, *_ = env.step(c, d)
    cat = lambda xs: np.concatenate(xs, axis=0)
    return cat(cams), cat(vecs), cat(conts), cat(discs)


def fit(params, data, epochs=4, minibatch=1024, lr=1e-3, seed=0, log=print):
    """Fits mu to the teacher's continuous actions (as ML-Agents' pre-clip units, 3 x action)
    and the logits to its discrete choices."""
    camera, vector, cont, disc = data
    tx = optax.adam(lr)
    opt = tx.init(params)

    def loss_fn(p, cam, vec, c, d):
        mu, logits, _ = network.forward(p, cam, vec)
        mse = ((mu - 3.0 * c) ** 2).mean()
        ce = 0.0
        for i, (lo, hi) in enumerate(((0, 2), (2, 4))):
            lp = jax.nn.log_softmax(logits[:, lo:hi])
            ce = ce - jnp.take_along_axis(lp, d[:, i:i + 1], 1).mean()
        return mse + ce

    @jax.jit
    def step(p, o, cam, vec, c, d):
        l, g = jax.value_and_grad(loss_fn)(p, cam, vec, c, d)
        u, o = tx.update(g, o, p)
        return optax.apply_updates(p, u), o, l

    rng = np.random.default_rng(seed)
    n = len(camera)
    for e in range(epochs):
        idx = rng.permutation(n)
        total, count = 0.0, 0
        for s in range(0, n - minibatch + 1, minibatch):
            j = idx[s:s + minibatch]
            params, opt, l = step(params, opt, jnp.asarray(camera[j]), jnp.asarray(vector[j]),
                                  jnp.asarray(cont[j]), jnp.asarray(disc[j], dtype=jnp.int32))
            total, count = total + float(l), count + 1
        log(f"behaviour cloning epoch {e + 1}/{epochs}: loss {total / max(count, 1):.4f}")
    return params
