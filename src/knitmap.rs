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

pub use crate::material::Yarn;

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

impl KnittingMap {
    /// `knitting_map.json` bytes (compact JSON, fields in declaration order: deterministic).
    pub fn to_json_bytes(&self) -> Result<Vec<u8>, serde_json::Error> {
        serde_json::to_vec(self)
    }

    /// Checks the invariants listed at the top of this module, plus the knittability rules of
    /// the paper: apex stitches only at course ends, in pairs across consecutive courses of a
    /// yarn region; the end of each course adjacent (sharing a stitch-mesh edge, same wale) to
    /// the start of the next course of its region. `mesh` (when given) must be the stitch mesh
    /// whose vertices the stitches index. Returns the first violation found.
    pub fn check_invariants(&self, mesh: Option<&StitchMesh>) -> Result<(), String> {
        if self.format != KNITTING_MAP_FORMAT {
            return Err(format!("format is {:?}", self.format));
        }
        for (i, s) in self.stitches.iter().enumerate() {
            if s.course >= self.courses || s.wale >= self.wales {
                return Err(format!(
                    "stitch {i} has course {} / wale {} outside {} × {}",
                    s.course, s.wale, self.courses, self.wales
                ));
            }
            let want = if s.kind == StitchKind::Apex { 3 } else { 4 };
            if s.vertices.len() != want {
                return Err(format!(
                    "stitch {i} ({:?}) has {} vertices",
                    s.kind,
                    s.vertices.len()
                ));
            }
            if let Some(m) = mesh {
                if let Some(v) = s.vertices.iter().find(|&&v| v as usize >= m.vertices.len()) {
                    return Err(format!("stitch {i} refers to missing vertex {v}"));
                }
            }
        }
        if let Some(m) = mesh {
            if let Some((f, face)) = m
                .faces
                .iter()
                .enumerate()
                .find(|(_, f)| f.len() != 3 && f.len() != 4)
            {
                return Err(format!("stitch-mesh face {f} has {} vertices", face.len()));
            }
        }
        let by_course = self.stitches_by_course();
        let mut seen = vec![false; self.courses as usize];
        if self.course_order.len() != self.courses as usize {
            return Err(format!(
                "course_order lists {} courses, the map has {}",
                self.course_order.len(),
                self.courses
            ));
        }
        for run in &self.course_order {
            let c = run.course as usize;
            if c >= seen.len() || seen[c] {
                return Err(format!("course {c} listed twice or out of range"));
            }
            seen[c] = true;
            let list = &by_course[c];
            if list.len() as u32 != run.width() || run.last_wale < run.first_wale {
                return Err(format!(
                    "course {c} has {} stitches for wales {}..={}",
                    list.len(),
                    run.first_wale,
                    run.last_wale
                ));
            }
            for (k, &si) in list.iter().enumerate() {
                if self.stitches[si].wale != run.first_wale + k as u32 {
                    return Err(format!(
                        "course {c} is not one contiguous run of wales {}..={} with one stitch each",
                        run.first_wale, run.last_wale
                    ));
                }
            }
            // Apexes only at the ends.
            for &si in list.iter().skip(1).take(list.len().saturating_sub(2)) {
                if self.stitches[si].kind == StitchKind::Apex {
                    return Err(format!(
                        "course {c} has an apex inside it (wale {})",
                        self.stitches[si].wale
                    ));
                }
            }
        }
        // Along each yarn region: alternating directions, continuity, apex pairs.
        let ends = |run: &CourseRun| -> (usize, usize) {
            let list = &by_course[run.course as usize];
            let (first, last) = (list[0], list[list.len() - 1]);
            match run.direction {
                Direction::Right => (first, last),
                Direction::Left => (last, first),
            }
        };
        let mut last_of_region: std::collections::BTreeMap<u32, &CourseRun> =
            std::collections::BTreeMap::new();
        let mut apex_ok = vec![false; self.stitches.len()];
        for run in &self.course_order {
            if let Some(prev) = last_of_region.get(&run.yarn_region) {
                if prev.direction == run.direction {
                    return Err(format!(
                        "courses {} and {} follow each other in yarn region {} with the same direction",
                        prev.course, run.course, run.yarn_region
                    ));
                }
                let (_, end) = ends(prev);
                let (start, _) = ends(run);
                let (e, s) = (&self.stitches[end], &self.stitches[start]);
                if e.wale != s.wale {
                    return Err(format!(
                        "course {} ends at wale {} but the next course {} of region {} starts at wale {}",
                        prev.course, e.wale, run.course, run.yarn_region, s.wale
                    ));
                }
                if mesh.is_some() {
                    let shared = e.vertices.iter().filter(|v| s.vertices.contains(v)).count();
                    if shared < 2 {
                        return Err(format!(
                            "the end of course {} and the start of course {} share no edge",
                            prev.course, run.course
                        ));
                    }
                }
                if e.kind == StitchKind::Apex && s.kind == StitchKind::Apex {
                    apex_ok[end] = true;
                    apex_ok[start] = true;
                }
            }
            last_of_region.insert(run.yarn_region, run);
        }
        if let Some(i) = (0..self.stitches.len())
            .find(|&i| self.stitches[i].kind == StitchKind::Apex && !apex_ok[i])
        {
            return Err(format!(
                "apex stitch {i} (course {}, wale {}) is not paired with an apex of the neighbouring course of its yarn region",
                self.stitches[i].course, self.stitches[i].wale
            ));
        }
        Ok(())
    }
}

impl StitchMesh {
    /// `stitch_mesh.obj` bytes: `v x y z` lines (mm, 6 decimals) and one `f` per stitch
    /// (1-based, as OBJ requires).
    pub fn to_obj_bytes(&self) -> Vec<u8> {
        use std::fmt::Write as _;
        let mut s = String::with_capacity(self.vertices.len() * 40 + self.faces.len() * 30);
        s.push_str("# knitd stitch mesh: one face per stitch (quads and apex triangles)\n");
        for v in &self.vertices {
            let _ = writeln!(s, "v {:.6} {:.6} {:.6}", v.x, v.y, v.z);
        }
        for f in &self.faces {
            s.push('f');
            for &i in f {
                let _ = write!(s, " {}", i + 1);
            }
            s.push('\n');
        }
        s.into_bytes()
    }
}
