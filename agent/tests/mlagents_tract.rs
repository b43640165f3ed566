//! Real ML-Agents exports on tract: the rewritten graph against ONNX Runtime's outputs on the
//! original files, sampling against the models' probabilities, and the drone's exports as
//! policies.

#[path = "common/exports.rs"]
mod exports;

use reforest_agent::onnx_policy::Backend;

#[test]
fn deterministic_outputs_match_onnxruntime_on_the_original_files() {
    exports::deterministic_outputs_match_onnxruntime(Backend::Tract);
}

#[test]
fn sampled_actions_follow_the_models_probabilities() {
    exports::sampled_actions_follow_the_model(Backend::Tract);
}

#[test]
fn drone_exports_act_as_onnxruntime_and_sampling_repeats() {
    exports::drone_exports_act_as_onnxruntime(Backend::Tract);
}

#[test]
fn chi_square_tells_a_fair_coin_from_a_loaded_one() {
    assert!(exports::chi_square(&[2010, 1990], &[0.5, 0.5]) < 1.0);
    assert!(exports::chi_square(&[2400, 1600], &[0.5, 0.5]) > 10.83);
}
