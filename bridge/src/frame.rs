//! MAVLink framing, sans-IO: bytes in any chunking -> frames out, and frames -> bytes.
//!
//! The splitter finds frame boundaries itself (both MAVLink 1 and 2, signed or not) and hands
//! each complete candidate to the `mavlink` crate for CRC check and decoding, so a stream
//! (TCP) and datagrams (UDP) share one decoder, and garbage or a bad CRC costs one resync,
//! never a panic.
//!
//! Hostile input cannot slow it down: the buffer is read through a cursor (a rejected
//! candidate moves the cursor one byte, it never shifts the buffer), and every candidate is
//! judged in O(1): a MAVLink 2 header with unknown incompatibility flags, or a MAVLink 1 header
//! whose length is not its message's, is rejected at once, and the checksum of any candidate
//! comes from running checksum states kept for the buffer (one pass over the bytes as they
//! arrive; the checksum is linear, see `window_crc`). So start markers nested in each other
//! (all `0xFE`, all `0xFD`, a header every few bytes) cost a few operations per byte, and only
//! a frame whose checksum matches is decoded.

use std::sync::OnceLock;

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion, Message};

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
/// Most bytes a stream decoder holds: a peer that sends only garbage cannot grow it further.
pub const MAX_BUFFER: usize = 64 * 1024;

/// Why bytes were not a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejected {
    /// A well-formed frame of a message id this dialect does not know.
    UnknownMessage(u32),
    /// A frame whose checksum or payload did not verify.
    BadFrame,
    /// A well-formed COMMAND_LONG / COMMAND_INT of a command id the dialect does not know:
    /// to be refused with MAV_RESULT_UNSUPPORTED, as every command is acknowledged.
    UnknownCommand(UnknownCommand),
}

/// A COMMAND_LONG or COMMAND_INT whose command id the dialect lacks, read from its payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownCommand {
    /// Sender's system id.
    pub system_id: u8,
    /// Sender's component id.
    pub component_id: u8,
    /// Addressed system (0 = all).
    pub target_system: u8,
    /// Addressed component (0 = all).
    pub target_component: u8,
    /// The command id.
    pub command: u16,
}

/// Message ids of COMMAND_INT and COMMAND_LONG.
const MSG_COMMAND_INT: u32 = 75;
const MSG_COMMAND_LONG: u32 = 76;

/// The unknown command a checksum-valid frame that did not decode carries, if it is a
/// COMMAND_LONG or COMMAND_INT (both carry the command id at payload bytes 28-29 and the
/// target at 30-31; MAVLink 2 may have cut trailing zeros).
fn unknown_command(frame: &[u8]) -> Option<UnknownCommand> {
    let (id, payload, system_id, component_id) = if frame[0] == STX_V2 {
        let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
        (
            id,
            &frame[V2_HEADER..V2_HEADER + usize::from(frame[1])],
            frame[5],
            frame[6],
        )
    } else {
        (
            u32::from(frame[5]),
            &frame[V1_HEADER..V1_HEADER + usize::from(frame[1])],
            frame[3],
            frame[4],
        )
    };
    if id != MSG_COMMAND_INT && id != MSG_COMMAND_LONG {
        return None;
    }
    let at = |i: usize| payload.get(i).copied().unwrap_or(0);
    Some(UnknownCommand {
        system_id,
        component_id,
        target_system: at(30),
        target_component: at(31),
        command: u16::from_le_bytes([at(28), at(29)]),
    })
}

/// Rewrites payload bytes from `at` of the MAVLink 2 frame `frame` (unsigned, or signed and
/// to be signed again) and its checksum: how a COMMAND_ACK for a command id the dialect lacks
/// is made from one encoded with a stand-in id.
pub fn patch_v2_payload(frame: &mut [u8], at: usize, bytes: &[u8]) {
    let len = usize::from(frame[1]);
    frame[V2_HEADER + at..V2_HEADER + at + bytes.len()].copy_from_slice(bytes);
    let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
    let mut crc = 0xFFFFu16;
    for &b in &frame[1..V2_HEADER + len] {
        crc = crc_step(crc, b);
    }
    crc = crc_step(crc, MavMessage::extra_crc(id));
    frame[V2_HEADER + len..V2_HEADER + len + 2].copy_from_slice(&crc.to_le_bytes());
}

/// The MAVLink 2 frame `frame` (unsigned, or signed and to be signed again) with `bytes`
/// written at payload offset `at`, the payload first grown with zeros to reach them (MAVLink 2
/// cuts trailing zeros, and the dialect drops extension fields): how an extension the
/// dialect lacks (a mission message's `mission_type`) is sent. The checksum is recomputed; a
/// signature block is kept as it was, to be signed again (`Signer::resign`).
pub fn with_v2_payload_bytes(frame: &[u8], at: usize, bytes: &[u8]) -> Vec<u8> {
    let len = usize::from(frame[1]);
    let new_len = len.max(at + bytes.len());
    let signed = frame[2] & IFLAG_SIGNED != 0;
    let mut out = Vec::with_capacity(V2_HEADER + new_len + CHECKSUM + SIGNATURE);
    out.extend_from_slice(&frame[..V2_HEADER]);
    out[1] = u8::try_from(new_len).unwrap_or(u8::MAX);
    out.extend_from_slice(&frame[V2_HEADER..V2_HEADER + len]);
    out.resize(V2_HEADER + new_len + CHECKSUM, 0);
    if signed {
        let sig = V2_HEADER + len + CHECKSUM;
        out.extend_from_slice(&frame[sig..sig + SIGNATURE]);
    }
    patch_v2_payload(&mut out, at, bytes);
    out
}

/// Message ids of the mission protocol's messages that carry `mission_type`, with its
/// payload offset (the dialect drops the field, a MAVLink 2 extension).
const MISSION_TYPE_AT: [(u32, usize); 8] = [
    (39, 37), // MISSION_ITEM
    (40, 4),  // MISSION_REQUEST
    (43, 2),  // MISSION_REQUEST_LIST
    (44, 4),  // MISSION_COUNT
    (45, 2),  // MISSION_CLEAR_ALL
    (47, 3),  // MISSION_ACK
    (51, 4),  // MISSION_REQUEST_INT
    (73, 37), // MISSION_ITEM_INT
];

/// Where message `id` carries `mission_type` in its payload, if it does.
pub fn mission_type_offset(id: u32) -> Option<usize> {
    MISSION_TYPE_AT
        .iter()
        .find(|&&(m, _)| m == id)
        .map(|&(_, at)| at)
}

/// The `mission_type` (MAV_MISSION_TYPE: 0 mission, 1 fence, 2 rally, 255 all) of a
/// mission-protocol frame as received: `None` for a message without the field, 0 for a
/// MAVLink 1 frame or one that leaves it out.
pub fn mission_type_of(frame: &[u8]) -> Option<u8> {
    let (id, payload) = match frame.first() {
        Some(&STX_V2) if frame.len() >= V2_HEADER => {
            let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
            (id, frame.get(V2_HEADER..V2_HEADER + usize::from(frame[1]))?)
        }
        Some(_) if frame.len() >= V1_HEADER => (u32::from(frame[5]), &[][..]),
        _ => return None,
    };
    let at = mission_type_offset(id)?;
    Some(payload.get(at).copied().unwrap_or(0))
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
    /// COMMAND_LONG / COMMAND_INT frames of command ids the dialect lacks.
    pub unknown_commands: u64,
    /// Bytes of candidate frames decoded after their checksum matched: with the bytes
    /// received, the work decoding took (a candidate is rejected in O(1), so hostile input
    /// cannot make this grow faster than the input).
    pub checked_bytes: u64,
}

/// Incremental frame splitter and decoder.
#[derive(Debug, Default)]
pub struct FrameDecoder {
    buf: Vec<u8>,
    /// The running checksum state before each byte of `buf` (one more entry than `buf`,
    /// or none while `buf` is empty): any candidate's checksum in O(1), see [`window_crc`].
    prefix: Vec<u16>,
    /// Where the next candidate is looked for in `buf`.
    pos: usize,
    /// Where the last decoded frame lies in `buf` (start, end).
    last: (usize, usize),
    /// What has been seen so far.
    pub stats: DecodeStats,
}

/// What one look at the buffer found.
enum Scan {
    /// Not enough bytes yet for the candidate at the cursor.
    NeedMore,
    /// Not a frame start: skip one byte.
    Skip,
    /// A complete candidate of this many bytes at the cursor.
    Candidate(usize),
    /// A well-formed frame of an unknown message id, this many bytes: skip it whole.
    Unknown(u32, usize),
}

impl FrameDecoder {
    /// A decoder with an empty buffer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Bytes held and not yet decoded.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// Appends received bytes (at most [`MAX_BUFFER`] are held: the oldest go first, counted
    /// as garbage).
    pub fn push(&mut self, bytes: &[u8]) {
        if self.pos > 0 {
            self.forget(self.pos);
        }
        if self.prefix.is_empty() {
            self.prefix.push(0);
        }
        self.buf.extend_from_slice(bytes);
        let mut state = self.prefix.last().copied().unwrap_or(0);
        self.prefix.extend(bytes.iter().map(|&b| {
            state = crc_step(state, b);
            state
        }));
        if self.buf.len() > MAX_BUFFER {
            let cut = self.buf.len() - MAX_BUFFER;
            self.stats.garbage_bytes += cut as u64;
            self.forget(cut);
        }
    }

    /// The bytes of the frame [`FrameDecoder::next_frame`] last decoded (its signature
    /// included), until the next [`FrameDecoder::push`].
    pub fn last_frame(&self) -> &[u8] {
        self.buf.get(self.last.0..self.last.1).unwrap_or(&[])
    }

    /// Drops the first `n` bytes (and their checksum states; the differences between the
    /// states left are unchanged, which is all [`window_crc`] uses).
    fn forget(&mut self, n: usize) {
        self.buf.drain(..n);
        self.prefix.drain(..n);
        self.pos = self.pos.saturating_sub(n);
        self.last = (0, 0);
    }

    /// Whether the candidate of `total` bytes at the cursor carries the right checksum,
    /// found in O(1) from the running states: a rejected candidate costs no pass over it.
    fn checksum_ok(&self, total: usize) -> bool {
        let b = &self.buf[self.pos..self.pos + total];
        let len = usize::from(b[1]);
        let (id, body) = if b[0] == STX_V2 {
            (u32::from_le_bytes([b[7], b[8], b[9], 0]), V2_HEADER + len)
        } else {
            (u32::from(b[5]), V1_HEADER + len)
        };
        // The checksum covers the header after the start marker and the payload, then the
        // message's CRC_EXTRA byte.
        let (s, e) = (self.pos + 1, self.pos + body);
        let crc = crc_step(
            window_crc(self.prefix[s], self.prefix[e], e - s),
            MavMessage::extra_crc(id),
        );
        crc == u16::from_le_bytes([b[body], b[body + 1]])
    }

    /// The next complete frame in the buffer: `Some(Ok)` a message, `Some(Err)` a rejected
    /// frame (already counted), `None` until more bytes arrive.
    pub fn next_frame(&mut self) -> Option<Result<(MavHeader, MavMessage), Rejected>> {
        loop {
            let rest = &self.buf[self.pos..];
            let Some(start) = rest.iter().position(|&b| b == STX_V2 || b == STX_V1) else {
                self.stats.garbage_bytes += rest.len() as u64;
                self.buf.clear();
                self.prefix.clear();
                self.pos = 0;
                return None;
            };
            self.stats.garbage_bytes += start as u64;
            self.pos += start;
            match scan(&self.buf[self.pos..]) {
                Scan::NeedMore => return None,
                Scan::Skip => {
                    self.stats.garbage_bytes += 1;
                    self.pos += 1;
                }
                Scan::Unknown(id, total) => {
                    self.pos += total;
                    self.stats.unknown_messages += 1;
                    return Some(Err(Rejected::UnknownMessage(id)));
                }
                Scan::Candidate(total) => {
                    let result = if self.checksum_ok(total) {
                        self.stats.checked_bytes += total as u64;
                        let frame = &self.buf[self.pos..self.pos + total];
                        match decode_exact(frame) {
                            Err(_) if unknown_command(frame).is_some() => {
                                let u = unknown_command(frame).expect("checked");
                                self.last = (self.pos, self.pos + total);
                                self.pos += total;
                                self.stats.unknown_commands += 1;
                                return Some(Err(Rejected::UnknownCommand(u)));
                            }
                            r => r,
                        }
                    } else {
                        Err(Rejected::BadFrame)
                    };
                    if result.is_ok() {
                        self.last = (self.pos, self.pos + total);
                        self.pos += total;
                        self.stats.frames += 1;
                    } else {
                        // Resync one byte on: the start marker may have been payload.
                        self.pos += 1;
                        self.stats.bad_frames += 1;
                    }
                    return Some(result);
                }
            }
        }
    }

    /// Skips one byte at the cursor (a datagram's unfinished candidate was a stray marker);
    /// false when nothing is left.
    fn skip_one(&mut self) -> bool {
        if self.pos >= self.buf.len() {
            return false;
        }
        self.pos += 1;
        self.stats.garbage_bytes += 1;
        true
    }
}

/// The message ids of the dialect, and each MAVLink 1 message's exact payload length.
struct Known {
    v1_len: [Option<u8>; 256],
}

fn known() -> &'static Known {
    static KNOWN: OnceLock<Known> = OnceLock::new();
    KNOWN.get_or_init(|| {
        let mut v1_len = [None; 256];
        let mut payload = [0u8; 255];
        for &id in MavMessage::all_ids().iter().filter(|&&id| id < 256) {
            if let Some(m) = MavMessage::default_message_from_id(id) {
                // MAVLink 1 carries the whole base payload, never truncated.
                v1_len[id as usize] = u8::try_from(m.ser(MavlinkVersion::V1, &mut payload)).ok();
            }
        }
        Known { v1_len }
    })
}

fn is_known(id: u32) -> bool {
    MavMessage::all_ids().binary_search(&id).is_ok()
}

/// The whole length of the frame whose first bytes are `head` (its start marker, length and,
/// for MAVLink 2, flags: 3 bytes are enough), signature included; `None` if `head` does not
/// start a frame.
pub fn frame_len(head: &[u8]) -> Option<usize> {
    match *head {
        [STX_V2, len, incompat, ..] if incompat & !IFLAG_SIGNED == 0 => {
            let signed = incompat & IFLAG_SIGNED != 0;
            Some(V2_HEADER + usize::from(len) + CHECKSUM + if signed { SIGNATURE } else { 0 })
        }
        [STX_V1, len, ..] => Some(V1_HEADER + usize::from(len) + CHECKSUM),
        _ => None,
    }
}

/// Looks at the candidate starting at `buf[0]` (a start marker), in O(1).
fn scan(buf: &[u8]) -> Scan {
    if buf[0] == STX_V2 {
        if buf.len() < 3 {
            return Scan::NeedMore;
        }
        let incompat = buf[2];
        if incompat & !IFLAG_SIGNED != 0 {
            return Scan::Skip; // Flags no MAVLink 2 sender sets: not a header.
        }
        let signed = incompat & IFLAG_SIGNED != 0;
        let total = V2_HEADER + usize::from(buf[1]) + CHECKSUM + if signed { SIGNATURE } else { 0 };
        if buf.len() < V2_HEADER {
            return Scan::NeedMore;
        }
        let id = u32::from_le_bytes([buf[7], buf[8], buf[9], 0]);
        if !is_known(id) {
            return if buf.len() < total {
                Scan::NeedMore
            } else {
                Scan::Unknown(id, total)
            };
        }
        if buf.len() < total {
            Scan::NeedMore
        } else {
            Scan::Candidate(total)
        }
    } else {
        if buf.len() < V1_HEADER {
            return Scan::NeedMore;
        }
        let len = buf[1];
        let total = V1_HEADER + usize::from(len) + CHECKSUM;
        match known().v1_len[usize::from(buf[5])] {
            None => {
                if buf.len() < total {
                    Scan::NeedMore
                } else {
                    Scan::Unknown(u32::from(buf[5]), total)
                }
            }
            Some(expected) if expected != len => Scan::Skip,
            Some(_) if buf.len() < total => Scan::NeedMore,
            Some(_) => Scan::Candidate(total),
        }
    }
}

/// One step of MAVLink's checksum (X.25, CRC-16/MCRF4XX) over `byte`. Linear over GF(2) in
/// the state and the byte together, which [`window_crc`] relies on.
const fn crc_step(crc: u16, byte: u8) -> u16 {
    let mut tmp = byte ^ (crc as u8);
    tmp ^= tmp << 4;
    let tmp = tmp as u16;
    (crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)
}

/// Longest run of bytes a frame's checksum covers (MAVLink 2: nine header bytes and 255 of
/// payload).
const MAX_COVERED: usize = V2_HEADER - 1 + 255;

/// `SHIFT[k][j]`: the state after `k` zero bytes from the state with only bit `j` set. By
/// linearity, the state after `k` zero bytes from any state is the sum of its bits' columns.
fn shift_table() -> &'static [[u16; 16]] {
    static SHIFT: OnceLock<Vec<[u16; 16]>> = OnceLock::new();
    SHIFT.get_or_init(|| {
        let mut column: [u16; 16] = std::array::from_fn(|j| 1 << j);
        let mut table = Vec::with_capacity(MAX_COVERED + 1);
        table.push(column);
        for _ in 0..MAX_COVERED {
            column = column.map(|c| crc_step(c, 0));
            table.push(column);
        }
        table
    })
}

/// The checksum, from MAVLink's initial state `0xFFFF`, of the `k` bytes between running
/// states `before` and `after` (states of one pass over the buffer from any start): the pass
/// from `before` and the pass from `0xFFFF` differ only by their start's evolution under `k`
/// zero bytes.
fn window_crc(before: u16, after: u16, k: usize) -> u16 {
    let mut diff = before ^ 0xFFFF;
    let column = &shift_table()[k];
    let mut out = after;
    while diff != 0 {
        let j = diff.trailing_zeros() as usize;
        out ^= column[j];
        diff &= diff - 1;
    }
    out
}

/// Decodes exactly one complete frame of a known message id.
fn decode_exact(frame: &[u8]) -> Result<(MavHeader, MavMessage), Rejected> {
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
    decode_datagram_raw(bytes, stats, |h, m, _| f(h, m));
}

/// [`decode_datagram`], also handing over each frame's bytes (to check its signature).
pub fn decode_datagram_raw(
    bytes: &[u8],
    stats: &mut DecodeStats,
    f: impl FnMut(MavHeader, MavMessage, &[u8]),
) {
    decode_datagram_all(bytes, stats, f, |_, _| {});
}

/// [`decode_datagram_raw`], also handing over the commands of ids the dialect lacks (with
/// their frame's bytes) to `unknown`.
pub fn decode_datagram_all(
    bytes: &[u8],
    stats: &mut DecodeStats,
    mut f: impl FnMut(MavHeader, MavMessage, &[u8]),
    mut unknown: impl FnMut(UnknownCommand, &[u8]),
) {
    let mut d = FrameDecoder::new();
    d.push(bytes);
    loop {
        match d.next_frame() {
            Some(Ok((h, m))) => f(h, m, d.last_frame()),
            Some(Err(Rejected::UnknownCommand(u))) => unknown(u, d.last_frame()),
            Some(Err(_)) => {}
            // A datagram holds whole frames: an unfinished candidate was a stray start
            // marker, so skip it and look again.
            None => {
                if !d.skip_one() {
                    break;
                }
            }
        }
    }
    stats.add(&d.stats);
}

impl DecodeStats {
    /// Adds `other`'s counts to these.
    pub fn add(&mut self, other: &DecodeStats) {
        self.frames += other.frames;
        self.garbage_bytes += other.garbage_bytes;
        self.bad_frames += other.bad_frames;
        self.unknown_messages += other.unknown_messages;
        self.unknown_commands += other.unknown_commands;
        self.checked_bytes += other.checked_bytes;
    }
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

/// Hostile inputs for tests and benchmarks: what a fuzzer or an attacker would send.
pub mod hostile {
    use super::{STX_V1, STX_V2, V2_HEADER, to_bytes};
    use mavlink::dialects::ardupilotmega::{
        MavFrame, MavMessage, PARAM_SET_DATA, PositionTargetTypemask,
        SET_POSITION_TARGET_LOCAL_NED_DATA,
    };
    use mavlink::{MavHeader, Message};

    /// One xorshift64* draw.
    pub fn next(state: &mut u64) -> u64 {
        *state ^= *state >> 12;
        *state ^= *state << 25;
        *state ^= *state >> 27;
        state.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// A float an attacker would pick: NaN, infinities, huge, zero, negative, or anything.
    fn nasty_f32(state: &mut u64) -> f32 {
        match next(state) % 8 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => f32::NEG_INFINITY,
            3 => 1e30,
            4 => -1e30,
            5 => 0.0,
            6 => -1.0,
            _ => f32::from_bits(next(state) as u32),
        }
    }

    /// Parameter names to set: the vehicle's own and made-up ones.
    const PARAM_NAMES: &[&str] = &[
        "SYSID_THISMAV",
        "FS_GCS_ENABLE",
        "FS_GCS_TIMEOUT",
        "GUID_TIMEOUT",
        "BATT_CAPACITY",
        "BATT_LOW_MAH",
        "RTL_ALT",
        "WPNAV_SPEED",
        "SIM_SPEEDUP",
        "ANGLE_MAX",
        "NO_SUCH_PARAM",
        "",
    ];

    /// Command ids worth trying (arm/disarm and force disarm, take-off, land, RTL, mode,
    /// gripper, message intervals, reboot) and any other.
    const COMMANDS: &[u16] = &[400, 22, 21, 20, 176, 211, 511, 512, 246, 0, 65535];

    /// Appends one hostile frame of a mix aimed at system `target` to `out`: random bytes; a
    /// valid frame cut short; a MAVLink 2 frame of a real message id with a random payload
    /// and a correct checksum (COMMAND_LONG with any command and parameters among them); a
    /// setpoint with NaN or infinite fields; a PARAM_SET of a real or made-up name to any
    /// value.
    #[allow(deprecated)] // BODY_NED and BODY_OFFSET_NED: frames the vehicle accepts.
    pub fn mixed_frame(state: &mut u64, target: u8, out: &mut Vec<u8>) {
        let me = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: next(state) as u8,
        };
        match next(state) % 5 {
            0 => {
                let n = 1 + (next(state) % 280) as usize;
                out.extend((0..n).map(|_| next(state) as u8));
            }
            1 => {
                let f = to_bytes(me, &MavMessage::PARAM_SET(PARAM_SET_DATA::default()));
                let cut = (next(state) as usize % (f.len() - 1)).max(1);
                out.extend_from_slice(&f[..cut]);
            }
            2 => {
                let ids = MavMessage::all_ids();
                let id = if next(state) % 3 == 0 {
                    76 // COMMAND_LONG
                } else {
                    ids[next(state) as usize % ids.len()]
                };
                let len = 1 + (next(state) % 255) as usize;
                let mut payload: Vec<u8> = (0..len).map(|_| next(state) as u8).collect();
                if id == 76 && len >= 33 {
                    let cmd = COMMANDS[next(state) as usize % COMMANDS.len()];
                    let cmd = if cmd == 0 { next(state) as u16 } else { cmd };
                    for k in 0..7 {
                        payload[4 * k..4 * k + 4].copy_from_slice(&nasty_f32(state).to_le_bytes());
                    }
                    payload[28..30].copy_from_slice(&cmd.to_le_bytes());
                    payload[30] = target;
                    payload[31] = 1;
                }
                let mut f = vec![
                    STX_V2,
                    len as u8,
                    0,
                    0,
                    me.sequence,
                    255,
                    190,
                    id as u8,
                    (id >> 8) as u8,
                    (id >> 16) as u8,
                ];
                f.extend_from_slice(&payload);
                let crc = mavlink::calculate_crc(&f[1..V2_HEADER + len], MavMessage::extra_crc(id));
                f.extend_from_slice(&crc.to_le_bytes());
                out.extend_from_slice(&f);
            }
            3 => {
                let m =
                    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
                        time_boot_ms: next(state) as u32,
                        x: nasty_f32(state),
                        y: nasty_f32(state),
                        z: nasty_f32(state),
                        vx: nasty_f32(state),
                        vy: nasty_f32(state),
                        vz: nasty_f32(state),
                        yaw: nasty_f32(state),
                        yaw_rate: nasty_f32(state),
                        type_mask: PositionTargetTypemask::from_bits_truncate(next(state) as u16),
                        target_system: target,
                        target_component: 1,
                        coordinate_frame: [
                            MavFrame::MAV_FRAME_LOCAL_NED,
                            MavFrame::MAV_FRAME_BODY_NED,
                            MavFrame::MAV_FRAME_BODY_OFFSET_NED,
                            MavFrame::MAV_FRAME_GLOBAL,
                        ][next(state) as usize % 4],
                        ..Default::default()
                    });
                out.extend(to_bytes(me, &m));
            }
            _ => {
                let m = MavMessage::PARAM_SET(PARAM_SET_DATA {
                    param_value: nasty_f32(state),
                    target_system: target,
                    target_component: 1,
                    param_id: PARAM_NAMES[next(state) as usize % PARAM_NAMES.len()].into(),
                    ..Default::default()
                });
                out.extend(to_bytes(me, &m));
            }
        }
    }

    /// Deterministic pseudo-random bytes.
    pub fn noise(n: usize, mut state: u64) -> Vec<u8> {
        (0..n).map(|_| (next(&mut state) >> 56) as u8).collect()
    }

    /// `unit` repeated to `n` bytes.
    fn repeat(unit: &[u8], n: usize) -> Vec<u8> {
        unit.iter().copied().cycle().take(n).collect()
    }

    /// The worst inputs known, `n` bytes each, none holding a frame: nothing but start
    /// markers; back-to-back maximum-length MAVLink 2 headers of a real message id with a
    /// wrong checksum; MAVLink 1 headers of the right length nested in each other's payload;
    /// and MAVLink 2 headers nested every 10 bytes (each a candidate the checksum must
    /// reject).
    pub fn patterns(n: usize) -> Vec<(&'static str, Vec<u8>)> {
        // MAVLink 2, len 255, no flags, msgid 0 (HEARTBEAT), payload of zeros, bad CRC.
        let mut max_len = vec![STX_V2, 255, 0, 0, 0, 1, 1, 0, 0, 0];
        max_len.extend(std::iter::repeat_n(0u8, 255));
        max_len.extend_from_slice(&[0xDE, 0xAD]);
        // MAVLink 1 HEARTBEAT header of the right length with a bad CRC, every payload byte
        // a start marker again.
        let mut v1 = vec![STX_V1, 9, 0, 1, 1, 0];
        v1.extend(std::iter::repeat_n(STX_V1, 9));
        v1.extend_from_slice(&[0xBE, 0xEF]);
        // A MAVLink 2 header of ENCAPSULATED_DATA (id 131, up to 255 bytes) every 10 bytes.
        let nested = [STX_V2, 255, 0, 0, 0, 1, 1, 131, 0, 0];
        vec![
            ("all 0xFE", vec![STX_V1; n]),
            ("all 0xFD", vec![STX_V2; n]),
            ("max-length MAVLink 2 headers, bad CRC", repeat(&max_len, n)),
            ("MAVLink 1 headers, bad CRC, nested", repeat(&v1, n)),
            ("MAVLink 2 headers every 10 bytes", repeat(&nested, n)),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::hostile::{noise, patterns as hostile_patterns};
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
    fn the_checksum_of_any_window_comes_from_the_running_states() {
        let bytes = noise(600, 3);
        let mut states = vec![0x1234u16];
        for &b in &bytes {
            let last = states[states.len() - 1];
            states.push(crc_step(last, b));
        }
        for (s, e) in [(0, 0), (0, 1), (5, 17), (100, 364), (1, 265), (336, 600)] {
            let direct = bytes[s..e].iter().fold(0xFFFF, |c, &b| crc_step(c, b));
            assert_eq!(window_crc(states[s], states[e], e - s), direct, "{s}..{e}");
        }
        // And it is MAVLink's checksum, CRC_EXTRA included.
        let f = to_bytes(header(9), &heartbeat(77));
        let body = f.len() - 2;
        let crc = crc_step(
            f[1..body].iter().fold(0xFFFF, |c, &b| crc_step(c, b)),
            MavMessage::extra_crc(0),
        );
        assert_eq!(crc.to_le_bytes(), [f[body], f[body + 1]]);
    }

    #[test]
    fn hostile_bytes_cost_no_more_than_valid_frames_checksummed() {
        // Work is counted, not timed: every byte is looked at a bounded number of times and
        // checksummed at most about once, as in a stream of valid frames.
        let n = 65_000;
        let mut random = DecodeStats::default();
        decode_datagram(&noise(n, 7), &mut random, |_, _| {});
        for (name, bytes) in hostile_patterns(n) {
            let mut stats = DecodeStats::default();
            let mut frames = 0;
            decode_datagram(&bytes, &mut stats, |_, _| frames += 1);
            assert_eq!(frames, 0, "{name}: nothing in it is a frame");
            assert!(
                stats.checked_bytes <= n as u64 * 11 / 10,
                "{name}: {} bytes checksummed for {n} received",
                stats.checked_bytes
            );
            // The same bytes through the stream decoder, in MTU-sized pieces.
            let mut d = FrameDecoder::new();
            for part in bytes.chunks(1400) {
                d.push(part);
                while d.next_frame().is_some() {}
            }
            assert!(
                d.stats.checked_bytes <= n as u64 * 11 / 10,
                "{name} (stream)"
            );
        }
        assert!(random.checked_bytes <= n as u64 / 10, "{random:?}");
    }

    #[test]
    fn hostile_bytes_cost_per_byte_within_a_small_factor_of_random_bytes() {
        // The check, in CPU time: the best of several tries of each, so a noisy
        // machine slows both sides alike; the factor is generous, the quadratic resync this
        // replaced cost hundreds of times more per byte.
        let n = 65_000;
        let best = |bytes: &[u8]| {
            (0..7)
                .map(|_| {
                    let t = std::time::Instant::now();
                    decode_datagram(bytes, &mut DecodeStats::default(), |_, _| {});
                    t.elapsed().as_secs_f64()
                })
                .fold(f64::INFINITY, f64::min)
        };
        // Random bytes with valid frames among them, as a busy link carries.
        let mut random = noise(n, 11);
        for k in (0..n - 64).step_by(1000) {
            let f = to_bytes(header(1), &heartbeat(5));
            random[k..k + f.len()].copy_from_slice(&f);
        }
        let base = best(&random).max(1e-6);
        for (name, bytes) in hostile_patterns(n) {
            let t = best(&bytes);
            assert!(
                t <= 25.0 * base,
                "{name}: {:.1} ns/byte against {:.1} ns/byte for random bytes",
                t / n as f64 * 1e9,
                base / n as f64 * 1e9
            );
        }
    }

    #[test]
    fn a_frame_after_hostile_bytes_is_still_found() {
        for (name, mut bytes) in hostile_patterns(3000) {
            bytes.extend(to_bytes(header(9), &heartbeat(42)));
            let mut got = Vec::new();
            decode_datagram(&bytes, &mut DecodeStats::default(), |h, m| got.push((h, m)));
            assert_eq!(got.len(), 1, "{name}");
            assert_eq!(got[0].0.sequence, 9, "{name}");
        }
    }

    #[test]
    fn a_command_of_an_unknown_id_is_handed_over_and_its_ack_carries_the_id() {
        use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavResult};
        // A COMMAND_LONG whose id (0xBEEF) no dialect has: encoded with a known one, patched.
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            target_system: 3,
            target_component: 1,
            ..Default::default()
        });
        let mut frame = to_bytes(header(7), &msg);
        patch_v2_payload(&mut frame, 28, &0xBEEFu16.to_le_bytes());
        let mut seen = Vec::new();
        let mut stats = DecodeStats::default();
        decode_datagram_all(
            &frame,
            &mut stats,
            |_, m, _| panic!("decoded {m:?}"),
            |u, raw| seen.push((u, raw.len())),
        );
        let want = UnknownCommand {
            system_id: 3,
            component_id: 1,
            target_system: 3,
            target_component: 1,
            command: 0xBEEF,
        };
        assert_eq!(seen, vec![(want, frame.len())]);
        assert_eq!((stats.unknown_commands, stats.bad_frames), (1, 0));
        // Its ACK: the id patched in, the checksum right (patched back to a known id, the
        // frame decodes).
        let mut plain = Vec::new();
        let stand_in =
            MavMessage::COMMAND_ACK(mavlink::dialects::ardupilotmega::COMMAND_ACK_DATA {
                command: MavCmd::MAV_CMD_DO_SET_MODE,
                result: MavResult::MAV_RESULT_UNSUPPORTED,
            });
        encode(header(1), &stand_in, &mut plain);
        let acked = with_v2_payload_bytes(&plain, 0, &0xBEEFu16.to_le_bytes());
        assert_eq!(&acked[V2_HEADER..V2_HEADER + 3], &[0xEF, 0xBE, 3]);
        let mut known = acked.clone();
        patch_v2_payload(&mut known, 0, &176u16.to_le_bytes());
        assert_eq!(known, plain, "patched back: the frame as encoded");
        let mut acks = Vec::new();
        decode_datagram(&known, &mut stats, |_, m| acks.push(m));
        assert!(matches!(
            acks.as_slice(),
            [MavMessage::COMMAND_ACK(a)] if a.command == MavCmd::MAV_CMD_DO_SET_MODE
                && a.result == MavResult::MAV_RESULT_UNSUPPORTED
        ));
    }

    #[test]
    fn mission_type_is_read_off_and_written_into_frames() {
        use mavlink::dialects::ardupilotmega::MISSION_COUNT_DATA;
        let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 0,
            target_system: 255,
            target_component: 190,
        });
        let plain = to_bytes(header(1), &count);
        assert_eq!(mission_type_of(&plain), Some(0), "the mission, by omission");
        assert_eq!(mission_type_of(&to_bytes(header(1), &heartbeat(4))), None);
        // The fence list: the extension byte appended, the payload one longer.
        let fence = with_v2_payload_bytes(&plain, 4, &[1]);
        assert_eq!(usize::from(fence[1]), usize::from(plain[1]) + 1);
        assert_eq!(mission_type_of(&fence), Some(1));
        let mut got = Vec::new();
        decode_datagram(&fence, &mut DecodeStats::default(), |_, m| got.push(m));
        assert_eq!(got, vec![count.clone()], "the dialect still reads the rest");
        // Zeros MAVLink 2 cut are restored before a byte past them.
        let zeros = to_bytes(
            header(1),
            &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA::default()),
        );
        assert_eq!(zeros[1], 1, "all-zero payloads keep one byte");
        let rally = with_v2_payload_bytes(&zeros, 4, &[2]);
        assert_eq!(&rally[V2_HEADER..V2_HEADER + 5], &[0, 0, 0, 0, 2]);
        assert_eq!(mission_type_of(&rally), Some(2));
        let mut v1 = Vec::new();
        mavlink::write_v1_msg(&mut v1, header(1), &count).expect("v1");
        assert_eq!(mission_type_of(&v1), Some(0), "MAVLink 1 has no extensions");
    }

    #[test]
    fn mavlink1_frames_decode() {
        let mut out = Vec::new();
        mavlink::write_v1_msg(&mut out, header(4), &heartbeat(3)).expect("v1");
        let mut got = Vec::new();
        decode_datagram(&out, &mut DecodeStats::default(), |h, m| got.push((h, m)));
        assert_eq!(got.len(), 1);
        assert!(matches!(got[0].1, MavMessage::HEARTBEAT(ref h) if h.custom_mode == 3));
    }

    #[test]
    fn endless_garbage_never_grows_the_buffer_unbounded() {
        let mut d = FrameDecoder::new();
        for _ in 0..100 {
            d.push(&[0xFD; 4096]); // all start markers, none completes
            while d.next_frame().is_some() {}
        }
        assert!(d.buffered() <= MAX_BUFFER);
    }

    mod fuzz {
        use super::*;
        use proptest::collection::vec;
        use proptest::prelude::*;

        /// Every message the stream decoder finds when fed `bytes` cut at `cuts` (cycled), as
        /// its bytes (NaN fields compare unequal as messages).
        fn stream(bytes: &[u8], cuts: &[usize]) -> Vec<Vec<u8>> {
            let mut d = FrameDecoder::new();
            let mut got = Vec::new();
            let mut at = 0;
            for &c in cuts.iter().cycle() {
                if at >= bytes.len() {
                    break;
                }
                let end = (at + c.max(1)).min(bytes.len());
                d.push(&bytes[at..end]);
                at = end;
                while let Some(r) = d.next_frame() {
                    got.extend(r.ok().map(|(h, m)| to_bytes(h, &m)));
                }
                assert!(d.buffered() <= MAX_BUFFER);
            }
            got
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(256))]

            #[test]
            fn any_bytes_cut_anywhere_decode_alike_and_cost_at_most_once(
                seed in any::<u64>(),
                frames in 0usize..40,
                cuts in vec(1usize..700, 1..12),
            ) {
                // Hostile frames of every kind, back to back.
                let mut state = seed | 1;
                let mut bytes = Vec::new();
                for _ in 0..frames {
                    hostile::mixed_frame(&mut state, 1, &mut bytes);
                }
                prop_assert_eq!(stream(&bytes, &[bytes.len().max(1)]), stream(&bytes, &cuts));
                let mut stats = DecodeStats::default();
                decode_datagram(&bytes, &mut stats, |_, _| {});
                prop_assert!(stats.checked_bytes <= bytes.len() as u64);
            }

            #[test]
            fn valid_frames_amid_garbage_are_all_found(
                garbage in vec(vec(any::<u8>().prop_filter("no start marker", |b| *b != STX_V1 && *b != STX_V2), 0..60), 1..10),
                modes in vec(any::<u32>(), 10),
            ) {
                let mut bytes = Vec::new();
                let mut want = Vec::new();
                for (k, g) in garbage.iter().enumerate() {
                    bytes.extend_from_slice(g);
                    let h = header(k as u8);
                    bytes.extend(to_bytes(h, &heartbeat(modes[k])));
                    want.push((h, heartbeat(modes[k])));
                }
                let mut got = Vec::new();
                decode_datagram(&bytes, &mut DecodeStats::default(), |h, m| got.push((h, m)));
                prop_assert_eq!(&got, &want);
                let want: Vec<Vec<u8>> = want.iter().map(|(h, m)| to_bytes(*h, m)).collect();
                prop_assert_eq!(stream(&bytes, &[7, 300, 1]), want);
            }
        }
    }
}
