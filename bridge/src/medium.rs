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

use crate::geo::Real;

/// The paper's radio range, m.
pub const RANGE_M: f64 = 200.0;
/// The paper's neighbour count: a drone hears at most this many others.
pub const NEIGHBOURS: usize = 3;
/// Most neighbours [`nearest`] keeps, whatever `k` is asked for.
pub const MAX_NEIGHBOURS: usize = 16;

/// The network rule, one for the simulator's medium and the agents' mesh: of `candidates`
/// (a key and a position, ENU m), the keys of the up-to-`k` nearest to `own` within
/// `range_m` (3-D distance, the range inclusive), nearest first, ties broken by the lower
/// key, written to `out` (cleared first); `k` is capped at [`MAX_NEIGHBOURS`]. The order of
/// `candidates` does not matter. Pure: values in, values out, no allocation.
pub fn nearest<T: Real, K: Ord + Copy + Default>(
    own: [T; 3],
    candidates: impl IntoIterator<Item = (K, [T; 3])>,
    range_m: T,
    k: usize,
    out: &mut Vec<K>,
) {
    out.clear();
    let k = k.min(MAX_NEIGHBOURS);
    if k == 0 {
        return;
    }
    let range2 = range_m * range_m;
    // Insertion into a short sorted list on the stack: k is tiny, the swarm may be large.
    let mut best = [(range2, K::default()); MAX_NEIGHBOURS];
    let mut len = 0;
    let before = |a: (T, K), b: (T, K)| a.0 < b.0 || (a.0 == b.0 && a.1 < b.1);
    for (key, q) in candidates {
        let d = [q[0] - own[0], q[1] - own[1], q[2] - own[2]];
        let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        // Out of range (or NaN), or no nearer than the k-th: skip.
        let in_range = d2 <= range2;
        if !in_range || (len == k && !before((d2, key), best[k - 1])) {
            continue;
        }
        let mut at = len.min(k - 1);
        while at > 0 && before((d2, key), best[at - 1]) {
            if at < k {
                best[at] = best[at - 1];
            }
            at -= 1;
        }
        best[at] = (d2, key);
        len = (len + 1).min(k);
    }
    out.extend(best[..len].iter().map(|&(_, key)| key));
}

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
    fn nearest_keeps_the_k_closest_in_range_ties_by_key() {
        let own = [0.0f64, 0.0, 0.0];
        let c = [
            (5u8, [10.0, 0.0, 0.0]),
            (2, [0.0, 10.0, 0.0]), // a tie with 5: the lower key first
            (9, [0.0, 0.0, 3.0]),
            (1, [250.0, 0.0, 0.0]), // out of range
            (4, [0.0, 200.0, 0.0]), // on the range: in
            (7, [f64::NAN, 0.0, 0.0]),
        ];
        let mut out = Vec::new();
        nearest(own, c, RANGE_M, NEIGHBOURS, &mut out);
        assert_eq!(out, [9, 2, 5]);
        let mut rev = c;
        rev.reverse();
        nearest(own, rev, RANGE_M, NEIGHBOURS, &mut out);
        assert_eq!(
            out,
            [9, 2, 5],
            "the order of the candidates does not matter"
        );
        nearest(own, c, RANGE_M, 10, &mut out);
        assert_eq!(out, [9, 2, 5, 4]);
        nearest(own, c, RANGE_M, 0, &mut out);
        assert!(out.is_empty());
        let mut out32 = Vec::new();
        nearest(
            [0.0f32; 3],
            [(3u8, [1.0f32, 0.0, 0.0]), (2, [-1.0, 0.0, 0.0])],
            5.0,
            1,
            &mut out32,
        );
        assert_eq!(out32, [2]);
    }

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
