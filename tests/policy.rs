//! ONNX policies through the CLI: `reforest model inspect` on good and bad files, and the two
//! backends agreeing. `ort` binds one backend per process, so each backend runs in its own
//! `reforest` process. The ONNX Runtime library comes from the PyPI wheel, installed into
//! `vendor/` by `scripts/vendor-onnxruntime` (which `.ci/run` runs first; this test runs it
//! too when the library is missing).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use common::{fails, json_of, reforest, stdout_of};
use reforest_agent::mlagents::{ModelSpec, build_model};

/// The vendored ONNX Runtime, installed on first use.
fn onnxruntime() -> &'static Path {
    static LIB: OnceLock<PathBuf> = OnceLock::new();
    LIB.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let lib = root.join("vendor/onnxruntime-1.31.1/onnxruntime/capi/libonnxruntime.so.1.31.1");
        if !lib.is_file() {
            let status = Command::new("bash")
                .arg(root.join("scripts/vendor-onnxruntime"))
                .status()
                .expect("scripts/vendor-onnxruntime runs");
            assert!(status.success(), "installing ONNX Runtime from PyPI failed");
        }
        assert!(lib.is_file(), "{} missing", lib.display());
        lib
    })
}

fn write_model(dir: &Path, name: &str, spec: &ModelSpec) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, build_model(spec)).expect("write model");
    p
}

/// A model whose vector input has `len` features instead of 30.
fn wrong_vector_model(dir: &Path, name: &str, len: usize) -> PathBuf {
    let spec = ModelSpec {
        vector_len: len,
        ..ModelSpec::default()
    };
    write_model(dir, name, &spec)
}

fn inspect_json(model: &Path, backend: &str) -> serde_json::Value {
    json_of(
        reforest()
            .args(["model", "inspect", "--json", "--backend", backend])
            .arg(model)
            .env("ORT_DYLIB_PATH", onnxruntime()),
    )
}

#[test]
fn tract_and_onnxruntime_agree_within_1e_5() {
    let dir = tempfile::tempdir().expect("tmp");
    let specs = [
        ("reference.onnx", ModelSpec::default()),
        (
            "masked_memory.onnx",
            ModelSpec {
                seed: 3,
                action_masks: true,
                memory_size: 16,
                ..ModelSpec::default()
            },
        ),
        (
            "dense.onnx",
            ModelSpec {
                seed: 9,
                conv_encoder: false,
                hidden: 64,
                ..ModelSpec::default()
            },
        ),
    ];
    for (name, spec) in specs {
        let model = write_model(dir.path(), name, &spec);
        let t = inspect_json(&model, "tract");
        let o = inspect_json(&model, "onnxruntime");
        assert_eq!(t["backend"], "tract");
        assert_eq!(o["backend"], "onnxruntime");
        assert_eq!(t["inputs"], o["inputs"], "{name}: same interface");
        assert_eq!(t["memory_size"], spec.memory_size);
        let tc = t["test_inference"]["continuous"]
            .as_array()
            .expect("values");
        let oc = o["test_inference"]["continuous"]
            .as_array()
            .expect("values");
        assert_eq!(tc.len(), 6, "two observations x three actions");
        let mut max_diff = 0.0f64;
        for (a, b) in tc.iter().zip(oc) {
            let (a, b) = (a.as_f64().expect("f"), b.as_f64().expect("f"));
            max_diff = max_diff.max((a - b).abs());
        }
        assert!(
            max_diff <= 1e-5,
            "{name}: tract and onnxruntime differ by {max_diff}"
        );
        assert!(
            tc.iter().any(|v| v.as_f64().is_some_and(|v| v != 0.0)),
            "{name}: a model that answers something"
        );
        assert_eq!(
            t["test_inference"]["discrete"], o["test_inference"]["discrete"],
            "{name}: same discrete actions"
        );
    }
}

#[test]
fn model_inspect_prints_the_interface_and_refuses_bad_files() {
    let dir = tempfile::tempdir().expect("tmp");
    let good = write_model(dir.path(), "good.onnx", &ModelSpec::default());
    let text = stdout_of(reforest().args(["model", "inspect"]).arg(&good));
    for want in [
        "fits observation layout paper-v1",
        "obs_0",
        "[B,1,16,16]",
        "obs_1",
        "[B,30]",
        "deterministic_continuous_actions",
        "memory_size 0",
        "test inference",
    ] {
        assert!(text.contains(want), "{want} missing from:\n{text}");
    }

    let bad = wrong_vector_model(dir.path(), "bad.onnx", 29);
    let err = fails(reforest().args(["model", "inspect"]).arg(&bad));
    assert!(
        err.contains("bad.onnx: `obs_1` has shape [B,29], expected [B,30]"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "one sentence: {err}");

    // A missing library is a clear error that says how to install it.
    let err = fails(
        reforest()
            .args(["model", "inspect", "--backend", "onnxruntime"])
            .arg(&good)
            .env(
                "ORT_DYLIB_PATH",
                dir.path().join("nowhere/libonnxruntime.so"),
            )
            .current_dir(dir.path()),
    );
    assert!(
        err.contains("ONNX Runtime library not found")
            && err.contains("scripts/vendor-onnxruntime"),
        "{err}"
    );
}

#[test]
fn agents_refuse_a_model_that_does_not_fit_before_flying() {
    let dir = tempfile::tempdir().expect("tmp");
    let bad = wrong_vector_model(dir.path(), "wrong.onnx", 31);
    let err = fails(
        reforest()
            .args([
                "sitl",
                "--drones",
                "2",
                "--steps",
                "10",
                "--lockstep",
                "--out",
            ])
            .arg(dir.path().join("run"))
            .arg("--model")
            .arg(&bad),
    );
    assert!(
        err.contains("`obs_1` has shape [B,31], expected [B,30]"),
        "{err}"
    );
    assert!(
        !dir.path().join("run").exists(),
        "nothing started, nothing written"
    );
}

#[test]
fn eval_compare_puts_models_beside_the_baselines() {
    let dir = tempfile::tempdir().expect("tmp");
    let model = write_model(dir.path(), "candidate.onnx", &ModelSpec::default());
    let v = json_of(
        reforest()
            .args([
                "eval",
                "--steps",
                "60",
                "--runs",
                "2",
                "--drones",
                "3",
                "--json",
                "--compare",
            ])
            .arg(&model),
    );
    let policies = v["policies"].as_array().expect("policies");
    let names: Vec<&str> = policies
        .iter()
        .filter_map(|p| p["model"].as_str())
        .collect();
    assert_eq!(names.len(), 3);
    assert_eq!(&names[..2], &["scripted", "random"]);
    assert!(names[2].ends_with("candidate.onnx"));
    for p in policies {
        assert!(
            p["per_episode"]["cumulative reward"]["mean"].is_number(),
            "{p}"
        );
        // Only the random policy draws: the others are deterministic and run once.
        let expected = if p["model"] == "random" { 2 } else { 1 };
        assert_eq!(p["runs"], expected, "{p}");
    }
}
