//! `reforest-bridge`: the one place that knows the MAVLink vocabulary.
//!
//! It maps the paper's high-level commands (forward speed, yaw rate, climb rate, drop seed)
//! and the telemetry an agent needs onto MAVLink messages, per autopilot flavour. It has no
//! I/O and no async runtime, so the simulator's vehicles, the agent and tests share exactly
//! one encoding.
//!
//! | command | ArduPilot Copter (GUIDED, custom mode 4) | PX4 (OFFBOARD, main mode 6) |
//! |---|---|---|
//! | forward / yaw / climb ([`Setpoint`]) | SET_POSITION_TARGET_LOCAL_NED, frame BODY_NED (8), mask 0x05C7: vx = forward, vy = 0, vz = -climb, yaw_rate | the same message, frame and mask; must already stream at > 2 Hz before OFFBOARD is accepted |
//! | drop seed ([`DropSeed`]) | COMMAND_LONG MAV_CMD_DO_GRIPPER (211), p1 = 1, p2 = 0 (release) | the same (PX4 payload / gripper) |
//! | external-control mode | MAV_CMD_DO_SET_MODE p1 = 1, p2 = 4 (or SET_MODE custom_mode 4) | MAV_CMD_DO_SET_MODE p1 = 1, p2 = 6 (main), p3 = 0 |
//! | arm / take off | MAV_CMD_COMPONENT_ARM_DISARM p1 = 1; MAV_CMD_NAV_TAKEOFF p7 = altitude (m) | arm the same; PX4 climbs from the setpoint stream |
//! | save location | radio, not autopilot: DEBUG_VECT `RF_MEM` ([`medium`]) | the same |
//!
//! **Lockstep contract.** In lockstep the simulator stamps each decision step's telemetry
//! (LOCAL_POSITION_NED and the rest) with that step's `time_boot_ms`. A controller answers a
//! step by sending a SET_POSITION_TARGET_LOCAL_NED whose `time_boot_ms` equals the step's (any
//! DO_GRIPPER for that step goes before it). The world advances one step once every live
//! controller has answered the latest step, or after a timeout; a controller silent past the
//! timeout is no longer waited for until it answers again. Before the first step every
//! vehicle's controller is waited for (the first telemetry is repeated, byte for byte, until
//! it answers). A controller that also talks on the radio medium sends its radio message
//! before its answer; the simulator takes every queued radio datagram before it steps.
//!
//! Known limitations: COMMAND_ACK, MISSION_COUNT and STATUSTEXT carry no MAVLink 2 extension
//! fields (the `mavlink` crate's generated dialect omits them; receivers read them as zero).
//!
//! Layout:
//! - [`time`] — [`SimTime`], the one injected clock type of the workspace.
//! - [`frame`] — sans-IO framing: a decoder fed any chunking, and the encoder.
//! - [`vocab`] — modes, [`Setpoint`], [`DropSeed`], commands, and parsing position targets.
//! - [`telemetry`] — the agent's [`Telemetry`] snapshot and which message fills which field.
//! - [`image`] — the camera over the image transmission protocol.
//! - [`medium`] — the radio medium's messages.
//! - [`geo`] — ENU / NED / WGS84 conversions.
//! - [`seed`] — sub-seeds of the scenario seed, one per random stream.
//! - [`tlog`] — reading a recorded `.tlog`.

pub mod frame;
pub mod geo;
pub mod image;
pub mod medium;
pub mod seed;
pub mod signing;
pub mod telemetry;
pub mod time;
pub mod tlog;
pub mod vocab;

pub use mavlink;
pub use mavlink::dialects::ardupilotmega as dialect;
pub use telemetry::Telemetry;
pub use time::SimTime;
pub use vocab::{Autopilot, CopterMode, DropSeed, Setpoint};

/// Component id of a vehicle's autopilot (MAV_COMP_ID_AUTOPILOT1), ArduPilot's and PX4's.
pub const AUTOPILOT_COMPONENT_ID: u8 = 1;

/// MAVLink system id of drone `index` (0-based) in a reforest swarm: ArduPilot SITL numbering.
pub const fn sysid_of_drone(index: u8) -> u8 {
    index + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sysids_start_at_one() {
        assert_eq!(sysid_of_drone(0), 1);
        assert_eq!(sysid_of_drone(9), 10);
    }
}
