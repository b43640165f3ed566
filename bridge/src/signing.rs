//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>), sans-IO:
//! the key, signing outgoing frames and judging incoming ones, with the time injected.
//!
//! A signed frame carries, after its checksum, a link id, a 48-bit timestamp (10 µs units since
//! 2015-01-01 00:00 UTC) and the first 6 bytes of SHA-256(key ‖ the frame up to there). A
//! receiver accepts a signed frame only if the signature is right and the timestamp is newer
//! than the last one of its stream (link id, system, component), or, for a stream not seen
//! before, no more than a minute older than the newest timestamp the receiver knows: a
//! recorded frame cannot be replayed.

use std::collections::HashMap;
use std::path::Path;

use mavlink::dialects::ardupilotmega::{MavMessage, RADIO_STATUS_DATA};
use mavlink::{MAVLinkV2MessageRaw, MavHeader, MessageData};
use sha2::{Digest, Sha256};

/// Unix time of the signing epoch (2015-01-01 00:00:00 UTC), microseconds.
pub const SIGNING_EPOCH_UNIX_US: u64 = 1_420_070_400_000_000;

/// A new stream may start at most this much (10 µs units: one minute) before the newest
/// timestamp seen.
const NEW_STREAM_WINDOW: u64 = 60 * 100_000;

/// Signature bytes after the checksum: link id, timestamp, signature.
const SIGNATURE_LEN: usize = 13;

/// The signing timestamp (10 µs since 2015) of a Unix time in microseconds.
pub fn timestamp_of_unix_us(unix_us: u64) -> u64 {
    unix_us.saturating_sub(SIGNING_EPOCH_UNIX_US) / 10
}

/// A 32-byte secret key.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(pub [u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(..)") // Never printed.
    }
}

/// Why a key file could not be used.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KeyError {
    /// The file could not be read.
    Unreadable(String),
    /// Empty, or more than one line.
    NotOneLine,
}

impl std::fmt::Display for KeyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            KeyError::Unreadable(e) => write!(f, "cannot read the signing key file: {e}"),
            KeyError::NotOneLine => f.write_str(
                "the signing key file must hold one line: 64 hex characters (the 32-byte key) or a passphrase",
            ),
        }
    }
}

impl std::error::Error for KeyError {}

impl SigningKey {
    /// The key a key file's text holds: 64 hex characters are the key itself; any other single
    /// line is a passphrase, hashed with SHA-256 into the key (MAVProxy's `signing setup
    /// PASSPHRASE`).
    pub fn from_text(text: &str) -> Result<SigningKey, KeyError> {
        let line = text.strip_suffix('\n').unwrap_or(text);
        let line = line.strip_suffix('\r').unwrap_or(line);
        if line.is_empty() || line.contains('\n') {
            return Err(KeyError::NotOneLine);
        }
        if line.len() == 64 && line.bytes().all(|b| b.is_ascii_hexdigit()) {
            let mut key = [0u8; 32];
            for (k, pair) in key.iter_mut().zip(line.as_bytes().chunks(2)) {
                let hex = std::str::from_utf8(pair).unwrap_or("00");
                *k = u8::from_str_radix(hex, 16).unwrap_or(0);
            }
            return Ok(SigningKey(key));
        }
        Ok(SigningKey::from_passphrase(line))
    }

    /// SHA-256 of the passphrase, as MAVProxy and pymavlink make a key of one.
    pub fn from_passphrase(passphrase: &str) -> SigningKey {
        SigningKey(Sha256::digest(passphrase.as_bytes()).into())
    }

    /// Reads a key file (see [`SigningKey::from_text`]).
    pub fn load(path: &Path) -> Result<SigningKey, KeyError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| KeyError::Unreadable(format!("{}: {e}", path.display())))?;
        SigningKey::from_text(&text)
    }

    /// The signature of `signed`: a frame from its start marker through its timestamp.
    fn signature(&self, signed: &[u8]) -> [u8; 6] {
        let mut h = Sha256::new();
        h.update(self.0);
        h.update(signed);
        let d = h.finalize();
        [d[0], d[1], d[2], d[3], d[4], d[5]]
    }
}

/// Signs outgoing frames: each gets a timestamp newer than the last.
#[derive(Debug, Clone)]
pub struct Signer {
    key: SigningKey,
    link_id: u8,
    last: u64,
}

impl Signer {
    /// Signs as `link_id` with `key`.
    pub fn new(key: SigningKey, link_id: u8) -> Signer {
        Signer {
            key,
            link_id,
            last: 0,
        }
    }

    /// Replaces the key (SETUP_SIGNING).
    pub fn set_key(&mut self, key: SigningKey) {
        self.key = key;
    }

    /// Appends `msg` as a signed MAVLink 2 frame to `out`, stamped `now` (a signing timestamp,
    /// raised to one past the last if the clock has not moved); returns its length.
    pub fn encode(
        &mut self,
        header: MavHeader,
        msg: &MavMessage,
        now: u64,
        out: &mut Vec<u8>,
    ) -> usize {
        let stamp = now.max(self.last + 1) & 0xFFFF_FFFF_FFFF;
        self.last = stamp;
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_for_signing(header, msg);
        *raw.signature_link_id_mut() = self.link_id;
        raw.signature_timestamp_bytes_mut()
            .copy_from_slice(&stamp.to_le_bytes()[..6]);
        let bytes = raw.raw_bytes();
        let sig = self.key.signature(&bytes[..bytes.len() - 6]);
        raw.signature_value_mut().copy_from_slice(&sig);
        out.extend_from_slice(raw.raw_bytes());
        raw.raw_bytes().len()
    }
}

impl Signer {
    /// Signs again a signed frame whose bytes were changed after [`Signer::encode`] (its
    /// link id and timestamp stay).
    pub fn resign(&self, frame: &mut [u8]) {
        let n = frame.len();
        let sig = self.key.signature(&frame[..n - 6]);
        frame[n - 6..].copy_from_slice(&sig);
    }
}

/// What [`Verifier::check`] made of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Signed with the key, fresh.
    Accepted,
    /// Unsigned, but a message the spec lets through unsigned (RADIO_STATUS).
    AllowedUnsigned,
    /// Unsigned (or MAVLink 1).
    Unsigned,
    /// Signed with another key, or altered.
    BadSignature,
    /// Signed with the key, but not newer than its stream's last frame (a replay), or a new
    /// stream more than a minute old.
    Stale,
}

impl Verdict {
    /// Whether the frame may be acted on.
    pub fn accepted(self) -> bool {
        matches!(self, Verdict::Accepted | Verdict::AllowedUnsigned)
    }
}

/// Counts of what a verifier refused.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct VerifyStats {
    /// Unsigned frames dropped.
    pub unsigned: u64,
    /// Frames with a wrong signature dropped.
    pub bad_signature: u64,
    /// Replayed or stale frames dropped.
    pub stale: u64,
}

/// Judges incoming frames against a key, keeping the newest timestamp of every stream.
#[derive(Debug, Clone)]
pub struct Verifier {
    key: SigningKey,
    streams: HashMap<(u8, u8, u8), u64>,
    newest: u64,
    /// What was refused.
    pub stats: VerifyStats,
}

impl Verifier {
    /// A verifier for `key` that has seen nothing.
    pub fn new(key: SigningKey) -> Verifier {
        Verifier {
            key,
            streams: HashMap::new(),
            newest: 0,
            stats: VerifyStats::default(),
        }
    }

    /// Replaces the key (SETUP_SIGNING); the streams' timestamps are kept.
    pub fn set_key(&mut self, key: SigningKey) {
        self.key = key;
    }

    /// Judges one whole frame `raw` (start marker to its end) at `now` (a signing timestamp,
    /// the receiver's clock), counting what it refuses.
    pub fn check(&mut self, raw: &[u8], now: u64) -> Verdict {
        self.newest = self.newest.max(now);
        let verdict = self.judge(raw);
        match verdict {
            Verdict::Unsigned => self.stats.unsigned += 1,
            Verdict::BadSignature => self.stats.bad_signature += 1,
            Verdict::Stale => self.stats.stale += 1,
            Verdict::Accepted | Verdict::AllowedUnsigned => {}
        }
        verdict
    }

    fn judge(&mut self, raw: &[u8]) -> Verdict {
        let v2 = raw.len() >= 12 && raw[0] == 0xFD;
        if !v2 || raw[2] & 0x01 == 0 {
            let id = if v2 {
                u32::from_le_bytes([raw[7], raw[8], raw[9], 0])
            } else {
                raw.get(5).map_or(u32::MAX, |&b| u32::from(b))
            };
            return if id == RADIO_STATUS_DATA::ID {
                Verdict::AllowedUnsigned
            } else {
                Verdict::Unsigned
            };
        }
        if raw.len() < 12 + SIGNATURE_LEN {
            return Verdict::BadSignature;
        }
        let sig_at = raw.len() - 6;
        if self.key.signature(&raw[..sig_at]) != raw[sig_at..] {
            return Verdict::BadSignature;
        }
        let t = &raw[raw.len() - 12..sig_at];
        let stamp = u64::from_le_bytes([t[0], t[1], t[2], t[3], t[4], t[5], 0, 0]);
        let stream = (raw[raw.len() - SIGNATURE_LEN], raw[5], raw[6]);
        let fresh = match self.streams.get(&stream) {
            Some(&last) => stamp > last,
            None => stamp + NEW_STREAM_WINDOW >= self.newest,
        };
        if !fresh {
            return Verdict::Stale;
        }
        self.streams.insert(stream, stamp);
        self.newest = self.newest.max(stamp);
        Verdict::Accepted
    }
}

/// The new key a SETUP_SIGNING carries.
pub fn setup_key(msg: &MavMessage) -> Option<SigningKey> {
    match msg {
        MavMessage::SETUP_SIGNING(s) => Some(SigningKey(s.secret_key)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame;
    use crate::vocab;

    const ME: MavHeader = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };

    fn signed(key: &SigningKey, stamp: u64) -> Vec<u8> {
        let mut out = Vec::new();
        Signer::new(key.clone(), 1).encode(ME, &vocab::arm(1, true), stamp, &mut out);
        out
    }

    #[test]
    fn key_files_hold_hex_or_a_passphrase() {
        let hex = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF\n";
        let k = SigningKey::from_text(hex).expect("hex");
        assert_eq!(k.0[1], 0x11);
        assert_eq!(k.0[31], 0xFF);
        // A passphrase is hashed: SHA-256("reforest") as MAVProxy's `signing setup reforest`.
        let p = SigningKey::from_text("reforest\n").expect("passphrase");
        assert_eq!(p, SigningKey::from_passphrase("reforest"));
        assert_ne!(p.0, [0; 32]);
        assert_eq!(SigningKey::from_text(""), Err(KeyError::NotOneLine));
        assert_eq!(SigningKey::from_text("a\nb\n"), Err(KeyError::NotOneLine));
    }

    #[test]
    fn signed_frames_decode_and_verify_and_nothing_else_does() {
        let key = SigningKey::from_passphrase("reforest");
        let now = 500_000_000;
        let good = signed(&key, now);
        // Still an ordinary frame to the decoder.
        let mut n = 0;
        frame::decode_datagram(&good, &mut frame::DecodeStats::default(), |_, _| n += 1);
        assert_eq!(n, 1);
        let mut v = Verifier::new(key.clone());
        assert_eq!(v.check(&good, now), Verdict::Accepted);
        assert_eq!(v.check(&good, now), Verdict::Stale, "a replay");
        assert_eq!(
            v.check(&signed(&SigningKey::from_passphrase("other"), now + 5), now),
            Verdict::BadSignature
        );
        let mut altered = signed(&key, now + 6);
        altered[10] ^= 1;
        assert_eq!(v.check(&altered, now), Verdict::BadSignature);
        assert_eq!(
            v.check(&frame::to_bytes(ME, &vocab::arm(1, true)), now),
            Verdict::Unsigned
        );
        assert_eq!(
            v.check(
                &frame::to_bytes(ME, &MavMessage::RADIO_STATUS(Default::default())),
                now
            ),
            Verdict::AllowedUnsigned
        );
        assert_eq!(v.check(&signed(&key, now + 7), now), Verdict::Accepted);
        assert_eq!(
            v.stats,
            VerifyStats {
                unsigned: 1,
                bad_signature: 2,
                stale: 1
            }
        );
    }

    #[test]
    fn a_new_stream_more_than_a_minute_old_is_refused() {
        let key = SigningKey::from_passphrase("k");
        let now = 900_000_000;
        let mut v = Verifier::new(key.clone());
        assert_eq!(
            v.check(&signed(&key, now - NEW_STREAM_WINDOW - 1), now),
            Verdict::Stale
        );
        assert_eq!(
            v.check(&signed(&key, now - NEW_STREAM_WINDOW + 1), now),
            Verdict::Accepted
        );
    }

    #[test]
    fn the_signer_never_repeats_a_timestamp() {
        let key = SigningKey::from_passphrase("k");
        let mut s = Signer::new(key.clone(), 0);
        let mut v = Verifier::new(key);
        for _ in 0..5 {
            let mut out = Vec::new();
            s.encode(ME, &vocab::arm(1, false), 1000, &mut out);
            assert_eq!(v.check(&out, 1000), Verdict::Accepted);
        }
    }
}
