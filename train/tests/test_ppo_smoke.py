"""Two PPO iterations with curiosity, on a tiny swarm, then export: the trainer runs end to end."""

import json
import subprocess

from reforest_train import export, ppo

from test_export import reforest_binary


def test_two_iterations_train_and_export(tmp_path):
    cfg = ppo.Config(seeds=[3], difficulty=3, worlds=1, drones=2, episode_steps=100,
                     rollout=64, minibatch=64, total_steps=2 * 64 * 2, curiosity=0.1)
    lines = []
    params, rows = ppo.train(cfg, log=lines.append)
    assert len(rows) == 2 and len(lines) == 2
    assert rows[-1]["agent_steps"] == 256
    assert all(r["intrinsic"] > 0 for r in rows), rows
    path = export.to_onnx(params, tmp_path / "smoke.onnx")
    out = subprocess.run([str(reforest_binary()), "model", "inspect", "--json", str(path)],
                         capture_output=True, text=True, check=True)
    assert json.loads(out.stdout)["layout"] == "paper-v1"
