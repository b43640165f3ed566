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
from reforest_train.observation import CAMERA_SHAPE, VECTOR_LEN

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
    camera = np.zeros((2, *CAMERA_SHAPE), np.float32)
    camera[1] = 0.5
    vector = np.zeros((2, VECTOR_LEN), np.float32)
    vector[1] = np.arange(VECTOR_LEN, dtype=np.float32) / 29.0 - 0.5  # model_cmd.rs's ramp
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


def test_exported_graph_matches_jax_on_textured_cameras(tmp_path):
    """The inspect inputs above are flat greys, which cannot tell a transposed pooling or a
    channel order mix-up from the real thing. onnx's reference evaluator runs the same file
    on random cameras, for both encoders (per-pixel layer and raw pooled greys)."""
    from onnx.reference import ReferenceEvaluator

    rng = np.random.default_rng(3)
    camera = rng.uniform(0.0, 1.0, (5, *CAMERA_SHAPE)).astype(np.float32)
    vector = rng.uniform(-1.0, 1.0, (5, VECTOR_LEN)).astype(np.float32)
    for ramps in (True, False):
        params = network.init(jax.random.PRNGKey(11), hidden=64, pixel_ramps=ramps)
        params["mu"]["w"] = jax.random.normal(jax.random.PRNGKey(12), params["mu"]["w"].shape)
        path = export.to_onnx(params, tmp_path / f"policy{ramps}.onnx")
        (onnx_cont,) = ReferenceEvaluator(str(path)).run(
            ["deterministic_continuous_actions"], {"obs_0": camera, "obs_1": vector})
        cont, _ = network.deterministic(params, jnp.asarray(camera), jnp.asarray(vector))
        assert np.abs(onnx_cont - np.asarray(cont)).max() <= 1e-5, ramps
        assert np.abs(np.asarray(cont)).std() > 1e-2, "the outputs must differ between inputs"


def test_pixel_ramps_are_fixed():
    """The per-pixel ramps are part of the exported graph but never trained: no gradient
    reaches them, while the layer above them learns."""
    params = network.init(jax.random.PRNGKey(5))
    camera = jnp.asarray(np.random.default_rng(5).uniform(0, 1, (4, *CAMERA_SHAPE)).astype(np.float32))
    grads = jax.grad(lambda p: network.forward(p, camera, jnp.zeros((4, VECTOR_LEN)))[0].sum())(params)
    assert float(jnp.abs(grads["pix"]["w"]).max()) == 0.0
    assert float(jnp.abs(grads["pix"]["b"]).max()) == 0.0
    assert float(jnp.abs(grads["cam"]["w"]).max()) > 0.0
    assert np.allclose(np.asarray(params["pix"]["b"]) / -np.asarray(params["pix"]["w"]),
                       network.RAMP_KNOTS)
