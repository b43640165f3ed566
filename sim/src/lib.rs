//! `reforest-sim`: the paper's reforestation world for N drones, as a pure, deterministic
//! core that the MAVLink flight stack, the agent's evaluator and the Python trainer all drive.
//!
//! Apart from [`server`], the thin tokio layer that puts the vehicles on the network, nothing
//! here reads the wall clock, touches a socket or a file: every function takes values (and
//! `dt`) in and gives values out, and every random draw comes from the scenario seed, so
//! the same `(seed, difficulty)` gives the same bits on every machine (transcendental
//! functions come from `libm`, not the platform's maths library, for that reason).
//!
//! Frame: x east, y north, z up (ENU), metres, origin at the map centre; yaw is NED
//! (0 = north, clockwise positive) so it maps straight onto MAVLink's `ATTITUDE.yaw`.
//!
//! Layout:
//! - [`config`] — [`ScenarioConfig`]: TOML with defaults, validated with errors naming field,
//!   value and range.
//! - [`terrain`] — fractal-noise height field, difficulty relief and valley, bilinear queries.
//! - [`forest`] — fertility mask, tree placement, nearest-tree spatial index.
//! - [`world`] — one generated [`World`]: terrain, ground cover, trees, station, camera texture.
//! - [`reward`] — the reward terms as pure functions.
//! - [`flight`] — multirotor point mass under a cascaded PID layer, ground and fence contact.
//! - [`camera`] — the 16 x 16 downward camera over a precomputed mip pyramid.
//! - [`radio`] — k-nearest neighbour network and the radio medium (loss, latency).
//! - [`env`](mod@env) — [`Env`]: reset and step N drones, counters, terminal events.
//! - [`render`] — the paper's pictures as RGB images and PNG bytes.
//! - [`hash`] — fixed FNV-1a fingerprints and seed streams.
//! - [`vehicle`] — one ArduCopter-compatible MAVLink vehicle per drone, a pure core.
//! - [`params`] — the vehicle's parameter table.
//! - [`server`] — the thin tokio layer: sockets, clocks, routing, tlog (the only I/O here).

pub mod camera;
pub mod config;
pub mod coverage;
pub mod env;
pub mod flight;
pub mod forest;
pub mod hash;
pub mod params;
pub mod radio;
pub mod render;
pub mod reward;
pub mod server;
pub mod terrain;
pub mod vehicle;
pub mod world;

pub use config::{ConfigError, ScenarioConfig};
pub use env::{Action, Env, StepResult};
pub use world::World;
