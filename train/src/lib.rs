//! `reforest-train`: the world the trainer learns in, batched.
//!
//! [`VecEnv`] steps many worlds of many drones per call. Each drone's observation comes from
//! the agent's own builder ([`reforest_agent::observation::ObservationBuilder`]) fed with the
//! telemetry its simulated vehicle reports ([`reforest_sim::vehicle::Vehicle::report`], the
//! messages SITL sends over MAVLink, applied to the agent's [`reforest_bridge::Telemetry`]):
//! the policy sees in training what it sees in SITL. Actions go to the world directly, as the
//! paper's environment takes them (no bring-up, no autopilot mode logic: a climb action
//! lifts a landed drone off).
//!
//! With the `python` feature this crate is the Python module `reforest_train._native`
//! (built by maturin; see `train/README.md`).

#[cfg(feature = "python")]
mod python;
pub mod vec_env;

pub use vec_env::{VecEnv, VecEnvConfig};
