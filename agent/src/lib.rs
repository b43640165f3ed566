//! `reforest-agent`: the per-drone runtime that flies one vehicle.
//!
//! One agent process runs per drone. It connects to its vehicle over MAVLink, builds the
//! paper's observation (`paper-v1`: two stacked 15-feature frames plus the 16 x 16 camera)
//! from decoded telemetry, the camera frame and the radio inbox, runs an ONNX policy, talks to
//! its neighbours over a mesh-radio transport, and sends only forward / yaw / climb setpoints
//! and drop / save-location actions above the autopilot's PID layer.
//!
//! Status: skeleton. The runtime arrives with the agent-runtime issue; this crate already
//! exists so that the workspace seams (`sim` and `agent` meet only through MAVLink bytes and
//! the vocabulary in `reforest-bridge`) are fixed from the start.
//!
//! Layout (planned):
//! - `observation` — the one function that builds `paper-v1` from telemetry.
//! - `policy` — the `Policy` trait, ONNX (ort + tract / onnxruntime), scripted and random.
//! - `radio` — the mesh-radio transport trait and its UDP / simulated-medium implementations.
//! - `runtime` — the control loop over a MAVLink connection.

/// The observation layout this runtime will build, as named in the design and model cards.
pub const OBSERVATION_LAYOUT: &str = "paper-v1";
