//! Real ML-Agents exports on ONNX Runtime, rewritten as on tract: the same checks as
//! `mlagents_tract.rs`, in a process of their own (`ort` binds one backend per process). The
//! library comes from `scripts/vendor-onnxruntime`, run here when it is missing.

#[path = "common/exports.rs"]
mod exports;
#[path = "common/onnxruntime.rs"]
mod onnxruntime;

use onnxruntime::vendored;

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
