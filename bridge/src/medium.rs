//! The radio medium's messages: what an agent's mesh radio sends and receives, in MAVLink.
//!
//! | direction | message | fields |
//! |---|---|---|
//! | agent -> medium | HEARTBEAT from (sysid = drone, compid 191) | registers the agent's radio address |
//! | agent -> medium | DEBUG_VECT `RF_MEM` | x, y, z = saved location, m, ENU; `time_usec` = sim time |
//! | agent -> peers (UDP transport) | DEBUG_VECT `RF_POS` | x, y, z = sender position, m, ENU, for range gating |
//! | medium -> agent | DEBUG_VECT `RF_NBR` from (sysid = the neighbour) | x, y, z = that neighbour's memory, m, ENU |
//!
//! In SITL the simulator is the medium: it relays, after each decision step, the memory of at
//! most the 3 nearest drones within 200 m to each agent (loss and latency from the world
//! core). DEBUG_VECT is a standard message that pymavlink and MAVProxy print as they are.

use mavlink::dialects::ardupilotmega::{DEBUG_VECT_DATA, MavMessage};

/// Component id of the agent's radio (MAV_COMP_ID_ONBOARD_COMPUTER).
pub const RADIO_COMPONENT_ID: u8 = 191;
/// Name of a memory broadcast.
pub const NAME_MEMORY: &str = "RF_MEM";
/// Name of a position beacon (real-radio transport).
pub const NAME_POSITION: &str = "RF_POS";
/// Name of a relayed neighbour memory.
pub const NAME_NEIGHBOUR: &str = "RF_NBR";

/// A radio payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RadioPayload {
    /// A saved location, m, ENU.
    Memory([f32; 3]),
    /// The sender's position, m, ENU.
    Position([f32; 3]),
    /// A neighbour's memory relayed by the medium, m, ENU.
    Neighbour([f32; 3]),
}

/// As a DEBUG_VECT stamped `time_usec`.
pub fn to_message(payload: RadioPayload, time_usec: u64) -> MavMessage {
    let (name, v) = match payload {
        RadioPayload::Memory(v) => (NAME_MEMORY, v),
        RadioPayload::Position(v) => (NAME_POSITION, v),
        RadioPayload::Neighbour(v) => (NAME_NEIGHBOUR, v),
    };
    MavMessage::DEBUG_VECT(DEBUG_VECT_DATA {
        time_usec,
        x: v[0],
        y: v[1],
        z: v[2],
        name: name.into(),
    })
}

/// Back from a message; `None` for anything that is not a finite radio payload.
pub fn from_message(msg: &MavMessage) -> Option<RadioPayload> {
    let MavMessage::DEBUG_VECT(d) = msg else {
        return None;
    };
    let v = [d.x, d.y, d.z];
    if !v.iter().all(|c| c.is_finite()) {
        return None;
    }
    match d.name.to_str().ok()?.trim_end_matches('\0') {
        NAME_MEMORY => Some(RadioPayload::Memory(v)),
        NAME_POSITION => Some(RadioPayload::Position(v)),
        NAME_NEIGHBOUR => Some(RadioPayload::Neighbour(v)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payloads_round_trip_and_junk_is_refused() {
        for p in [
            RadioPayload::Memory([1.0, 2.0, 3.0]),
            RadioPayload::Position([-4.0, 5.0, 60.0]),
            RadioPayload::Neighbour([0.0; 3]),
        ] {
            assert_eq!(from_message(&to_message(p, 99)), Some(p));
        }
        let nan = to_message(RadioPayload::Memory([f32::NAN, 0.0, 0.0]), 0);
        assert_eq!(from_message(&nan), None);
        let other = MavMessage::DEBUG_VECT(DEBUG_VECT_DATA {
            name: "OTHER".into(),
            ..Default::default()
        });
        assert_eq!(from_message(&other), None);
    }
}
