//! Options a design sets for later stages (`[compensation]`, `[tiling] seams`,
//! `[machine] placement`): their
//! types live here, with the rest of what the user writes, so that `design` needs nothing from
//! the stages below it. The stages re-export them.

use serde::{Deserialize, Serialize};

/// How pattern coordinates are flooded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SeamMode {
    /// Flood without crossing the MST paths between singular vertices (paper §5.2).
    #[default]
    Mst,
    /// Plain breadth-first flooding from one stitch per region.
    Bfs,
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

/// Options of the compensation (`[compensation]` of `design.toml`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CompensateOptions {
    /// Build M̃ at all (off: the stitch mesh is built on M, for comparisons).
    pub enabled: bool,
    /// Most local/global iterations.
    pub max_iterations: usize,
    /// Stop when one more iteration would move no vertex by more than this fraction of the
    /// bounding-box diagonal.
    pub tolerance: f64,
}

impl Default for CompensateOptions {
    fn default() -> Self {
        CompensateOptions {
            enabled: true,
            max_iterations: 50,
            tolerance: 1e-6,
        }
    }
}

impl CompensateOptions {
    /// The most iterations a design may ask for: far more than any garment needs, few enough
    /// that a wrong value cannot keep a planner busy for hours.
    pub const MAX_ITERATIONS: usize = 10_000;
    /// The range of `tolerance` (a fraction of the garment's size): below, rounding decides;
    /// above, M̃ would be off by more than a stitch on a garment of a few hundred mm.
    pub const TOLERANCE_RANGE: (f64, f64) = (1e-12, 1e-3);

    /// Checks the options; the error names the field and says what is wrong (one sentence).
    pub fn validate(&self) -> Result<(), BadOption> {
        if !(1..=Self::MAX_ITERATIONS).contains(&self.max_iterations) {
            return Err(BadOption {
                key: "max_iterations",
                problem: format!(
                    "{}, not between 1 and {}",
                    self.max_iterations,
                    Self::MAX_ITERATIONS
                ),
            });
        }
        let (lo, hi) = Self::TOLERANCE_RANGE;
        if !(self.tolerance >= lo && self.tolerance <= hi) {
            return Err(BadOption {
                key: "tolerance",
                problem: format!(
                    "{}, not a fraction of the garment's size between {lo:e} and {hi:e}",
                    self.tolerance
                ),
            });
        }
        Ok(())
    }
}

/// A `[compensation]` value out of its range: the key and what is wrong with the value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("compensation.{key} = {problem}")]
pub struct BadOption {
    pub key: &'static str,
    pub problem: String,
}
