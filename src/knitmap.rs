//! The knitting map and stitch mesh: the hand-over between the design pipeline and the machines.
//!
//! Invariants every producer keeps and every consumer may rely on:
//! - every stitch belongs to exactly one course;
//! - a course covers one contiguous run of wales `first_wale..=last_wale`, exactly one stitch per
//!   wale (wale = the strip between two neighbouring wale curves, counted from 0);
//! - `course_order` lists every course once, in knitting order, and directions alternate along
//!   each yarn region;
//! - the stitch mesh faces are quads (4 vertices) or triangles (3 vertices).

use serde::{Deserialize, Serialize};

/// The `format` tag of `knitting_map.json`.
pub const KNITTING_MAP_FORMAT: &str = "knitd/knitting-map@1";

/// Direction of a carriage pass: `+` is left to right (increasing wale / needle index).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Direction {
    #[serde(rename = "+")]
    Right,
    #[serde(rename = "-")]
    Left,
}

impl Direction {
    pub fn reversed(self) -> Direction {
        match self {
            Direction::Right => Direction::Left,
            Direction::Left => Direction::Right,
        }
    }

    pub fn symbol(self) -> &'static str {
        match self {
            Direction::Right => "+",
            Direction::Left => "-",
        }
    }
}

/// What kind of element a stitch is in the stitch mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StitchKind {
    /// A regular stitch (quad).
    Quad,
    /// A short-row end (triangle of a left-end or right-end pair).
    Apex,
    /// A support stitch added at the boundary so one course meets the next (paper Appendix A).
    Support,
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

/// One stitch of the knitting map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stitch {
    pub course: u32,
    pub wale: u32,
    pub kind: StitchKind,
    /// Indices into the stitch mesh's vertices (the face of this stitch).
    pub vertices: Vec<u32>,
    /// Material level: 0 firm, 1 medium, 2 soft (0 until tiling runs).
    #[serde(default)]
    pub level: u8,
    /// Name of the SJJ pattern tiled here (`None` before tiling).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pattern: Option<String>,
    /// Pattern coordinate (course row i, wale column j) inside the pattern tile.
    #[serde(default)]
    pub pattern_coord: [u32; 2],
    /// The yarn this stitch is knitted with.
    #[serde(default)]
    pub yarn: Yarn,
}

/// One course in knitting order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CourseRun {
    pub course: u32,
    pub direction: Direction,
    pub first_wale: u32,
    pub last_wale: u32,
    /// Courses of one yarn region are knitted with one continuous yarn.
    pub yarn_region: u32,
}

impl CourseRun {
    /// Number of stitches (wales) in the course.
    pub fn width(&self) -> u32 {
        self.last_wale - self.first_wale + 1
    }
}

/// The knitting map (`knitting_map.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KnittingMap {
    pub format: String,
    pub stitch_width_mm: f64,
    pub stitch_height_mm: f64,
    /// Number of wales (strips between wale curves).
    pub wales: u32,
    /// Number of courses.
    pub courses: u32,
    pub stitches: Vec<Stitch>,
    /// Every course once, in knitting order.
    pub course_order: Vec<CourseRun>,
}

impl KnittingMap {
    /// For each course index, the indices into `stitches` ordered by wale.
    pub fn stitches_by_course(&self) -> Vec<Vec<usize>> {
        let mut by_course = vec![Vec::new(); self.courses as usize];
        for (i, s) in self.stitches.iter().enumerate() {
            if let Some(list) = by_course.get_mut(s.course as usize) {
                list.push(i);
            }
        }
        for list in &mut by_course {
            list.sort_by_key(|&i| self.stitches[i].wale);
        }
        by_course
    }
}

/// The stitch mesh (`stitch_mesh.obj`): one face per stitch, quads and triangles.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StitchMesh {
    pub vertices: Vec<nalgebra::Vector3<f64>>,
    pub faces: Vec<Vec<u32>>,
}
