//! Wale curves and the knittable stitch mesh between them (paper §4.1–4.3).
//!
//! - [`wale_curves`]: isocurves of the geodesic field at k·s_w, oriented along n × ∇F,
//!   sampled into an even number of segments of length ≈ s_h.
//! - [`build_stitch_mesh`]: between each pair of neighbouring wale curves, the shortest path
//!   through the graph Γ of anchor bridges (operators AB-, A-, B-, BB-advance, paper Fig. 8),
//!   weighted by new bridge length plus the apex-diffusion term w·exp(−D²).
//!
//! The result, [`StitchMeshBuild`], keeps the strip structure (which face lies on which wale
//! curve segment) that `courses` needs to trace courses.

mod diffusion;
pub mod grid;
mod stats;
mod strip;
#[cfg(test)]
pub(crate) mod testmesh;
mod wales;

use nalgebra::Vector3;
use serde::Serialize;

pub use grid::{FxHashMap, FxHasher, PointGrid};
pub use stats::{ApexSpacing, BridgeStats};
pub use wales::{resample_even, wale_curves, WaleCurve};

use crate::progress::Progress;

/// Errors of the wale-curve and stitch-mesh stages.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum StitchError {
    #[error("{name} is {value}, which is not a usable stitch size")]
    #[diagnostic(help(
        "stitch sizes are positive millimetres, small against the garment (e.g. 3.0 × 2.0)"
    ))]
    InvalidParameter { name: String, value: f64 },

    #[error("the distance field has {values} values but the mesh has {vertices} vertices")]
    #[diagnostic(help("pass one distance per mesh vertex, in vertex order"))]
    DistanceLength { values: usize, vertices: usize },

    #[error("the distance field is not finite at vertex {vertex}")]
    #[diagnostic(help(
        "the field stage produced NaN/inf there; check that every vertex is reachable from the source"
    ))]
    NonFiniteDistance { vertex: usize },

    #[error("triangle {triangle} refers to vertex {vertex}, which does not exist")]
    #[diagnostic(help("the mesh is corrupt; load it through `design` so it is validated"))]
    BadTriangle { triangle: usize, vertex: u32 },

    #[error(
        "the distance field spans only {span_mm:.3} mm, less than one stitch width ({s_w} mm): no wale curve"
    )]
    #[diagnostic(help("use a smaller stitch_width_mm or check the field's source"))]
    NoWaleCurves { span_mm: f64, s_w: f64 },

    #[error(
        "the wale curve at level {level} (F = {value_mm:.3} mm) is a closed loop of {length_mm:.1} mm through triangle {triangle}"
    )]
    #[diagnostic(help(
        "closed wales cannot be knitted: cut the surface from the field's local maximum inside the loop to the boundary and recompute the field (paper §4.1)"
    ))]
    ClosedWaleCurve {
        level: i64,
        value_mm: f64,
        length_mm: f64,
        triangle: usize,
    },
}

/// Parameters of the stitch-mesh stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StitchParams {
    /// s_w: spacing of the wale curves, mm.
    pub stitch_width_mm: f64,
    /// s_h: sample spacing along a wale curve, mm.
    pub stitch_height_mm: f64,
    /// Add the apex-diffusion term w·exp(−D²) (paper §4.3).
    pub apex_diffusion: bool,
    /// The unit of D in the diffusion term: D = (distance to the nearest apex of an earlier
    /// strip) / `diffusion_length_mm`. Default: one stitch width, so the repulsion is felt
    /// within about two stitches (w·e^(−4) ≈ 1.8·s_w at D = 2).
    pub diffusion_length_mm: f64,
    /// How the shortest path through Γ is found.
    pub solver: PathSolver,
}

/// Shortest-path solver for the graph Γ of one strip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum PathSolver {
    /// Relax Γ's layers in order (Γ is a layered DAG); the default, faster.
    #[default]
    Layered,
    /// petgraph's Dijkstra on the same graph (same costs; kept for comparison).
    Petgraph,
}

impl StitchParams {
    /// Diffusion on, D measured in stitch widths.
    pub fn new(stitch_width_mm: f64, stitch_height_mm: f64) -> Self {
        StitchParams {
            stitch_width_mm,
            stitch_height_mm,
            apex_diffusion: true,
            diffusion_length_mm: stitch_width_mm,
            solver: PathSolver::Layered,
        }
    }

    /// λ = s_w + 2·s_h, the longest bridge allowed before enlargement (paper §4.2).
    pub fn lambda_mm(&self) -> f64 {
        self.stitch_width_mm + 2.0 * self.stitch_height_mm
    }

    /// w = 100·s_w, the weight of the diffusion term.
    pub fn diffusion_weight(&self) -> f64 {
        100.0 * self.stitch_width_mm
    }
}

/// Shape of a stitch-mesh face, given by its first sample on the lower curve A (`a`) and on the
/// upper curve B (`b`) of its strip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum FaceShape {
    /// a_a, a_{a+1}, b_{b+1}, b_b.
    Quad,
    /// Edge a_a a_{a+1} on A, apex b_b on B (the end of a course at the upper wale side).
    TriangleOnA,
    /// Edge b_b b_{b+1} on B, apex a_a on A (the end of a course at the lower wale side).
    TriangleOnB,
}

/// One face of the stitch mesh, inside strip `strip`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Face {
    pub strip: u32,
    pub shape: FaceShape,
    pub a: u32,
    pub b: u32,
}

impl Face {
    /// The segment of the lower curve this face lies on (None for a triangle with its apex on A).
    pub fn segment_on_a(&self) -> Option<u32> {
        (self.shape != FaceShape::TriangleOnB).then_some(self.a)
    }

    /// The segment of the upper curve this face lies on.
    pub fn segment_on_b(&self) -> Option<u32> {
        (self.shape != FaceShape::TriangleOnA).then_some(self.b)
    }

    /// Knitting direction parity: the segment index parity, the same for every face of a course
    /// (even: left to right).
    pub fn parity(&self) -> u32 {
        self.segment_on_a().or(self.segment_on_b()).unwrap_or(0) % 2
    }
}

/// The tessellation of one strip between a lower curve A and an upper curve B.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Strip {
    /// Wale index: level of A minus the lowest curve level.
    pub wale: u32,
    /// Index of curve A (lower) in [`StitchMeshBuild::curves`].
    pub lower: u32,
    /// Index of curve B (upper).
    pub upper: u32,
    /// Faces `faces.0 .. faces.1` of [`StitchMeshBuild::faces`], in order along the strip:
    /// consecutive faces share a bridge.
    pub faces: (u32, u32),
    /// λ used for this strip (s_w + 2s_h, enlarged by 10 % steps when no path existed).
    pub lambda_mm: f64,
    /// How many 10 % enlargements of λ were needed.
    pub enlargements: u32,
    /// The target bijective pair was unreachable even after enlarging λ; the strip stops at
    /// the farthest reachable one.
    pub truncated: bool,
}

/// One λ enlargement, for the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LambdaEnlargement {
    pub wale: u32,
    pub lower_curve: u32,
    pub upper_curve: u32,
    pub lambda_mm: f64,
    pub enlargements: u32,
    pub truncated: bool,
}

/// Statistics of the stitch-mesh stage (part of `report.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StitchReport {
    pub wale_curves: usize,
    pub strips: usize,
    pub faces: usize,
    pub quads: usize,
    pub triangles: usize,
    /// Apex vertices (one per left-end or right-end pair; a BB-advance has two pairs on one).
    pub apex_pairs: usize,
    /// Bridge lengths divided by s_w.
    pub bridges: BridgeStats,
    /// Distance from each apex vertex to the nearest other apex vertex.
    pub apex_spacing: ApexSpacing,
    pub lambda_enlargements: Vec<LambdaEnlargement>,
    /// Neighbouring curve pairs with no bijective pair (too far apart or too short to mesh).
    pub unmeshed_curve_pairs: usize,
    pub apex_diffusion: bool,
}

/// The stitch mesh with its strip structure.
#[derive(Debug, Clone, PartialEq)]
pub struct StitchMeshBuild {
    pub params: StitchParams,
    pub curves: Vec<WaleCurve>,
    /// `curve_offsets[c]` is the global vertex id of sample 0 of curve c; `[curves.len()]` is
    /// the total number of samples.
    pub curve_offsets: Vec<u32>,
    pub strips: Vec<Strip>,
    pub faces: Vec<Face>,
    /// Number of wales (strips between the lowest and the highest curve level).
    pub wales: u32,
    /// Lowest curve level (wale 0 lies between this level and the next).
    pub base_level: i64,
    pub report: StitchReport,
}

impl StitchMeshBuild {
    /// Global vertex id of sample `j` of curve `c`.
    pub fn vertex(&self, c: u32, j: u32) -> u32 {
        self.curve_offsets[c as usize] + j
    }

    /// Position of sample `j` of curve `c`.
    pub fn position(&self, c: u32, j: u32) -> Vector3<f64> {
        self.curves[c as usize].points[j as usize]
    }

    /// The face's corners as (curve, sample) pairs, counter-clockwise seen from the normal side.
    pub fn face_corners(&self, f: &Face) -> Vec<(u32, u32)> {
        let (corners, n) = self.face_corner_array(f);
        corners[..n].to_vec()
    }

    /// [`StitchMeshBuild::face_corners`] without allocating: the corners and their count.
    pub fn face_corner_array(&self, f: &Face) -> ([(u32, u32); 4], usize) {
        let s = &self.strips[f.strip as usize];
        let (ca, cb) = (s.lower, s.upper);
        match f.shape {
            FaceShape::Quad => ([(ca, f.a), (cb, f.b), (cb, f.b + 1), (ca, f.a + 1)], 4),
            FaceShape::TriangleOnA => ([(ca, f.a), (cb, f.b), (ca, f.a + 1), (0, 0)], 3),
            FaceShape::TriangleOnB => ([(ca, f.a), (cb, f.b), (cb, f.b + 1), (0, 0)], 3),
        }
    }

    /// Every bridge of every strip as (strip, lower sample, upper sample), in strip order.
    pub fn bridges(&self) -> impl Iterator<Item = (u32, u32, u32)> + '_ {
        self.strips.iter().enumerate().flat_map(move |(si, s)| {
            let faces = &self.faces[s.faces.0 as usize..s.faces.1 as usize];
            let first = faces.first().map(|f| (si as u32, f.a, f.b));
            first
                .into_iter()
                .chain(faces.iter().map(move |f| match f.shape {
                    FaceShape::Quad => (si as u32, f.a + 1, f.b + 1),
                    FaceShape::TriangleOnA => (si as u32, f.a + 1, f.b),
                    FaceShape::TriangleOnB => (si as u32, f.a, f.b + 1),
                }))
        })
    }
}

/// Builds the stitch mesh between every pair of neighbouring wale curves.
pub fn build_stitch_mesh(
    curves: &[WaleCurve],
    params: &StitchParams,
    progress: &dyn Progress,
) -> Result<StitchMeshBuild, StitchError> {
    strip::build(curves, params, progress)
}

/// Wale curves and stitch mesh in one call.
pub fn stitch_mesh(
    mesh: &crate::mesh::TriMesh,
    distance: &[f64],
    params: &StitchParams,
    progress: &dyn Progress,
) -> Result<StitchMeshBuild, StitchError> {
    let curves = wale_curves(
        mesh,
        distance,
        params.stitch_width_mm,
        params.stitch_height_mm,
    )?;
    build_stitch_mesh(&curves, params, progress)
}
