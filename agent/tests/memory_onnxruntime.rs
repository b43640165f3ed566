//! The bundled policy on ONNX Runtime: 100,000 decisions, deterministic and sampled, and the
//! process stays within 2 MB of its size after warm-up (regression: `ort` rc.14 leaked one
//! `OrtTypeInfo` per output per run, ~1.9 KB a decision; see `ort_patch`). One test, its own
//! process. The library: `scripts/vendor-onnxruntime`, run here when it is missing.

#[path = "common/memory.rs"]
mod memory;

use reforest_agent::onnx_policy::{Actions, Backend};

#[test]
fn a_hundred_thousand_decisions_keep_memory_flat_on_onnxruntime() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    if !root.join("vendor/onnxruntime-1.31.1").is_dir() {
        let status = std::process::Command::new("bash")
            .arg(root.join("scripts/vendor-onnxruntime"))
            .status()
            .expect("scripts/vendor-onnxruntime runs");
        assert!(status.success(), "installing ONNX Runtime from PyPI failed");
    }
    memory::decisions_keep_memory_flat(Backend::OnnxRuntime, Actions::Deterministic);
    memory::decisions_keep_memory_flat(Backend::OnnxRuntime, Actions::Sampled { seed: 1 });
}
