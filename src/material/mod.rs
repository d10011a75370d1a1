//! Material levels and the fabric each one is knitted with (paper §2.2, §5, Fig. 4).
//!
//! A garment is knitted in single-jersey jacquard (SJJ) of two yarns, a firm one and a soft
//! (rubber) one. Every triangle of the garment gets a material level — 0 firm, 1 medium,
//! 2 soft — by hand (`[material]` regions of `design.toml`) or by the inverse design for a body
//! motion (`elastic`). Each level is knitted with one SJJ pattern of the library
//! (`config/patterns.toml`, [`patterns`]), which carries the facts the other stages need:
//! the tile of yarn choices (tiling), the average stitch size (compensation) and the homogenised
//! membrane constants (the cloth simulator).
//!
//! This module sits above every pipeline stage: `design`, `elastic`, `sim`, `compensate` and
//! `tiling` all read it, and it reads none of them.

use serde::{Deserialize, Serialize};

pub mod patterns;

pub use patterns::{
    Membrane, MembraneOverride, Pattern, PatternError, PatternLibrary, PatternOverride, StitchSize,
};

/// The highest material level (0 firm, 1 medium, 2 soft).
pub const MAX_LEVEL: u8 = 2;

/// The number of material levels.
pub const LEVELS: usize = MAX_LEVEL as usize + 1;

/// How many of `levels` are at each level (0 firm, 1 medium, 2 soft); levels above
/// [`MAX_LEVEL`] are not counted.
pub fn count_per_level(levels: &[u8]) -> Vec<usize> {
    let mut counts = vec![0usize; LEVELS];
    for &l in levels {
        if let Some(n) = counts.get_mut(l as usize) {
            *n += 1;
        }
    }
    counts
}

/// The two yarns of single-jersey jacquard.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, Default,
)]
#[serde(rename_all = "lowercase")]
pub enum Yarn {
    #[default]
    Firm,
    Soft,
}

impl Yarn {
    pub fn name(self) -> &'static str {
        match self {
            Yarn::Firm => "firm",
            Yarn::Soft => "soft",
        }
    }
}
