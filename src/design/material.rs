//! The material distribution: a material level (0 firm, 1 medium, 2 soft) per garment triangle.
//!
//! For now the design paints it (`[material]` in `design.toml`); the inverse-design stage will
//! later produce the same per-triangle levels by simulation.

use serde::{Deserialize, Serialize};

/// `[material]` of `design.toml`. Later regions win over earlier ones.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Level of every triangle no region covers: 0 firm, 1 medium, 2 soft.
    #[serde(default)]
    pub default_level: u8,
    #[serde(default, rename = "region")]
    pub regions: Vec<MaterialRegion>,
}

/// One painted region (`[[material.region]]`): a level and exactly one selector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialRegion {
    pub level: u8,
    #[serde(default)]
    pub sphere: Option<Sphere>,
    #[serde(default)]
    pub r#box: Option<BoxRegion>,
    #[serde(default)]
    pub faces: Option<Vec<u32>>,
    #[serde(default)]
    pub group: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sphere {
    pub center: [f64; 3],
    pub radius_mm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxRegion {
    pub min: [f64; 3],
    pub max: [f64; 3],
}
