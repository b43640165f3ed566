//! The `.tlog` recorder: every frame sent or received, each after an 8-byte big-endian
//! microsecond timestamp (Unix time), as MAVProxy writes them.

use std::io::Write;
use std::path::Path;

/// A tlog being written, or none.
#[derive(Debug, Default)]
pub(super) struct Tlog {
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl Tlog {
    /// A new tlog at `path`, or a recorder that records nothing.
    pub(super) fn create(path: Option<&Path>) -> std::io::Result<Tlog> {
        Ok(Tlog {
            file: match path {
                Some(p) => Some(std::io::BufWriter::new(std::fs::File::create(p)?)),
                None => None,
            },
        })
    }

    /// Whether anything is recorded.
    pub(super) fn is_on(&self) -> bool {
        self.file.is_some()
    }

    /// Appends one entry: the timestamp, then the raw frame.
    pub(super) fn entry(&mut self, stamp_us: u64, frame: &[u8]) {
        if let Some(t) = self.file.as_mut() {
            let _ = t.write_all(&stamp_us.to_be_bytes());
            let _ = t.write_all(frame);
        }
    }

    /// Writes out what is buffered.
    pub(super) fn flush(&mut self) -> std::io::Result<()> {
        match self.file.as_mut() {
            Some(t) => t.flush(),
            None => Ok(()),
        }
    }
}
