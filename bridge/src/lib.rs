//! `reforest-bridge`: the one place that knows the MAVLink vocabulary.
//!
//! It maps the paper's high-level commands (forward speed, yaw rate, climb rate, drop seed)
//! and the vehicle telemetry an agent needs onto MAVLink messages, per autopilot flavour
//! (ArduPilot Copter in GUIDED, PX4 in OFFBOARD). It has no I/O and no async runtime, so the
//! simulator's vehicle server, the agent and tests all share exactly one encoding.
//!
//! Status: the shared time type only. The message mapping table (command -> ArduPilot
//! message -> PX4 message) arrives with the MAVLink flight-stack issue.
//!
//! Layout:
//! - [`time`] — [`SimTime`], the one injected clock type of the workspace.

pub mod time;

pub use time::SimTime;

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
