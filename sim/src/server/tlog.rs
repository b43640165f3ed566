//! The `.tlog` recorder: every frame sent or received, each after an 8-byte big-endian
//! microsecond timestamp (Unix time), as MAVProxy writes them.

use std::io::Write;
use std::path::Path;

/// Bytes gathered before they are written out.
const CHUNK: usize = 64 * 1024;

/// A tlog being written, or none. Entries are gathered whole and written out in chunks of
/// whole entries, so a recorder killed at any moment (`kill -9`) leaves a file that ends on an
/// entry boundary: every tlog reader can read it to its end.
#[derive(Debug, Default)]
pub(super) struct Tlog {
    file: Option<std::fs::File>,
    buf: Vec<u8>,
}

impl Tlog {
    /// A new tlog at `path`, or a recorder that records nothing.
    pub(super) fn create(path: Option<&Path>) -> std::io::Result<Tlog> {
        Ok(Tlog {
            file: match path {
                Some(p) => Some(std::fs::File::create(p)?),
                None => None,
            },
            buf: Vec::with_capacity(CHUNK + 512),
        })
    }

    /// Whether anything is recorded.
    pub(super) fn is_on(&self) -> bool {
        self.file.is_some()
    }

    /// Appends one entry: the timestamp, then the raw frame.
    pub(super) fn entry(&mut self, stamp_us: u64, frame: &[u8]) {
        if self.file.is_some() {
            self.buf.extend_from_slice(&stamp_us.to_be_bytes());
            self.buf.extend_from_slice(frame);
            if self.buf.len() >= CHUNK {
                let _ = self.write_out();
            }
        }
    }

    fn write_out(&mut self) -> std::io::Result<()> {
        let Some(f) = self.file.as_mut() else {
            return Ok(());
        };
        let r = f.write_all(&self.buf);
        self.buf.clear();
        r
    }

    /// Writes out what is gathered.
    pub(super) fn flush(&mut self) -> std::io::Result<()> {
        self.write_out()?;
        match self.file.as_mut() {
            Some(f) => f.flush(),
            None => Ok(()),
        }
    }
}
