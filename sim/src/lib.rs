//! `reforest-sim`: the paper's reforestation world for N drones and the ArduCopter-like
//! vehicles that fly in it, as pure, deterministic cores, plus the thin tokio server that puts
//! them on the network.
//!
//! Nothing outside [`server`] reads the wall clock, touches a socket or a file: every function
//! takes values (and `dt`) in and gives values out, and every random draw comes from the
//! scenario seed, so the same `(seed, difficulty)` gives the same bits on every machine
//! (transcendental functions come from `libm`, not the platform's maths library, for that
//! reason).
//!
//! Frame: x east, y north, z up (ENU), metres, origin at the map centre; yaw is NED
//! (0 = north, clockwise positive) so it maps straight onto MAVLink's `ATTITUDE.yaw`. The
//! rotations between the body frame and ENU are [`reforest_bridge::geo`]'s.
//!
//! Rooms, by concern:
//! - [`world`] — the pure world core: config, terrain, forest, reward, flight model, camera,
//!   coverage, radio medium, the [`Env`] that steps N drones. No tokio; the Python module
//!   links only this, [`vehicle`] and [`fleet`].
//! - [`vehicle`] — one ArduCopter-compatible MAVLink vehicle per drone, a pure core: protocol
//!   services, modes and failsafes, navigation, telemetry, parameters.
//! - [`fleet`] — the one fleet stepper: the world plus one vehicle per drone, with `handle`,
//!   `tick` and the lockstep rule as plain functions, time injected. The server, the
//!   in-process evaluator, the training binding and the tests all drive it.
//! - [`server`] (feature `server`) — the tokio layer: sockets, clocks, tlog, radio relay.
//! - [`render`] — the paper's pictures: drawing primitives apart from the figures.
//! - [`view`] — what a live view shows of the fleet, one frame per step, as plain values.

pub mod fleet;
pub mod render;
#[cfg(feature = "server")]
pub mod server;
pub mod vehicle;
pub mod view;
pub mod world;

pub use world::World;
pub use world::config::{ConfigError, ScenarioConfig};
pub use world::env::{Action, Env, StepResult};
