//! Reading a `.tlog` (the format MAVProxy and the simulator's recorder write): entries of an
//! 8-byte big-endian timestamp (microseconds since the Unix epoch) followed by one raw frame.
//! Sans-IO: the bytes in, the entries out.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;

use crate::frame::{DecodeStats, decode_datagram, frame_len};

/// Bytes of an entry's timestamp.
const STAMP: usize = 8;

/// One entry of a tlog: when, and the message (a frame the dialect does not know, or one
/// whose checksum fails, is skipped and counted).
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Microseconds since the Unix epoch.
    pub stamp_us: u64,
    /// The frame's header.
    pub header: MavHeader,
    /// The message.
    pub msg: MavMessage,
}

/// What reading a tlog found besides its entries.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Read {
    /// Entries whose frame did not decode (unknown message, bad checksum).
    pub skipped: u64,
    /// Bytes at the end that make no whole entry (a recorder stopped mid-write), if any.
    pub torn_tail: usize,
}

/// Every entry of `bytes`, in order, to `f`. An entry that does not start with a frame
/// marker after its timestamp means the file is not a tlog (or is damaged there): the error
/// names the byte offset.
pub fn read(bytes: &[u8], mut f: impl FnMut(Entry)) -> Result<Read, String> {
    let mut read = Read::default();
    let mut at = 0;
    while at < bytes.len() {
        let rest = &bytes[at..];
        if rest.len() < STAMP + 3 {
            read.torn_tail = rest.len();
            break;
        }
        let stamp_us = u64::from_be_bytes(rest[..STAMP].try_into().expect("8 bytes"));
        let Some(len) = frame_len(&rest[STAMP..]) else {
            return Err(format!(
                "byte {at}: no MAVLink frame after the timestamp (not a tlog, or damaged here)"
            ));
        };
        if rest.len() < STAMP + len {
            read.torn_tail = rest.len();
            break;
        }
        let mut stats = DecodeStats::default();
        let mut any = false;
        decode_datagram(&rest[STAMP..STAMP + len], &mut stats, |header, msg| {
            any = true;
            f(Entry {
                stamp_us,
                header,
                msg,
            });
        });
        if !any {
            read.skipped += 1;
        }
        at += STAMP + len;
    }
    Ok(read)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::to_bytes;
    use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, STATUSTEXT_DATA};

    fn entry(stamp: u64, sys: u32, msg: &MavMessage) -> Vec<u8> {
        let mut v = stamp.to_be_bytes().to_vec();
        let h = MavHeader {
            system_id: sys,
            component_id: 1,
            sequence: 0,
        };
        v.extend(to_bytes(h, msg));
        v
    }

    #[test]
    fn reads_every_entry_in_order_with_its_stamp() {
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let text = MavMessage::STATUSTEXT(STATUSTEXT_DATA::default());
        let mut bytes = entry(7, 1, &hb);
        bytes.extend(entry(9, 2, &text));
        bytes.extend(entry(1 << 60, 3, &hb));
        let mut got = Vec::new();
        let r = read(&bytes, |e| {
            got.push((e.stamp_us, e.header.system_id, e.msg))
        })
        .expect("read");
        assert_eq!(r, Read::default());
        assert_eq!(got, [(7, 1, hb.clone()), (9, 2, text), (1 << 60, 3, hb)]);
    }

    #[test]
    fn a_torn_tail_is_reported_and_a_broken_entry_named() {
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let mut bytes = entry(7, 1, &hb);
        bytes.extend(&entry(8, 1, &hb)[..12]);
        let mut n = 0;
        let r = read(&bytes, |_| n += 1).expect("read");
        assert_eq!((n, r.torn_tail), (1, 12));
        // A frame whose checksum fails is skipped, the next read.
        let mut bad = entry(7, 1, &hb);
        let last = bad.len() - 1;
        bad[last] ^= 0xFF;
        bad.extend(entry(8, 1, &hb));
        let mut n = 0;
        assert_eq!(read(&bad, |_| n += 1).expect("read").skipped, 1);
        assert_eq!(n, 1);
        // Not a tlog at all.
        let err = read(&[0u8; 40], |_| {}).expect_err("refused");
        assert!(err.contains("byte 0"), "{err}");
    }
}
