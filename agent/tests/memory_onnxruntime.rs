//! The bundled policy on ONNX Runtime: 100,000 decisions, deterministic and sampled, and the
//! process stays within 2 MB of its size after warm-up (regression: `ort` rc.14 leaked one
//! `OrtTypeInfo` per output per run, 2.1 KB a decision; see `ort_patch`). One test, its own
//! process. The library: `scripts/vendor-onnxruntime`, run here when it is missing.

#[path = "common/memory.rs"]
mod memory;
#[path = "common/onnxruntime.rs"]
mod onnxruntime;

use reforest_agent::onnx_policy::{Actions, Backend};

#[test]
fn a_hundred_thousand_decisions_keep_memory_flat_on_onnxruntime() {
    memory::decisions_keep_memory_flat(onnxruntime::vendored(), Actions::Deterministic);
    memory::decisions_keep_memory_flat(Backend::OnnxRuntime, Actions::Sampled { seed: 1 });
}
