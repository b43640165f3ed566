//! `reforest-agent`: the per-drone runtime that flies one vehicle.
//!
//! One agent process runs per drone. It connects to its vehicle over MAVLink, builds the
//! paper's observation (`paper-v1`: two stacked 15-feature frames plus the 16 x 16 camera)
//! from decoded telemetry, the camera frame and the radio inbox, runs an ONNX policy, talks to
//! its neighbours over a mesh-radio transport, and sends only forward / yaw / climb setpoints
//! and drop / save-location actions above the autopilot's PID layer.
//!
//! Status: the observation builder, the model-free policies, the control core and the UDP
//! runtime are here; the policies, the radio transports and the
//! runtime arrive with the rest of the agent-runtime issue. `sim` and `agent` never depend on
//! each other: they meet only through MAVLink bytes and the vocabulary in `reforest-bridge`.
//!
//! Layout:
//! - [`observation`] — the one function that builds `paper-v1` from a telemetry snapshot.
//! - [`policy`] — the [`policy::Policy`] trait, the scripted baseline and the random policy (ONNX planned).
//! - `radio` (planned) — the mesh-radio transport trait, simulated medium and UDP.
//! - [`core`] — the agent's control core without I/O: bring-up, one decision per frame, re-take-off.
//! - [`runtime`] — the core over a UDP MAVLink link and the radio medium (tokio), with logging.

pub mod core;
pub mod mlagents;
pub mod observation;
pub mod onnx_policy;
pub mod onnx_writer;
#[cfg(feature = "onnxruntime")]
mod ort_dylib;
pub mod policy;
pub mod radio;
pub mod runtime;

/// The observation layout this runtime builds, as named in the design and model cards.
pub const OBSERVATION_LAYOUT: &str = observation::LAYOUT;
