"""Parity: the exported ONNX file run by the Rust runtime (`reforest model inspect --json`, on
tract) gives the JAX policy's deterministic actions on the same observations, within 1e-5."""

import json
import os
import subprocess
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from reforest_train import export, network

ROOT = Path(__file__).resolve().parents[2]


def reforest_binary():
    for profile in ("release", "debug"):
        p = ROOT / "target" / profile / "reforest"
        if p.exists():
            return p
    subprocess.run(["cargo", "build", "--release", "--bin", "reforest"], cwd=ROOT, check=True)
    return ROOT / "target" / "release" / "reforest"


def inspect_inputs():
    """The two observations `reforest model inspect` feeds (src/model_cmd.rs)."""
    camera = np.zeros((2, 1, 16, 16), np.float32)
    camera[1] = 0.5
    vector = np.zeros((2, 30), np.float32)
    vector[1] = np.arange(30, dtype=np.float32) / 29.0 - 0.5
    return camera, vector


def test_exported_policy_matches_jax_in_the_rust_runtime(tmp_path):
    params = network.init(jax.random.PRNGKey(7), hidden=128)
    # Random, not tiny, heads: the comparison must see real numbers.
    params["mu"]["w"] = jax.random.normal(jax.random.PRNGKey(8), params["mu"]["w"].shape) * 0.3
    params["logits"]["w"] = jax.random.normal(jax.random.PRNGKey(9), params["logits"]["w"].shape)
    path = export.to_onnx(params, tmp_path / "policy.onnx")
    out = subprocess.run([str(reforest_binary()), "model", "inspect", "--json", str(path)],
                         capture_output=True, text=True, check=True)
    rust = json.loads(out.stdout)["test_inference"]
    camera, vector = inspect_inputs()
    cont, disc = network.deterministic(params, jnp.asarray(camera), jnp.asarray(vector))
    rust_cont = np.array(rust["continuous"], np.float32).reshape(2, 3)
    assert np.abs(rust_cont - np.asarray(cont)).max() <= 1e-5, (rust_cont, cont)
    assert np.abs(np.asarray(cont)).max() > 1e-3
    assert np.array_equal(np.array(rust["discrete"]).reshape(2, 2), np.asarray(disc))
