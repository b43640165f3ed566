"""Parity: the exported ONNX file run by the Rust runtime (`reforest model inspect --json`, on
tract) gives the JAX policy's deterministic actions on the same observations, within 1e-5."""

import json
import os
import subprocess
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from reforest_train import export, network
from reforest_train import observation as ob
from reforest_train.observation import CAMERA_SHAPE, VECTOR_LEN

LAYOUTS = [ob.LAYOUT, ob.V2_LAYOUT]

ROOT = Path(__file__).resolve().parents[2]


def reforest_binary():
    for profile in ("release", "debug"):
        p = ROOT / "target" / profile / "reforest"
        if p.exists():
            return p
    subprocess.run(["cargo", "build", "--release", "--bin", "reforest"], cwd=ROOT, check=True)
    return ROOT / "target" / "release" / "reforest"


def inspect_inputs(layout=ob.LAYOUT):
    """The two observations `reforest model inspect` feeds (src/model_cmd.rs)."""
    n = ob.vector_len(layout)
    camera = np.zeros((2, *CAMERA_SHAPE), np.float32)
    camera[1] = 0.5
    vector = np.zeros((2, n), np.float32)
    vector[1] = np.arange(n, dtype=np.float32) / (n - 1) - 0.5  # model_cmd.rs's ramp
    return camera, vector


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("normalize", [False, True])
def test_exported_policy_matches_jax_in_the_rust_runtime(tmp_path, layout, normalize):
    params = network.init(jax.random.PRNGKey(7), hidden=128, layout=layout, normalize=normalize)
    # Random, not tiny, heads: the comparison must see real numbers.
    params["mu"]["w"] = jax.random.normal(jax.random.PRNGKey(8), params["mu"]["w"].shape) * 0.3
    params["logits"]["w"] = jax.random.normal(jax.random.PRNGKey(9), params["logits"]["w"].shape)
    if normalize:
        # A standardisation far from the identity, which the export folds into h1.
        n = network.own_len(layout)
        params["norm"] = {"mean": jax.random.normal(jax.random.PRNGKey(10), (n,)) * 0.3,
                          "std": jnp.exp(jax.random.normal(jax.random.PRNGKey(11), (n,)))}
    path = export.to_onnx(params, tmp_path / "policy.onnx")
    out = subprocess.run([str(reforest_binary()), "model", "inspect", "--json", str(path)],
                         capture_output=True, text=True, check=True)
    report = json.loads(out.stdout)
    assert report["layout"] == layout, "the runtime picks the layout from the model's inputs"
    rust = report["test_inference"]
    camera, vector = inspect_inputs(layout)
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
    for ramps, layout in ((True, ob.LAYOUT), (False, ob.LAYOUT), (True, ob.V2_LAYOUT)):
        vector = rng.uniform(-1.0, 1.0, (5, ob.vector_len(layout))).astype(np.float32)
        if layout == ob.V2_LAYOUT:  # presence flags are 0 or 1, some slots empty
            vector[:, ob.V2_PRESENT] = rng.uniform(size=(5, len(ob.V2_PRESENT))) < 0.6
        params = network.init(jax.random.PRNGKey(11), hidden=64, pixel_ramps=ramps, layout=layout)
        params["mu"]["w"] = jax.random.normal(jax.random.PRNGKey(12), params["mu"]["w"].shape)
        path = export.to_onnx(params, tmp_path / f"policy{ramps}{layout}.onnx")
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


def test_paper_v2_messages_are_pooled_over_slots_and_absent_ones_are_ignored():
    """Message passing: the order of the neighbours does not change the action, an empty slot's
    contents are never read, and a message does change it."""
    params = network.init(jax.random.PRNGKey(21), hidden=64, layout=ob.V2_LAYOUT)
    params["mu"]["w"] = jax.random.normal(jax.random.PRNGKey(22), params["mu"]["w"].shape)
    rng = np.random.default_rng(4)
    camera = jnp.asarray(rng.uniform(0, 1, (1, *CAMERA_SHAPE)).astype(np.float32))
    v = rng.uniform(-1, 1, ob.V2_VECTOR_LEN).astype(np.float32)
    slot = lambda f, j: ob.V2_SLOTS.reshape(ob.FRAME_STACK, ob.V2_MESSAGES, -1)[f, j]
    present = ob.V2_MESSAGE_NAMES.index("present")
    for f in range(ob.FRAME_STACK):
        v[slot(f, 0)[present]], v[slot(f, 1)[present]], v[slot(f, 2)[present]] = 1, 1, 0
    mu = lambda x: np.asarray(network.forward(params, camera, jnp.asarray(x[None]))[0])[0]
    swapped = v.copy()
    swapped[slot(1, 0)], swapped[slot(1, 1)] = v[slot(1, 1)], v[slot(1, 0)]
    assert np.allclose(mu(swapped), mu(v), atol=1e-6), "permutation-invariant"
    junk = v.copy()
    junk[slot(1, 2)[present + 1:]] = [5.0, -3.0, 2.0]  # an absent slot's features
    assert np.allclose(mu(junk), mu(v), atol=1e-6), "absent slots are not read"
    silent = v.copy()
    silent[slot(1, 0)] = 0.0
    assert np.abs(mu(silent) - mu(v)).max() > 1e-4, "a message changes the action"
    assert network.layout(params) == ob.V2_LAYOUT and network.vector_len(params) == 48
    assert network.layout(network.init(jax.random.PRNGKey(0))) == ob.LAYOUT


def test_the_normaliser_standardises_the_own_features_and_folds_exactly():
    """`fold_norm` is the same function without the "norm" layer, and PPO's running statistics
    give each feature the mean and std of what it has seen."""
    from reforest_train.ppo import observe_norm
    rng = np.random.default_rng(3)
    for layout in LAYOUTS:
        n = network.own_len(layout)
        own = rng.normal(2.0, 0.5, (300, n)).astype(np.float32) * np.arange(1, n + 1)
        stats = {"count": 0, "mean": np.zeros(n), "m2": np.zeros(n)}
        for part in np.array_split(own, 3):
            stats, norm = observe_norm(stats, part)
        assert np.allclose(norm["mean"], own.mean(0), rtol=1e-5)
        assert np.allclose(norm["std"], np.sqrt(own.var(0) + 1e-4), rtol=1e-5)
        params = network.init(jax.random.PRNGKey(1), hidden=32, layout=layout, normalize=True)
        params["norm"] = norm
        camera = jnp.asarray(rng.random((4, *CAMERA_SHAPE)), jnp.float32)
        vector = jnp.asarray(rng.normal(2.0, 1.0, (4, ob.vector_len(layout))), jnp.float32)
        mu, logits, value = network.forward(params, camera, vector)
        folded = network.fold_norm(params)
        assert "norm" not in folded
        mu2, logits2, value2 = network.forward(folded, camera, vector)
        for a, b in ((mu, mu2), (logits, logits2), (value, value2)):
            assert np.abs(np.asarray(a) - np.asarray(b)).max() < 1e-4
        # The standardisation does change the function (the test would pass on an identity).
        plain = {k: v for k, v in params.items() if k != "norm"}
        assert np.abs(np.asarray(network.forward(plain, camera, vector)[0]) - np.asarray(mu)).max() > 1e-3
