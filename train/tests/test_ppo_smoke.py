"""Two PPO iterations with curiosity, kickstarting and a checkpoint, on a tiny swarm, then
export: the trainer runs end to end. And the kickstart term's weighting."""

import json
import subprocess

import jax.numpy as jnp
import numpy as np

from reforest_train import export, ppo
from reforest_train.observation import HAS_SEED, INBOX, VECTOR_LEN

from test_export import reforest_binary


def test_two_iterations_train_and_export(tmp_path):
    cfg = ppo.Config(seeds=[3], difficulty=3, worlds=1, drones=2, episode_steps=100,
                     rollout=64, minibatch=64, total_steps=2 * 64 * 2, curiosity=0.1,
                     kickstart=1.0, kickstart_until=0.25, kickstart_floor=0.6,
                     kickstart_floor_homing=0.0, bc_steps=40, bc_epochs=1)
    lines, saved = [], []
    params, rows = ppo.train(cfg, log=lines.append, checkpoint_every=128,
                             checkpoint=lambda p, steps: saved.append((steps, p["log_std"])))
    assert len(rows) == 2
    # A checkpoint after the first update's 128 agent-steps, none at the end (the caller has
    # the final params), and it holds that update's params, not the final ones.
    assert [s for s, _ in saved] == [128]
    assert not np.array_equal(np.asarray(saved[0][1]), np.asarray(params["log_std"]))
    assert sum(line.startswith("behaviour cloning") for line in lines) == 4, lines  # 80 samples
    assert rows[-1]["agent_steps"] == 256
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
