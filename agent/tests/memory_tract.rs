//! The bundled policy on tract: 100,000 decisions, deterministic and sampled, and the process
//! stays within 2 MB of its size after warm-up (regression: `ort` rc.14 leaked one type info
//! per output per run, 0.65 KB a decision; see `ort_patch`). One test, its own process.

#[path = "common/memory.rs"]
mod memory;

use reforest_agent::onnx_policy::{Actions, Backend};

#[test]
fn a_hundred_thousand_decisions_keep_memory_flat_on_tract() {
    memory::decisions_keep_memory_flat(Backend::Tract, Actions::Deterministic);
    memory::decisions_keep_memory_flat(Backend::Tract, Actions::Sampled { seed: 1 });
}
