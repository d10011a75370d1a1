//! Options a design sets for later stages (`[tiling] seams`, `[machine] placement`): their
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
