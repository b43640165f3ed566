//! Real ML-Agents exports on ONNX Runtime, rewritten as on tract: the same checks as
//! `mlagents_tract.rs`, in a process of their own (`ort` binds one backend per process). The
//! library comes from `scripts/vendor-onnxruntime`, run here when it is missing.

#[path = "common/exports.rs"]
mod exports;

use reforest_agent::onnx_policy::Backend;

fn vendored() -> Backend {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        if !root.join("vendor/onnxruntime-1.31.1").is_dir() {
            let status = std::process::Command::new("bash")
                .arg(root.join("scripts/vendor-onnxruntime"))
                .status()
                .expect("scripts/vendor-onnxruntime runs");
            assert!(status.success(), "installing ONNX Runtime from PyPI failed");
        }
    });
    Backend::OnnxRuntime
}

#[test]
fn deterministic_outputs_match_onnxruntime_on_the_original_files() {
    exports::deterministic_outputs_match_onnxruntime(vendored());
}

#[test]
fn sampled_actions_follow_the_models_probabilities() {
    exports::sampled_actions_follow_the_model(vendored());
}

#[test]
fn drone_exports_act_as_onnxruntime_and_sampling_repeats() {
    exports::drone_exports_act_as_onnxruntime(vendored());
}
