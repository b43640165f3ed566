//! One policy, many decisions, flat memory: shared by the backends' memory test binaries, each
//! its own process so that nothing else allocates while the resident size is read.

use std::path::Path;

use reforest_agent::observation::Observation;
use reforest_agent::onnx_policy::{Actions, Backend, OnnxPolicy};
use reforest_agent::policy::Policy;

/// Decisions flown after the warm-up.
pub const DECISIONS: usize = 100_000;
/// Growth allowed after the warm-up, KB.
pub const BUDGET_KB: u64 = 2 * 1024;

/// VmRSS of this process, KB (None where /proc is not).
pub fn resident_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The bundled policy on `backend`, one drone (as an agent process runs it), sampled or not:
/// the resident size after `DECISIONS` decisions exceeds the size after the warm-up by at most
/// `BUDGET_KB`. Returns the growth, KB.
pub fn decisions_keep_memory_flat(backend: Backend, actions: Actions) -> u64 {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/mac_0-99.onnx");
    let mut policy = OnnxPolicy::load(&model, backend, actions).expect("the bundled model loads");
    let mut obs = Observation::default();
    let mut out = Vec::new();
    let mut decide = |n: usize, obs: &mut Observation| {
        for i in 0..n {
            obs.vector[0] = (i % 100) as f32 / 100.0;
            policy
                .act_for(&[0], std::slice::from_ref(obs), &mut out)
                .expect("acts");
        }
    };
    decide(2_000, &mut obs);
    let before = resident_kb().expect("/proc/self/status has VmRSS");
    decide(DECISIONS, &mut obs);
    let grown = resident_kb().expect("VmRSS").saturating_sub(before);
    assert!(
        grown <= BUDGET_KB,
        "{backend}: {DECISIONS} decisions grew the process by {grown} KB (budget {BUDGET_KB} KB)"
    );
    grown
}
