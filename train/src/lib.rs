//! `reforest-train`: the world the trainer learns in, batched, on SITL's flight path.
//!
//! - [`stacks`]: every drone's vehicle core and agent core over one world, joined by an
//!   in-memory MAVLink link ([`Stacks`]); the in-process evaluator flies it too.
//! - [`vec_env`]: [`VecEnv`] steps many worlds of many drones per call, flat arrays in and
//!   out. An action reaches the world as the agent's GUIDED setpoint through the vehicle
//!   core, with the autopilot's bring-up, take-off and failsafes; each drone's observation
//!   comes from the agent's own builder
//!   ([`reforest_agent::observation::ObservationBuilder`]) fed with the telemetry its
//!   vehicle reports: the policy sees and flies in training what it sees and flies in SITL.
//!
//! With the `python` feature this crate is the Python module `reforest_train._native`
//! (built by maturin; see `train/README.md`).

#[cfg(feature = "python")]
mod python;
pub mod stacks;
pub mod vec_env;
pub mod worlds;

pub use stacks::{Link, Stacks};
pub use vec_env::{Buffers, VecEnv, VecEnvConfig};
