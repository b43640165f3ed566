"""Two PPO iterations with curiosity, kickstarting and a checkpoint, on a tiny swarm, then
export: the trainer runs end to end. The advantage over decisions. And the kickstart term's
weighting."""

import json
import subprocess

import jax.numpy as jnp
import numpy as np

from reforest_train import export, ppo
from reforest_train.observation import HAS_SEED, INBOX, VECTOR_LEN

from test_export import reforest_binary


def test_two_iterations_train_and_export(tmp_path):
    # The drones take off (bring-up and the autopilot's climb to 20 m) in about 110 steps:
    # the first rollout of 128 steps ends with a few decisions, the second is all decisions.
    cfg = ppo.Config(seeds=[3], difficulty=3, worlds=1, drones=2, episode_steps=400,
                     rollout=128, minibatch=32, total_steps=2 * 128 * 2, curiosity=0.1,
                     kickstart=1.0, kickstart_until=0.25, kickstart_floor=0.6,
                     kickstart_floor_homing=0.0, bc_steps=150, bc_epochs=1)
    lines, saved = [], []
    params, rows, state = ppo.train(
        cfg, log=lines.append, checkpoint_every=256,
        checkpoint=lambda p, steps, st: saved.append((steps, p["log_std"], st)))
    assert len(rows) == 2
    # A checkpoint after the first update's 256 agent-steps, none at the end (the caller has
    # the final params), and it holds that update's params, not the final ones.
    assert [s for s, _, _ in saved] == [256]
    assert not np.array_equal(np.asarray(saved[0][1]), np.asarray(params["log_std"]))
    # Cloned only on the teacher's decisions in flight: the bring-up steps are not samples.
    bc = [line for line in lines if line.startswith("behaviour cloning: ")]
    samples = int(bc[0].split()[2])
    assert 2 * 20 < samples < 2 * 150, bc
    # Only decisions are trained on: some in the first rollout, all 256 in the second (the
    # ones still open at its end are carried into the next rollout, so a few fewer).
    assert 0 < rows[0]["decisions"] < 2 * 128 / 2, rows[0]
    assert 2 * 128 * 0.8 < rows[1]["decisions"] <= 2 * 128 + 2, rows[1]
    assert rows[-1]["agent_steps"] == 512
    # The checkpoint's state goes on from where it was: one more iteration, the curve kept.
    import pickle
    st = pickle.loads(pickle.dumps(saved[0][2]))
    assert st["steps"] == 256 and len(st["rows"]) == 1
    more = ppo.Config(**{**cfg.__dict__, "total_steps": 3 * 128 * 2})
    lines2 = []
    _, rows2, state2 = ppo.train(more, log=lines2.append, resume=state)
    assert lines2[0] == "resumed at 512 agent-steps", lines2[:2]
    assert not any(line.startswith("behaviour cloning") for line in lines2), "not cloned again"
    assert [r["agent_steps"] for r in rows2] == [256, 512, 768] and rows2[:2] == rows
    assert state2["steps"] == 768
    assert all(r["intrinsic"] > 0 for r in rows), rows
    # Full imitation first; after a quarter of the run, the floor, and none for the way home.
    assert (rows[0]["kickstart"], rows[0]["kickstart_homing"]) == (1.0, 1.0)
    assert rows[1]["kickstart"] == 0.6 and rows[1]["kickstart_homing"] == 0.0
    assert rows[1]["kickstart_inbox"] == 0.6, "the inbox floor defaults to --kickstart-floor"
    path = export.to_onnx(params, tmp_path / "smoke.onnx")
    out = subprocess.run([str(reforest_binary()), "model", "inspect", "--json", str(path)],
                         capture_output=True, text=True, check=True)
    assert json.loads(out.stdout)["layout"] == "paper-v1"


def test_kickstart_weighs_the_way_home_apart():
    """The continuous imitation of a drone with a seed takes the first weight, of one without a
    seed the third; the discrete imitation takes the second."""
    vector = np.zeros((4, VECTOR_LEN), np.float32)
    vector[:2, HAS_SEED] = 1.0  # two drones carry a seed, two fly home
    b = {"vector": jnp.asarray(vector),
         "teacher_u": jnp.full((4, 3), 0.5), "teacher_d": jnp.zeros((4, 2), jnp.int32)}
    mu, logits, w_yes = jnp.zeros((4, 3)), jnp.zeros((4, 4)), jnp.ones(2)
    loss = lambda *k: float(ppo.kickstart_loss(mu, logits, b, jnp.asarray([*k, k[0]]), w_yes))
    sq = 1.5 ** 2  # mu 0 against the teacher's 0.5, in pre-clip units (x 3)
    assert np.isclose(loss(1.0, 0.0, 0.0), sq / 2)
    assert np.isclose(loss(0.0, 0.0, 1.0), sq / 2)
    assert np.isclose(loss(1.0, 0.0, 1.0), sq)
    assert np.isclose(loss(0.0, 1.0, 0.0), 2 * np.log(2.0))  # two even branches
    assert loss(0.0, 0.0, 0.0) == 0.0


def test_kickstart_weighs_the_inbox_apart():
    """A drone with a seed that hears a neighbour's memory takes the fourth weight for its
    continuous actions (the teacher ignores the inbox); one without a seed keeps the third."""
    vector = np.zeros((4, VECTOR_LEN), np.float32)
    vector[:2, HAS_SEED] = 1.0
    vector[0, INBOX] = [0.1, -0.2, 0.0]  # drone 0 carries a seed and hears someone
    vector[2, INBOX] = [0.3, 0.0, 0.0]   # drone 2 hears someone on its way home
    b = {"vector": jnp.asarray(vector),
         "teacher_u": jnp.full((4, 3), 0.5), "teacher_d": jnp.zeros((4, 2), jnp.int32)}
    mu, logits, w_yes = jnp.zeros((4, 3)), jnp.zeros((4, 4)), jnp.ones(2)
    loss = lambda *k: float(ppo.kickstart_loss(mu, logits, b, jnp.asarray(k), w_yes))
    sq = 1.5 ** 2
    assert np.isclose(loss(1.0, 0.0, 0.0, 0.0), sq / 4)  # drone 1 only
    assert np.isclose(loss(0.0, 0.0, 0.0, 1.0), sq / 4)  # drone 0 only
    assert np.isclose(loss(0.0, 0.0, 1.0, 0.0), sq / 2)  # drones 2 and 3
    assert np.isclose(loss(1.0, 0.0, 1.0, 1.0), sq)


def classic_gae(rewards, values, dones, last_value, gamma, lam):
    """The textbook recursion, every step a decision."""
    adv, last = np.zeros_like(rewards), np.zeros(rewards.shape[1], np.float32)
    for t in reversed(range(len(rewards))):
        nxt = last_value if t == len(rewards) - 1 else values[t + 1]
        nonterm = 1.0 - dones[t]
        last = rewards[t] + gamma * nxt * nonterm - values[t] + gamma * lam * nonterm * last
        adv[t] = last
    return adv


def test_paper_v2_trains_from_the_reward_alone_and_exports_its_layout(tmp_path):
    """One PPO iteration on the paper-v2 observation (curiosity reads its width too); the
    exported model is picked up as paper-v2 by the Rust runtime. Cloning, which imitates the
    paper-v1 teacher, is refused."""
    import pytest
    cfg = ppo.Config(seeds=[3], difficulty=3, worlds=1, drones=2, episode_steps=400,
                     rollout=128, minibatch=32, total_steps=2 * 128, curiosity=0.1,
                     layout="paper-v2")
    params, rows, _ = ppo.train(cfg, log=lambda *_: None)
    assert len(rows) == 1 and "msg" in params
    path = export.to_onnx(params, tmp_path / "v2.onnx")
    out = subprocess.run([str(reforest_binary()), "model", "inspect", "--json", str(path)],
                         capture_output=True, text=True, check=True)
    report = json.loads(out.stdout)
    assert report["layout"] == "paper-v2" and report["inputs"]["vector"]["shape"][1] == 48
    with pytest.raises(ValueError, match="paper-v1"):
        ppo.train(ppo.Config(**{**cfg.__dict__, "bc_steps": 10}))


def test_decision_gae_is_the_classic_one_when_every_step_decides():
    rng = np.random.default_rng(0)
    r, v = rng.normal(size=(12, 3)).astype(np.float32), rng.normal(size=(12, 3)).astype(np.float32)
    done = (rng.uniform(size=(12, 3)) < 0.15).astype(np.float32)
    last = rng.normal(size=3).astype(np.float32)
    adv, ret, (_, _, open_row) = ppo.decision_gae(
        r, np.full_like(r, 0.99), v, np.ones_like(r, bool), done, last, np.ones(3, bool), 0.95)
    assert np.allclose(adv, classic_gae(r, v, done, last, 0.99, 0.95), atol=1e-5)
    assert np.allclose(ret, adv + v) and np.all(open_row == -1)


def test_steps_between_decisions_add_their_discounted_rewards_and_an_open_one_carries():
    g, lam = 0.9, 0.5
    # One agent: decisions at 0 and 3 (1, 2 under the autopilot), then 4; after 4 the
    # rollout ends in steps 5, 6 without a decision: 4 is open.
    active = np.array([1, 0, 0, 1, 1, 0, 0], bool)[:, None]
    r = np.array([1.0, 2.0, 3.0, 0.5, 4.0, 1.0, 2.0], np.float32)[:, None]
    v = np.array([0.2, 9.0, 9.0, 0.3, 0.7, 9.0, 9.0], np.float32)[:, None]
    done = np.zeros_like(r)
    adv, _, (open_r, open_g, open_row) = ppo.decision_gae(
        r, np.full_like(r, g), v, active, done, np.zeros(1, np.float32), np.zeros(1, bool), lam)
    assert open_row[0] == 4
    assert np.isclose(open_r[0], 4.0 + g * 1.0 + g * g * 2.0) and np.isclose(open_g[0], g ** 3)
    # 3 bootstraps on the open decision's value, without its (unknown) advantage.
    assert np.isclose(adv[3, 0], 0.5 + g * 0.7 - 0.3)
    # 0 sums the rewards of 0, 1, 2 and looks three steps ahead to decision 3.
    d0 = 1.0 + g * 2.0 + g * g * 3.0 + g ** 3 * 0.3 - 0.2
    assert np.isclose(adv[0, 0], d0 + g ** 3 * lam * adv[3, 0])
    assert np.all(adv[[1, 2, 4, 5, 6], 0] == 0.0), "no advantage where no decision closed"
    # Carried into the next rollout as row 0, with its rewards so far and their discount, the
    # open decision closes on the next one (here at once, row 1).
    r2 = np.array([open_r[0], 1.0], np.float32)[:, None]
    disc = np.array([open_g[0], g], np.float32)[:, None]
    v2 = np.array([0.7, 0.4], np.float32)[:, None]
    adv2, _, (_, _, open2) = ppo.decision_gae(
        r2, disc, v2, np.ones((2, 1), bool), np.zeros((2, 1), np.float32),
        np.array([0.6], np.float32), np.ones(1, bool), lam)
    assert open2[0] == -1
    assert np.isclose(adv2[1, 0], 1.0 + g * 0.6 - 0.4)
    assert np.isclose(adv2[0, 0], open_r[0] + g ** 3 * 0.4 - 0.7 + g ** 3 * lam * adv2[1, 0])


def test_an_episode_cut_off_by_its_time_limit_goes_on_in_its_bootstrap_value():
    g, lam = 0.9, 0.5
    # One agent: decisions at 0 and 2 (1 under the autopilot); the episode ends after step 2;
    # the next episode's first decision at 3.
    active = np.array([1, 0, 1, 1], bool)[:, None]
    r = np.array([1.0, 2.0, 3.0, 4.0], np.float32)[:, None]
    v = np.array([0.1, 9.0, 0.3, 0.4], np.float32)[:, None]
    done = np.array([0, 0, 1, 0], np.float32)[:, None]
    boot = np.array([0, 0, 5.0, 0], np.float32)[:, None]
    run = lambda b: ppo.decision_gae(r, np.full_like(r, g), v, active, done,
                                     np.array([0.6], np.float32), np.ones(1, bool), lam, b)[0]
    cut, terminal = run(boot), run(None)
    assert np.isclose(cut[2, 0], 3.0 + g * 5.0 - 0.3), "cut off: its value goes on"
    assert np.isclose(terminal[2, 0], 3.0 - 0.3), "terminal: nothing after"
    d0 = 1.0 + g * 2.0 + g * g * 0.3 - 0.1
    assert np.isclose(cut[0, 0], d0 + g * g * lam * cut[2, 0])
    assert np.isclose(cut[3, 0], terminal[3, 0]) and np.isclose(cut[3, 0], 4.0 + g * 0.6 - 0.4), \
        "the next episode owes nothing to the last"
    # Cut off while the autopilot flew (after step 1): the bootstrap is discounted from there.
    done1 = np.array([0, 1, 0, 0], np.float32)[:, None]
    boot1 = np.array([0, 5.0, 0, 0], np.float32)[:, None]
    adv = ppo.decision_gae(r, np.full_like(r, g), v, active, done1, np.array([0.6], np.float32),
                           np.ones(1, bool), lam, boot1)[0]
    assert np.isclose(adv[0, 0], 1.0 + g * 2.0 + g * g * 5.0 - 0.1)


def test_the_curriculum_moves_from_its_start_to_the_papers_world():
    cfg = ppo.Config(difficulty=5, total_steps=1000, curriculum_clearance=20.0,
                     curriculum_difficulty=2, curriculum_service=23.0, curriculum_until=0.5)
    assert ppo.curriculum(cfg, 0) == (2, 20.0, 23.0)
    # Half way: 3.5 rounds to 4, 20 + 40 m, 23 - 10 m.
    assert ppo.curriculum(cfg, 250) == (4, 60.0, 13.0)
    assert ppo.curriculum(cfg, 260) == (4, 60.0, 12.5)   # 61.6 m in 5 m steps, 12.6 in 0.5 m
    assert ppo.curriculum(cfg, 500) == ppo.curriculum(cfg, 900) == (5, 100.0, 3.0)
    assert ppo.curriculum(ppo.Config(difficulty=5), 0) == (5, 100.0, 3.0), "no curriculum"
    # The service ceiling on a window of its own: 3 m before it, 23 m at its start, 13 m
    # half way, 3 m from its end on.
    late = ppo.Config(difficulty=5, total_steps=1000, curriculum_service=23.0,
                      curriculum_service_window=(0.5, 0.9))
    assert [ppo.curriculum(late, s)[2] for s in (0, 499, 500, 700, 900, 1000)] == \
        [3.0, 3.0, 23.0, 13.0, 3.0, 3.0]
