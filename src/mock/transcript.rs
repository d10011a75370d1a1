//! Frame transcripts: every frame the mock saw or sent, with its time, one JSON object a line:
//! `{"t_us":1234,"from":"host","frame":"0501a1"}` (`frame` is the unframed payload in hex).

use std::fs::File;
use std::io::{BufWriter, Write};

use serde::{Deserialize, Serialize};

/// Who sent a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum From {
    Host,
    Device,
}

/// One transcript line.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TranscriptEntry {
    pub t_us: u64,
    pub from: From,
    pub frame: String,
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

impl TranscriptEntry {
    pub fn host(t_us: u64, payload: &[u8]) -> TranscriptEntry {
        TranscriptEntry {
            t_us,
            from: From::Host,
            frame: hex(payload),
        }
    }

    pub fn device(t_us: u64, payload: &[u8]) -> TranscriptEntry {
        TranscriptEntry {
            t_us,
            from: From::Device,
            frame: hex(payload),
        }
    }

    /// The payload bytes (`None` if `frame` is not hex).
    pub fn payload(&self) -> Option<Vec<u8>> {
        crate::machine::brother::plan::decode_hex(&self.frame)
    }
}

/// A transcript being written (buffered; flushed on finish).
pub struct Transcript {
    out: Option<BufWriter<File>>,
    error: Option<std::io::Error>,
}

impl Transcript {
    pub fn new(out: Option<BufWriter<File>>) -> Transcript {
        Transcript { out, error: None }
    }

    pub fn push(&mut self, entry: TranscriptEntry) {
        if let (Some(w), None) = (self.out.as_mut(), &self.error) {
            let line = serde_json::to_string(&entry).unwrap_or_default();
            if let Err(e) = writeln!(w, "{line}") {
                self.error = Some(e);
            }
        }
    }

    pub fn finish(mut self) -> std::io::Result<()> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        match self.out.as_mut() {
            Some(w) => w.flush(),
            None => Ok(()),
        }
    }
}

/// Parses a transcript file's text.
pub fn parse(text: &str) -> Result<Vec<TranscriptEntry>, String> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| serde_json::from_str(l).map_err(|e| format!("line {}: {e}", i + 1)))
        .collect()
}
