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


def collect(env, steps, params):
    """Runs the teacher for `steps` env steps; returns arrays of (camera features, vectors,
    continuous actions, discrete actions). The camera features (`network.camera_features`,
    the untrained part of `params`) are computed once here rather than in every epoch of
    `fit` (1.5 times the memory of the cameras: about 1.2 GB for the recipe's 800,000)."""
    camera, vector = env.reset()
    cams, vecs, conts, discs = [], [], [], []
    for _ in range(steps):
        c, d = env.scripted_actions()
        a = env.active  # only the decisions the policy would take
        cams.append(camera[a])
        vecs.append(vector[a])
        conts.append(c[a])
        discs.append(d[a])
        camera, vector, *_ = env.step(c, d)
    featurize = jax.jit(network.camera_features)
    chunk = max(1, CHUNK // env.num_agents)  # steps per call: one call a step is slower
    feats = [np.asarray(featurize(params, np.concatenate(cams[i:i + chunk])))
             for i in range(0, len(cams), chunk)]
    del cams
    cat = lambda xs: np.concatenate(xs, axis=0)
    return cat(feats), cat(vecs), cat(conts), cat(discs)


CHUNK = 16384  # cameras featurized per call in `collect`


def yes_weights(disc):
    """Per branch, the weight of a "do it" sample: the square root of the branch's no/yes
    ratio in `disc` [N,2]."""
    yes = np.maximum(disc.sum(axis=0), 1)
    return np.sqrt((len(disc) - yes) / yes).astype(np.float32)


def imitation_loss(mu, logits, cont, disc, w_yes):
    """Squared error of mu to the teacher's continuous action (in ML-Agents' pre-clip units,
    3 x action) plus the yes-weighted cross-entropy of each discrete branch."""
    sq, ce = imitation_terms(mu, logits, cont, disc, w_yes)
    return sq.mean() + ce


def imitation_terms(mu, logits, cont, disc, w_yes):
    """`imitation_loss`'s two parts: the continuous squared error per sample [B] (averaged over
    the three actions) and the discrete cross-entropy."""
    sq = ((mu - 3.0 * cont) ** 2).mean(axis=1)
    ce = 0.0
    for i, (lo, hi) in enumerate(((0, 2), (2, 4))):
        lp = jax.nn.log_softmax(logits[:, lo:hi])
        w = jnp.where(disc[:, i] == 1, w_yes[i], 1.0)
        ce = ce - (w * jnp.take_along_axis(lp, disc[:, i:i + 1], 1)[:, 0]).sum() / w.sum()
    return sq, ce


def fit(params, data, epochs=4, minibatch=1024, lr=1e-3, seed=0, pos_weight=None, log=print):
    """Fits mu to the teacher's continuous actions (as ML-Agents' pre-clip units, 3 x action)
    and the logits to its discrete choices.

    A drop is about one step in 700 of the teacher's, so an unweighted loss learns "never
    drop". Each branch's "do it" samples weigh `pos_weight` (default: the square root of the
    branch's no/yes ratio), which makes the rare decision worth learning without moving the
    boundary as far as full balancing would."""
    feat, vector, cont, disc = data
    if pos_weight is None:
        pos_weight = yes_weights(disc)
    w_yes = jnp.asarray(np.broadcast_to(np.asarray(pos_weight, np.float32), (2,)))
    log(f"behaviour cloning: {len(disc)} samples, {int(disc[:, 0].sum())} drops, "
        f"{int(disc[:, 1].sum())} saves; yes-weights {np.round(np.asarray(w_yes), 1).tolist()}")
    tx = optax.adam(lr)
    opt = tx.init(params)

    def loss_fn(p, feat, vec, c, d):
        mu, logits, _ = network.forward_features(p, feat, vec)
        return imitation_loss(mu, logits, c, d, w_yes)

    @jax.jit
    def step(p, o, feat, vec, c, d):
        l, g = jax.value_and_grad(loss_fn)(p, feat, vec, c, d)
        u, o = tx.update(g, o, p)
        return optax.apply_updates(p, u), o, l

    rng = np.random.default_rng(seed)
    n = len(feat)
    for e in range(epochs):
        idx = rng.permutation(n)
        total, count = 0.0, 0
        for s in range(0, n - minibatch + 1, minibatch):
            j = idx[s:s + minibatch]
            params, opt, l = step(params, opt, jnp.asarray(feat[j]), jnp.asarray(vector[j]),
                                  jnp.asarray(cont[j]), jnp.asarray(disc[j], dtype=jnp.int32))
            total, count = total + float(l), count + 1
        log(f"behaviour cloning epoch {e + 1}/{epochs}: loss {total / max(count, 1):.4f}")
    return params
