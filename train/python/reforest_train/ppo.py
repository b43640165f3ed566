"""PPO with parameter sharing over every drone of every world (CleanRL-style, one update a
rollout). All drones are agents of one shared policy; rollouts come from the batched env."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import network


@dataclass
class Config:
    """The paper's hyperparameters (appendix) where they fit a 2-core CPU budget."""
    seeds: list = field(default_factory=lambda: [0])
    communication: bool = True
    difficulty: int = 5
    worlds: int = 4
    drones: int = 10
    episode_steps: int = 5000
    respawn: bool = True               # a crashed or flat drone is replaced on the pad (no idle agents)
    total_steps: int = 1_000_000       # agent-steps
    rollout: int = 256                 # steps per agent per update: 40 agents -> 10240 = the paper's buffer
    minibatch: int = 1024              # the paper's batch size
    epochs: int = 3
    lr: float = 3e-4
    gamma: float = 0.99
    lam: float = 0.95                  # the paper's lambd
    clip: float = 0.2                  # the paper's epsilon
    entropy: float = 0.005             # the paper's beta
    value_coef: float = 0.5
    max_grad_norm: float = 0.5
    reward_scale: float = 0.1
    truncation_bootstrap: bool = True  # a world's episode end is a time limit, not the end of
                                       # the task: bootstrap the value of the state it ended on
                                       # (False: taken as terminal, as before 2026-12-24)
    hidden: int = 128                  # the paper's hidden_units, 2 layers
    pixel_ramps: bool = True           # the fixed per-pixel camera layer (network.RAMP_KNOTS)
    normalize: bool = False            # standardise the own features by running statistics
                                       # (ML-Agents' network_settings.normalize; network.py)
    layout: str = "paper-v1"           # the vector observation: "paper-v1", or "paper-v2" (each
                                       # neighbour message apart, read by message passing)
    seed: int = 1
    curiosity: float = 0.1             # the paper's curiosity strength (0 = off)
    bc_steps: int = 0                  # env steps of scripted-baseline data to clone first (0 = off)
    bc_epochs: int = 8
    critic_warmup: int = 0             # updates that train only the value head (after cloning)
    kickstart: float = 0.0             # weight of the teacher-imitation term in the PPO loss ...
    kickstart_until: float = 0.5       # ... fading linearly at this fraction of the run ...
    kickstart_floor: float = 0.0       # ... to this share of it, kept to the end ...
    kickstart_floor_homing: float | None = None  # ... or this share for the continuous actions
                                       # of drones without a seed (home, landing); None: the same
    kickstart_floor_inbox: float | None = None  # ... or this share for the continuous actions of
                                       # drones with a seed and a neighbour's memory in the inbox
                                       # (the teacher ignores the inbox); None: the same
    extrinsic: float = 0.9             # the paper's extrinsic strength
    shaping: float = 0.0               # potential-based shaping k * (gamma phi(s') - phi(s)) with
                                       # the planting potential phi (VecEnv.potentials()), in the
                                       # paper's reward units; 0 = off
    homing: float = 0.0                # weight of the homing potential (VecEnv.potentials())
                                       # added to phi: points a seedless drone home; 0 = off
    homeward: float = 0.0              # weight of the homeward potential
                                       # (VecEnv.potentials(), never above 0) added to
                                       # phi: a drop far from home is charged, flying home
                                       # gives it back; 0 = off
    pad: float = 0.0                   # weight of the pad potential (VecEnv.potentials(): 1 in
                                       # the service zone, with or without a seed) added
                                       # to phi: pays the descent onto the pad; 0 = off
    energy: float = 0.0                # weight of the energy potential (VecEnv.potentials(),
                                       # the battery's charge) added to phi: charges flight by
                                       # its drain, pays a service by the charge; 0 = off
    curriculum_clearance: float | None = None  # the station's distance to the forest at the
                                       # start, m, rising to the paper's 100 ...
    curriculum_difficulty: int | None = None   # ... and the terrain difficulty at the start,
                                       # rising to `difficulty` ...
    curriculum_service: float | None = None    # ... and how high above the pad a seedless
                                       # drone is serviced at the start, m, falling to the
                                       # paper's world's 3 ...
    curriculum_until: float = 0.5      # ... by this fraction of the run; None: the paper's world
    curriculum_service_window: tuple | None = None  # (from, until) fractions of the run for
                                       # the service ceiling alone: the paper's 3 m before
                                       # `from`, `curriculum_service` at it, falling to 3 m
                                       # by `until`; None: (0, curriculum_until)


def shaping_potential(cfg: Config, p):
    """phi of every agent's state from its potentials `p` ({name: [N]}, as
    ``VecEnv.potentials`` gives them): the planting potential plus `homing`, `energy`,
    `homeward` and `pad` times theirs (``vec_env.POTENTIALS``)."""
    phi = p["planting"]
    for name in ("homing", "energy", "homeward", "pad"):
        weight = getattr(cfg, name)
        if weight:
            phi = phi + weight * p[name]
    return phi


def observe_norm(stats, own):
    """The running statistics {count, mean, m2} with the rows of `own` [B,L] merged in
    (Chan et al.'s parallel update); returns (stats, the "norm" parameters they give). A
    feature's std has a floor of 0.01 (its variance plus 1e-4), so one that has not moved yet
    is not blown up when it first does."""
    count, mean, m2 = stats["count"], stats["mean"], stats["m2"]
    n = own.shape[0]
    if n == 0:
        return stats, None
    b_mean = own.mean(axis=0, dtype=np.float64)
    b_m2 = ((own - b_mean) ** 2).sum(axis=0, dtype=np.float64)
    total = count + n
    delta = b_mean - mean
    mean = mean + delta * (n / total)
    m2 = m2 + b_m2 + delta ** 2 * (count * n / total)
    stats = {"count": total, "mean": mean, "m2": m2}
    std = np.sqrt(m2 / total + 1e-4)
    return stats, {"mean": jnp.asarray(mean, jnp.float32), "std": jnp.asarray(std, jnp.float32)}


def _toward(start, end, done, step):
    """`done` (0..1) of the way from `start` to `end`, in multiples of `step`."""
    return step * round((start + (end - start) * done) / step)


def curriculum(cfg: Config, steps: int):
    """The world at `steps` agent-steps into the run: (difficulty, station clearance in m,
    service ceiling above the pad in m), moving linearly from the curriculum's start to the
    paper's world by `curriculum_until` of the run (the ceiling over its own window), the
    clearance in 5 m steps (each change regenerates the worlds), the ceiling in 0.5 m steps."""
    from .vec_env import STATION_SERVICE_MAX_AGL_M as paper_ceiling
    from .vec_env import STATION_TREE_CLEARANCE_M as paper
    done = min(1.0, steps / max(cfg.curriculum_until * cfg.total_steps, 1.0))
    diff = cfg.difficulty
    if cfg.curriculum_difficulty is not None:
        diff = int(_toward(cfg.curriculum_difficulty, cfg.difficulty, done, 1))
    clear = paper
    if cfg.curriculum_clearance is not None:
        clear = min(paper, _toward(cfg.curriculum_clearance, paper, done, 5.0))
    ceiling = paper_ceiling
    if cfg.curriculum_service is not None:
        begin, end = cfg.curriculum_service_window or (0.0, cfg.curriculum_until)
        at = steps / max(cfg.total_steps, 1.0)
        if at >= begin:
            down = min(1.0, (at - begin) / max(end - begin, 1e-9))
            ceiling = max(paper_ceiling, _toward(cfg.curriculum_service, paper_ceiling, down, 0.5))
    return diff, clear, ceiling


def _log_prob(params, mu, logits, u, d):
    std = jnp.exp(params["log_std"])
    lp_c = -0.5 * (((u - mu) / std) ** 2 + 2 * params["log_std"] + jnp.log(2 * jnp.pi))
    lp_c = lp_c.sum(axis=1)
    l0 = jax.nn.log_softmax(logits[:, 0:2])
    l1 = jax.nn.log_softmax(logits[:, 2:4])
    lp_d = jnp.take_along_axis(l0, d[:, 0:1], 1)[:, 0] + jnp.take_along_axis(l1, d[:, 1:2], 1)[:, 0]
    return lp_c + lp_d


def _entropy(params, logits):
    ent_c = (0.5 + 0.5 * jnp.log(2 * jnp.pi) + params["log_std"]).sum()
    ent_d = 0.0
    for lo, hi in ((0, 2), (2, 4)):
        p = jax.nn.softmax(logits[:, lo:hi])
        ent_d = ent_d - (p * jax.nn.log_softmax(logits[:, lo:hi])).sum(axis=1)
    return ent_c + ent_d


@jax.jit
def act(params, key, camera, vector):
    """Samples actions with a key split from `key`; returns the next key first, and the
    camera features the update trains on last. (The split is here because outside a jitted
    function it costs a quarter of a millisecond on the CPU, a sixth of a rollout step.)"""
    key, k = jax.random.split(key)
    feat = network.camera_features(params, camera)
    mu, logits, value = network.forward_features(params, feat, vector)
    k1, k2, k3 = jax.random.split(k, 3)
    u = mu + jnp.exp(params["log_std"]) * jax.random.normal(k1, mu.shape)
    d = jnp.stack([jax.random.categorical(k2, logits[:, 0:2]),
                   jax.random.categorical(k3, logits[:, 2:4])], axis=1)
    return key, u, d, _log_prob(params, mu, logits, u, d), value, feat


@jax.jit
def critic(params, camera, vector):
    """The critic's value of each observation (jitted: op by op it costs some 5 ms a call on
    the CPU, a fiftieth of a PPO iteration)."""
    return network.forward(params, camera, vector)[2]


def kickstart_loss(mu, logits, b, kick_coef, w_yes):
    """Kickstarting (Schmitt et al., 2018): imitation of the scripted teacher on the states this
    policy visits. kick_coef: the weights of (the continuous actions of drones with a seed on
    board, the discrete actions, the continuous actions of drones without one, the continuous
    actions of drones with a seed and a non-empty inbox)."""
    from .bc import imitation_terms
    from .observation import HAS_SEED, INBOX
    sq, ce = imitation_terms(mu, logits, b["teacher_u"], b["teacher_d"], w_yes)
    heard = jnp.any(b["vector"][:, INBOX] != 0.0, axis=1)
    with_seed = jnp.where(heard, kick_coef[3], kick_coef[0])
    w_c = jnp.where(b["vector"][:, HAS_SEED] > 0.5, with_seed, kick_coef[2])
    return (w_c * sq).mean() + kick_coef[1] * ce


def make_update(cfg: Config, tx):
    def loss_fn(params, b, pg_coef, kick_coef, w_yes):
        mu, logits, value = network.forward_features(params, b["feat"], b["vector"])
        lp = _log_prob(params, mu, logits, b["u"], b["d"])
        ratio = jnp.exp(lp - b["logp"])
        adv = (b["adv"] - b["adv"].mean()) / (b["adv"].std() + 1e-8)
        pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv).mean()
        v = 0.5 * ((value - b["ret"]) ** 2).mean()
        ent = _entropy(params, logits).mean()
        # Imitating the teacher with a weight that fades, so PPO improves on the teacher
        # instead of first forgetting it.
        kick = kickstart_loss(mu, logits, b, kick_coef, w_yes)
        loss = pg_coef * (pg - cfg.entropy * ent) + cfg.value_coef * v + kick
        return loss, (pg, v, ent)

    @jax.jit
    def update(params, opt_state, data, rows, pg_coef=1.0, kick_coef=jnp.zeros(4),
               w_yes=jnp.ones(2)):
        """One minibatch: `rows` of `data` (the whole rollout, on the device once per update,
        of the same shape every update so that this compiles once; the gather runs in XLA,
        where it costs a third of numpy's fancy indexing)."""
        b = {k: v[rows] for k, v in data.items()}
        (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, b, pg_coef,
                                                                       kick_coef, w_yes)
        updates, opt_state = tx.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, loss, aux

    return update


def decision_gae(rewards, discounts, values, active, dones, last_value, last_active, lam,
                 boot=None):
    """Generalised advantage estimation over decisions only, for agents that do not decide on
    every step (bring-up, the take-off after a service): the rewards of the steps between
    two decisions are summed, discounted, into the first one's, and the discount to the next
    decision is gamma to the number of steps between them.

    Arrays [T,N]: rewards[t] earned on step t; discounts[t] from step t to t+1 (gamma, or for
    a carried row the discount accumulated in the last rollout); values[t] the critic's at
    the decision; active[t] the agent decided at t; dones[t] its episode ended after step t;
    boot[t] (None: zeros) the value of the state an episode that ended after step t was cut
    off in (a time limit: the critic's value of its last observation; 0 for a terminal
    state), discounted by discounts[t] like a next decision's.
    last_value, last_active [N]: the observation after the last row.

    Returns (adv, ret, pending): adv and ret [T,N], meaningful where `active`; pending [N]
    (reward, discount, row) for an agent whose last decision has no next decision or episode
    end in this rollout (row -1 where there is none): that decision is left out of this
    update and carried into the next rollout, where its segment closes."""
    t_max, n = rewards.shape
    adv = np.zeros((t_max, n), np.float32)
    next_v = np.where(last_active, last_value, 0.0).astype(np.float32)
    next_adv = np.zeros(n, np.float32)
    acc_r = np.zeros(n, np.float32)
    acc_g = np.ones(n, np.float32)
    closed = np.asarray(last_active, bool).copy()
    open_row = np.full(n, -1)
    open_r = np.zeros(n, np.float32)
    open_g = np.zeros(n, np.float32)
    if boot is None:
        boot = np.zeros((t_max, n), np.float32)
    for t in reversed(range(t_max)):
        nonterm = 1.0 - dones[t]
        closed |= dones[t] > 0
        acc_r = rewards[t] + discounts[t] * (nonterm * acc_r + boot[t])
        acc_g = discounts[t] * nonterm * acc_g
        a = active[t]
        delta = acc_r + acc_g * next_v - values[t]
        here = delta + acc_g * lam * next_adv
        now_open = a & ~closed
        open_row = np.where(now_open, t, open_row)
        open_r = np.where(now_open, acc_r, open_r)
        open_g = np.where(now_open, acc_g, open_g)
        adv[t] = np.where(a & closed, here, 0.0)
        next_v = np.where(a, values[t], next_v)
        next_adv = np.where(a, np.where(closed, here, 0.0), next_adv)
        acc_r = np.where(a, 0.0, acc_r)
        acc_g = np.where(a, 1.0, acc_g)
        closed |= a
    return adv, adv + values, (open_r, open_g, open_row)


def train(cfg: Config, log=print, checkpoint=None, checkpoint_every=0, resume=None):
    """Trains; returns (params, curve rows, state). A row per update: agent-steps, mean reward
    per agent-step, drops per 1000 agent-steps, losses, throughput. With checkpoint_every > 0,
    calls checkpoint(params, steps, state) each time another checkpoint_every agent-steps are
    done (not at the end: the caller has the final params and state).

    `state` is everything the run needs to go on (`resume=state`): the parameters, the
    optimiser's moments, the random streams, the curiosity model, the curve and the step
    count, as numpy values (picklable). A resumed run starts its worlds afresh on their first
    episodes (an env cannot be saved), so it is not bit for bit the run that was not stopped;
    cloning is not repeated."""
    from .observation import CAMERA_SHAPE, LAYOUT, vector_len
    from .vec_env import VecEnv

    width = vector_len(cfg.layout)
    if cfg.layout != LAYOUT and (cfg.bc_steps > 0 or cfg.kickstart > 0):
        raise ValueError(f"cloning and kickstarting read the {LAYOUT} layout (the teacher's); "
                         f"layout {cfg.layout} trains from the reward alone")
    if cfg.rollout * cfg.worlds * cfg.drones < cfg.minibatch:
        raise ValueError(f"a rollout of {cfg.rollout} steps x {cfg.worlds * cfg.drones} agents is "
                         f"smaller than one minibatch of {cfg.minibatch}")
    env = VecEnv(seeds=cfg.seeds, worlds=cfg.worlds, drones=cfg.drones,
                 difficulty=cfg.difficulty, communication=cfg.communication,
                 episode_steps=cfg.episode_steps, respawn=cfg.respawn, layout=cfg.layout)
    n = env.num_agents
    key = jax.random.PRNGKey(cfg.seed)
    key, k = jax.random.split(key)
    params = network.init(k, cfg.hidden, pixel_ramps=cfg.pixel_ramps, layout=cfg.layout,
                          normalize=cfg.normalize)
    own_len = network.own_len(cfg.layout)
    norm_stats = {"count": 0, "mean": np.zeros(own_len), "m2": np.zeros(own_len)}
    w_yes = jnp.ones(2)
    if resume is not None:
        params = jax.tree_util.tree_map(jnp.asarray, resume["params"])
        w_yes = jnp.asarray(resume["w_yes"])
    elif cfg.bc_steps > 0:
        from . import bc
        t_bc = time.time()
        data = bc.collect(env, cfg.bc_steps, params)
        log(f"behaviour cloning: {cfg.bc_steps} teacher steps collected in {time.time() - t_bc:.0f} s")
        w_yes = jnp.asarray(bc.yes_weights(data[3]))
        params = bc.fit(params, data, epochs=cfg.bc_epochs, minibatch=cfg.minibatch,
                        seed=cfg.seed, log=log)
        del data
        log(f"behaviour cloning took {time.time() - t_bc:.0f} s")
        params["log_std"] = jnp.full((3,), -1.0, jnp.float32)  # explore near the teacher
    tx = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr))
    opt_state = tx.init(params)
    update = make_update(cfg, tx)
    # The curriculum's first world is the first episode's (set before the reset).
    world = curriculum(cfg, 0 if resume is None else int(resume["steps"]))
    env.set_curriculum(*world)
    camera, vector = env.reset()
    phi = shaping_potential(cfg, env.potentials())
    from .curiosity import Curiosity
    from .curiosity import features as curiosity_features
    key, k = jax.random.split(key)
    cur = Curiosity(k, vector_len=width) if cfg.curiosity > 0 else None
    if resume is not None:
        opt_state = jax.tree_util.tree_map(jnp.asarray, resume["opt_state"])
        key = jnp.asarray(resume["key"])
        if cur is not None and resume.get("curiosity") is not None:
            cur.load(resume["curiosity"])
    T = cfg.rollout
    # Row 0 holds the decisions carried over from the last rollout (their segment was still
    # open); rows 1..T this rollout's steps.
    R = T + 1
    buf = {
        "feat": np.zeros((R, n, network.feature_size(params)), np.float32),
        "vector": np.zeros((R, n, width), np.float32),
        "u": np.zeros((R, n, 3), np.float32),
        "d": np.zeros((R, n, 2), np.int32),
        "teacher_u": np.zeros((R, n, 3), np.float32),
        "teacher_d": np.zeros((R, n, 2), np.int32),
        "logp": np.zeros((R, n), np.float32),
        "value": np.zeros((R, n), np.float32),
        "reward": np.zeros((R, n), np.float32),
        "discount": np.full((R, n), cfg.gamma, np.float32),
        "active": np.zeros((R, n), bool),
        "done": np.zeros((R, n), np.float32),
        "boot": np.zeros((R, n), np.float32),
        "next_camera": np.zeros((T, n, *CAMERA_SHAPE), np.float32),
        "next_vector": np.zeros((T, n, width), np.float32),
        "next_active": np.zeros((T, n), bool),
    }
    carried = {"reward": np.zeros(n, np.float32), "discount": np.zeros(n, np.float32),
               "active": np.zeros(n, bool)}
    rows, steps, t0 = [], 0, time.time()
    rng = np.random.default_rng(cfg.seed)
    done_before = 0
    if resume is not None:
        rows, steps = list(resume["rows"]), int(resume["steps"])
        rng.bit_generator.state = resume["rng"]
        done_before = steps
        if resume.get("norm") is not None:
            norm_stats = resume["norm"]
        log(f"resumed at {steps:,} agent-steps")

    def state():
        as_np = lambda tree: jax.tree_util.tree_map(np.asarray, tree)
        return {"params": as_np(params), "opt_state": as_np(opt_state), "key": np.asarray(key),
                "rng": rng.bit_generator.state, "w_yes": np.asarray(w_yes), "steps": steps,
                "rows": list(rows), "curiosity": cur.state() if cur is not None else None,
                "norm": norm_stats if cfg.normalize else None}
    active = env.active
    no_cut = np.zeros(n, bool)
    while steps < cfg.total_steps:
        if curriculum(cfg, steps) != world:
            world = curriculum(cfg, steps)
            env.set_curriculum(*world)
        t_roll = time.time()
        drops_before = env.drops_total()
        raw_reward = 0.0
        # The carried row: the open decisions of the last rollout, their rewards so far.
        buf["reward"][0], buf["discount"][0] = carried["reward"], carried["discount"]
        buf["active"][0], buf["done"][0] = carried["active"], 0.0
        buf["boot"][:] = 0.0  # a truncation's step writes its row
        for t in range(1, R):
            key, u, d, logp, value, feat = act(params, key, camera, vector)
            u, d = np.asarray(u), np.asarray(d)
            buf["feat"][t], buf["vector"][t] = np.asarray(feat), vector
            buf["u"][t], buf["d"][t], buf["active"][t] = u, d, active
            if cfg.kickstart > 0:
                buf["teacher_u"][t], buf["teacher_d"][t] = env.scripted_actions()
            buf["logp"][t], buf["value"][t] = np.asarray(logp), np.asarray(value)
            camera, vector, reward, term, trunc = env.step(np.clip(u, -3, 3) / 3, d)
            active = env.active
            raw_reward += float(reward.sum())
            done = (term | trunc).astype(np.float32)
            # An agent whose world's episode ran out while it was deciding (not one that ran
            # flat or crashed on this step) is cut off, not finished: its value goes on from
            # the state the episode ended in, which the env hands back apart.
            cut = no_cut
            if cfg.truncation_bootstrap and trunc.any():
                f_camera, f_vector, f_active, f_pots = env.final_observations()
                cut = trunc & ~term & f_active
                f_value = critic(params, f_camera, f_vector)
                buf["boot"][t] = np.where(cut, np.asarray(f_value), 0.0)
            if cfg.shaping > 0:
                # Potential-based shaping (Ng et al., 1999): k (gamma phi(s') - phi(s)), with
                # phi of a terminal state 0, so it telescopes over every episode; a cut-off
                # agent's s' is the state its episode ended in.
                phi_next = shaping_potential(cfg, env.potentials())
                phi_end = shaping_potential(cfg, f_pots) if cut.any() else phi_next
                phi_after = np.where(cut, phi_end, (1.0 - done) * phi_next)
                reward = reward + cfg.shaping * (cfg.gamma * phi_after - phi)
                phi = phi_next
            buf["reward"][t] = reward * cfg.reward_scale
            buf["done"][t] = done
            if cur is not None:
                buf["next_camera"][t - 1], buf["next_vector"][t - 1] = camera, vector
                buf["next_active"][t - 1] = active
        rewards = buf["reward"].copy()
        intrinsic = 0.0
        if cur is not None:
            # Curiosity on the observations the policy decides on (the others are zeros).
            seen = buf["next_active"].reshape(-1)
            nc = buf["next_camera"].reshape(T * n, *CAMERA_SHAPE)[seen]
            nv = buf["next_vector"].reshape(T * n, width)[seen]
            r_int = np.zeros(T * n, np.float32)
            if len(nv) > 0:
                # The running statistics take this rollout before its rewards are computed.
                cur.observe_stats(np.asarray(curiosity_features(jnp.asarray(nc), jnp.asarray(nv))))
                r_int[seen] = cur.normalise(cur.reward(nc, nv))
                intrinsic = float(r_int[seen].mean())
                if len(nv) >= cfg.minibatch:
                    cur.train(nc, nv, rng, cfg.minibatch)
            rewards[1:] = cfg.extrinsic * rewards[1:] + cfg.curiosity * r_int.reshape(T, n)
        last_value = critic(params, camera, vector)
        adv, ret, (open_r, open_g, open_row) = decision_gae(
            rewards, buf["discount"], buf["value"], buf["active"], buf["done"],
            np.asarray(last_value), active, cfg.lam, buf["boot"])
        # A decision is trained on once its segment has closed.
        use = buf["active"] & ~(np.arange(R)[:, None] == open_row[None, :])
        trained = np.flatnonzero(use.reshape(-1)).astype(np.int32)
        data = {k2: jnp.asarray(buf[k2].reshape(R * n, *buf[k2].shape[2:]))
                for k2 in ("feat", "vector", "u", "d", "logp", "teacher_u", "teacher_d")}
        data["adv"], data["ret"] = jnp.asarray(adv.reshape(-1)), jnp.asarray(ret.reshape(-1))
        # Carry the open decisions into row 0 of the next rollout.
        has = open_row >= 0
        cols = np.nonzero(has)[0]
        for k2 in ("feat", "vector", "u", "d", "teacher_u", "teacher_d", "logp", "value"):
            buf[k2][0, cols] = buf[k2][open_row[cols], cols]
        carried = {"reward": np.where(has, open_r, 0.0).astype(np.float32),
                   "discount": np.where(has, open_g, 0.0).astype(np.float32), "active": has}
        t_upd = time.time()
        fade = max(0.0, 1.0 - steps / max(cfg.kickstart_until * cfg.total_steps, 1.0))
        weight = lambda floor: cfg.kickstart * max(fade, floor)
        kick_coef = weight(cfg.kickstart_floor)
        kick_home = weight(cfg.kickstart_floor if cfg.kickstart_floor_homing is None
                           else cfg.kickstart_floor_homing)
        kick_inbox = weight(cfg.kickstart_floor if cfg.kickstart_floor_inbox is None
                            else cfg.kickstart_floor_inbox)
        kick = jnp.asarray([kick_coef, kick_coef, kick_home, kick_inbox], jnp.float32)
        m = len(trained)
        pg = v = ent = float("nan")
        for _ in range(cfg.epochs):
            idx = trained[rng.permutation(m)]
            for s in range(0, m - cfg.minibatch + 1, cfg.minibatch):
                warm = len(rows) < cfg.critic_warmup
                params, opt_state, loss, (pg, v, ent) = update(
                    params, opt_state, data, idx[s:s + cfg.minibatch], 0.0 if warm else 1.0,
                    kick, w_yes)
        if cfg.normalize:
            # This rollout's decisions move the standardisation for the next one (after the
            # update, which read them as the rollout's policy did).
            seen = buf["vector"][1:][buf["active"][1:]]
            norm_stats, norm = observe_norm(norm_stats, network.own_features(seen, cfg.layout))
            if norm is not None:
                params = {**params, "norm": norm}
        steps += T * n
        elapsed = time.time() - t0
        row = {
            "agent_steps": steps,
            "reward_per_step": raw_reward / (T * n),
            "drops_per_1000": 1000.0 * (env.drops_total() - drops_before) / (T * n),
            "decisions": m,
            "difficulty": world[0], "station_clearance_m": world[1],
            "service_max_agl_m": world[2],
            "policy_loss": float(pg), "value_loss": float(v), "entropy": float(ent),
            "intrinsic": intrinsic, "kickstart": kick_coef, "kickstart_homing": kick_home,
            "kickstart_inbox": kick_inbox,
            "rollout_s": t_upd - t_roll, "update_s": time.time() - t_upd,
            "agent_steps_per_s": (steps - done_before) / elapsed,
        }
        rows.append(row)
        log(f"{steps:>9} steps  reward/step {row['reward_per_step']:+.4f}  intrinsic {intrinsic:.3f}  "
            f"drops/1k {row['drops_per_1000']:.2f}  decisions {m}  entropy {row['entropy']:.2f}  "
            f"{row['agent_steps_per_s']:.0f} steps/s")
        if checkpoint is not None and checkpoint_every > 0 and steps < cfg.total_steps \
                and steps // checkpoint_every > (steps - T * n) // checkpoint_every:
            checkpoint(params, steps, state())
    return params, rows, state()
