//! The needle-selection stream: one record per carriage pass (`needles.jsonl`).
//!
//! This is the "batch mode" output of the Brother back-end: exactly what the driver sends, pass
//! by pass, so golden tests can diff it and the driver can knit it without the design.

use serde::{Deserialize, Serialize};

use crate::knitmap::Direction;

/// The `format` tag of the first line of `needles.jsonl`.
pub const NEEDLE_STREAM_FORMAT: &str = "knitd/needle-stream@1";

/// First line of `needles.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamHeader {
    pub format: String,
    /// Machine profile name, e.g. `"kh868"`.
    pub machine: String,
    pub needle_count: u16,
    /// Needle index (0 = leftmost, L100 on a KH868) of wale 0 of the knitting map.
    pub wale0_needle: u16,
}

/// One carriage pass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pass {
    /// Pass number, from 0, in knitting order.
    pub pass: u32,
    /// Knitting-map course, or `None` for cast-on / bind-off passes.
    pub course: Option<u32>,
    pub direction: Direction,
    /// Needle indices that knit on this pass, inclusive.
    pub working: [u16; 2],
    /// Needle ranges (inclusive) that must be in hold position (E) during this pass.
    #[serde(default)]
    pub hold: Vec<[u16; 2]>,
    /// The line bytes sent on the wire, lowercase hex: bit i of byte j selects needle 8j+i
    /// (selected needles knit the yarn in feeder B).
    pub selection: String,
    pub feeder_a: String,
    pub feeder_b: String,
    /// Things a person must do before this pass (hold needles, join yarn, …).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

/// A whole stream.
#[derive(Debug, Clone, PartialEq)]
pub struct NeedleStream {
    pub header: StreamHeader,
    pub passes: Vec<Pass>,
}

/// Where wale 0 of the knitting map sits on the needle bed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// Centre the map's wales on the bed.
    #[default]
    Centered,
    /// Put wale 0 on this needle index (0 = leftmost).
    Needle(u16),
}
