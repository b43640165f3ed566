//! `reforest-agent`: the per-drone runtime that flies one vehicle.
//!
//! One agent process runs per drone. It connects to its vehicle over MAVLink, builds the
//! paper's observation (`paper-v1`: two stacked 15-feature frames plus the 16 x 16 camera)
//! from decoded telemetry, the camera frame and the radio inbox, runs an ONNX policy, talks to
//! its neighbours over a mesh-radio transport, and sends only forward / yaw / climb setpoints
//! and drop / save-location actions above the autopilot's PID layer.
//!
//! `sim` and `agent` never depend on each other: they meet only through MAVLink bytes and the
//! vocabulary in `reforest-bridge`.
//!
//! Layout:
//! - [`observation`] — the one function that builds `paper-v1` from a telemetry snapshot.
//! - [`policy`] — the [`policy::Policy`] trait, [`policy::from_spec`], the scripted baseline
//!   and the random policy.
//! - [`mlagents`] — the ML-Agents ONNX interface, and a builder for models in it.
//! - [`onnx_policy`] — ONNX policies through `ort` on tract or ONNX Runtime, checked at load.
//! - [`onnx_rewrite`] — reads a model's declared interface and rewrites its random nodes
//!   (tract has no `Multinomial`; sampled draws come from the scenario seed).
//! - [`onnx_writer`] — a small ONNX (protobuf) writer for test and reference models.
//! - [`radio`] — the mesh-radio transport trait, the simulator's medium, a UDP multicast mesh
//!   gated at the receiver.
//! - [`core`] — the agent's control core without I/O: bring-up, one decision per frame,
//!   re-take-off, link-loss recovery.
//! - [`runtime`] — the core over a UDP MAVLink link and a radio transport (tokio), with logging.

pub mod core;
pub mod mlagents;
pub mod observation;
#[cfg(feature = "onnx")]
pub mod onnx_policy;
pub mod onnx_rewrite;
pub mod onnx_writer;
#[cfg(all(feature = "onnx", feature = "onnxruntime"))]
mod ort_dylib;
#[cfg(feature = "onnx")]
mod ort_patch;
pub mod policy;
pub mod radio;
#[cfg(feature = "runtime")]
pub mod runtime;

/// The observation layout this runtime builds, as named in the design and model cards.
pub const OBSERVATION_LAYOUT: &str = observation::LAYOUT;
