//! MAVLink framing, sans-IO: bytes in any chunking -> frames out, and frames -> bytes.
//!
//! The splitter finds frame boundaries itself (both MAVLink 1 and 2, signed or not) and hands
//! each complete candidate to the `mavlink` crate for CRC check and decoding, so a stream
//! (TCP) and datagrams (UDP) share one decoder, and garbage or a bad CRC costs one resync,
//! never a panic.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkReader, Message};

/// MAVLink 2 start-of-frame marker.
const STX_V2: u8 = 0xFD;
/// MAVLink 1 start-of-frame marker.
const STX_V1: u8 = 0xFE;
/// MAVLink 2: STX, len, incompat, compat, seq, sysid, compid, msgid (3 bytes).
const V2_HEADER: usize = 10;
/// MAVLink 1: STX, len, seq, sysid, compid, msgid.
const V1_HEADER: usize = 6;
const CHECKSUM: usize = 2;
const SIGNATURE: usize = 13;
const IFLAG_SIGNED: u8 = 0x01;

/// Why bytes were not a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejected {
    /// A well-formed frame of a message id this dialect does not know.
    UnknownMessage(u32),
    /// A frame whose checksum or payload did not verify.
    BadFrame,
}

/// Counts of what a decoder has seen: for the vehicle's link statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeStats {
    /// Frames decoded.
    pub frames: u64,
    /// Bytes skipped while looking for a frame start.
    pub garbage_bytes: u64,
    /// Candidate frames that failed the CRC or payload check.
    pub bad_frames: u64,
    /// Frames of unknown message ids.
    pub unknown_messages: u64,
}

/// Incremental frame splitter and decoder.
#[derive(Debug, Default)]
pub struct FrameDecoder {
    buf: Vec<u8>,
    /// What has been seen so far.
    pub stats: DecodeStats,
}

impl FrameDecoder {
    /// A decoder with an empty buffer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
        // A peer that sends only garbage must not grow the buffer without bound.
        const MAX_BUFFER: usize = 64 * 1024;
        if self.buf.len() > MAX_BUFFER {
            let cut = self.buf.len() - MAX_BUFFER;
            self.stats.garbage_bytes += cut as u64;
            self.buf.drain(..cut);
        }
    }

    /// The next complete frame in the buffer: `Some(Ok)` a message, `Some(Err)` a rejected
    /// frame (already counted), `None` until more bytes arrive.
    pub fn next_frame(&mut self) -> Option<Result<(MavHeader, MavMessage), Rejected>> {
        let Some(start) = self.buf.iter().position(|&b| b == STX_V2 || b == STX_V1) else {
            self.stats.garbage_bytes += self.buf.len() as u64;
            self.buf.clear();
            return None;
        };
        if start > 0 {
            self.stats.garbage_bytes += start as u64;
            self.buf.drain(..start);
        }
        let total = frame_len(&self.buf)?;
        if self.buf.len() < total {
            return None;
        }
        let result = decode_exact(&self.buf[..total]);
        match result {
            Ok(_) => {
                self.buf.drain(..total);
                self.stats.frames += 1;
            }
            Err(Rejected::UnknownMessage(_)) => {
                self.buf.drain(..total);
                self.stats.unknown_messages += 1;
            }
            Err(Rejected::BadFrame) => {
                // Resync one byte on: the start marker may have been payload.
                self.buf.drain(..1);
                self.stats.bad_frames += 1;
            }
        }
        Some(result)
    }
}

/// Length of the frame starting at `buf[0]` (an STX), once its header is in.
fn frame_len(buf: &[u8]) -> Option<usize> {
    match buf.first()? {
        &STX_V2 => {
            if buf.len() < 3 {
                return None;
            }
            let signed = buf[2] & IFLAG_SIGNED != 0;
            Some(V2_HEADER + usize::from(buf[1]) + CHECKSUM + if signed { SIGNATURE } else { 0 })
        }
        _ => Some(V1_HEADER + usize::from(*buf.get(1)?) + CHECKSUM),
    }
}

fn message_id(frame: &[u8]) -> u32 {
    if frame[0] == STX_V2 {
        u32::from_le_bytes([frame[7], frame[8], frame[9], 0])
    } else {
        u32::from(frame[5])
    }
}

/// Decodes exactly one complete frame.
fn decode_exact(frame: &[u8]) -> Result<(MavHeader, MavMessage), Rejected> {
    let id = message_id(frame);
    if MavMessage::default_message_from_id(id).is_none() {
        return Err(Rejected::UnknownMessage(id));
    }
    let mut reader = MavlinkReader::new(frame);
    reader
        .read_any_message::<MavMessage>()
        .map_err(|_| Rejected::BadFrame)
}

/// Decodes every frame of one datagram, calling `f` for each message; rejected frames are
/// counted in `stats`.
pub fn decode_datagram(
    bytes: &[u8],
    stats: &mut DecodeStats,
    mut f: impl FnMut(MavHeader, MavMessage),
) {
    let mut d = FrameDecoder::new();
    d.push(bytes);
    loop {
        match d.next_frame() {
            Some(Ok((h, m))) => f(h, m),
            Some(Err(_)) => {}
            // A datagram holds whole frames: an unfinished candidate was a stray start
            // marker, so skip it and look again.
            None if !d.buf.is_empty() => {
                d.buf.drain(..1);
                d.stats.garbage_bytes += 1;
            }
            None => break,
        }
    }
    stats.frames += d.stats.frames;
    stats.garbage_bytes += d.stats.garbage_bytes;
    stats.bad_frames += d.stats.bad_frames;
    stats.unknown_messages += d.stats.unknown_messages;
}

/// Appends `msg` as a MAVLink 2 frame to `out`; returns its length.
pub fn encode(header: MavHeader, msg: &MavMessage, out: &mut Vec<u8>) -> usize {
    // Writing into a Vec cannot fail, and every dialect message fits a frame.
    mavlink::write_v2_msg(out, header, msg).unwrap_or(0)
}

/// A MAVLink 2 frame of `msg` as a new buffer.
pub fn to_bytes(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    encode(header, msg, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState, MavType,
    };

    fn heartbeat(custom_mode: u32) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    fn header(seq: u8) -> MavHeader {
        MavHeader {
            system_id: 3,
            component_id: 1,
            sequence: seq,
        }
    }

    #[test]
    fn heartbeat_bytes_field_by_field() {
        let bytes = to_bytes(header(7), &heartbeat(4));
        // FD len=9 incompat=0 compat=0 seq=7 sys=3 comp=1 msgid=0,0,0
        assert_eq!(&bytes[..10], &[0xFD, 9, 0, 0, 7, 3, 1, 0, 0, 0]);
        // custom_mode u32 LE = 4, type=2 (quad), autopilot=3 (ArduPilot), base_mode=1, status=3, version=3
        assert_eq!(&bytes[10..19], &[4, 0, 0, 0, 2, 3, 1, 3, 3]);
        assert_eq!(bytes.len(), 21, "plus two CRC bytes");
    }

    #[test]
    fn every_chunk_size_decodes_the_same_frames() {
        let mut stream = Vec::new();
        for i in 0..5u8 {
            encode(header(i), &heartbeat(u32::from(i)), &mut stream);
        }
        for chunk in 1..=stream.len() {
            let mut d = FrameDecoder::new();
            let mut got = Vec::new();
            for part in stream.chunks(chunk) {
                d.push(part);
                while let Some(r) = d.next_frame() {
                    got.push(r.expect("valid"));
                }
            }
            let modes: Vec<u32> = got
                .iter()
                .map(|(_, m)| match m {
                    MavMessage::HEARTBEAT(h) => h.custom_mode,
                    _ => 99,
                })
                .collect();
            assert_eq!(modes, vec![0, 1, 2, 3, 4], "chunk size {chunk}");
            assert_eq!(got[3].0.sequence, 3);
        }
    }

    #[test]
    fn garbage_and_bad_crc_are_skipped_and_counted() {
        let good = to_bytes(header(1), &heartbeat(5));
        let mut bad = good.clone();
        let last = bad.len() - 1;
        bad[last] ^= 0xFF;
        let mut stream = vec![0x00, 0x13, 0x37];
        stream.extend_from_slice(&bad);
        stream.extend_from_slice(&[0xFD]); // a lone start marker in garbage
        stream.extend_from_slice(&good);
        let mut stats = DecodeStats::default();
        let mut got = Vec::new();
        decode_datagram(&stream, &mut stats, |_, m| got.push(m));
        assert_eq!(got.len(), 1);
        assert!(
            stats.bad_frames >= 1 && stats.garbage_bytes >= 3,
            "{stats:?}"
        );
    }

    #[test]
    fn unknown_message_ids_are_counted_not_fatal() {
        let mut frame = to_bytes(header(1), &heartbeat(5));
        frame[7] = 0xAB; // msgid 0xAB_FFFF... not in the dialect
        frame[8] = 0xFF;
        frame[9] = 0x7F;
        frame.extend(to_bytes(header(2), &heartbeat(6)));
        let mut stats = DecodeStats::default();
        let mut got = 0;
        decode_datagram(&frame, &mut stats, |_, _| got += 1);
        assert_eq!(got, 1);
        assert_eq!(stats.unknown_messages, 1);
    }

    #[test]
    fn endless_garbage_never_grows_the_buffer_unbounded() {
        let mut d = FrameDecoder::new();
        for _ in 0..100 {
            d.push(&[0xFD; 4096]); // all start markers, none completes
            while d.next_frame().is_some() {}
        }
        assert!(d.buf.len() <= 64 * 1024);
    }
}
