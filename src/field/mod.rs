//! Geodesic distance field F on the garment mesh and the per-triangle course/wale frames.
//!
//! - [`compute_distance`]: the field from a [`FieldSource`] (signed for a plane source).
//! - [`frames::triangle_frames`]: course (∇F) / wale (n × ∇F) directions per triangle.

pub mod check;
pub mod error;
pub mod fan;
pub mod frames;
pub mod geodesic;
pub mod isocurves;
pub mod layout;
pub mod prepare;
pub mod source;
pub mod wave;

pub use check::{straight_line_check, StraightLineCheck};
pub use error::FieldError;
pub use frames::{triangle_frames, Frame};
pub use prepare::{
    prepare_deformed_field, prepare_field, CutReport, DeformedField, FieldReport, PreparedField,
};
pub use source::{FieldSource, ResolvedSource};

use crate::mesh::{Adjacency, TriMesh};
use crate::progress::{NoProgress, Progress};

/// A geodesic distance field: one value per vertex, in millimetres.
#[derive(Debug, Clone, PartialEq)]
pub struct DistanceField {
    /// Distance per vertex; negative on the back side of a plane source. Vertices used by no
    /// face get 0.
    pub distance: Vec<f64>,
    /// Whether the field is signed (plane source).
    pub signed: bool,
    /// The source as resolved on this mesh.
    pub source: ResolvedSource,
    /// How the propagation went (windows, pseudo-sources, repairs).
    pub stats: FieldStats,
}

/// Figures of one field computation, for reports and benchmarks.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct FieldStats {
    /// Windows created by the exact propagation.
    pub windows: u64,
    /// Vertices that emitted waves as pseudo-sources (saddle and boundary vertices the shortest
    /// paths bend round, and the source vertices).
    pub pseudo_sources: u64,
    /// Windows merged into queued ones (each lengthens distances by at most
    /// [`geodesic::MERGE_TOLERANCE`] of an edge length, never below a real path).
    pub merges: u64,
    /// Vertices the final edge check shortened (a path along edges was shorter than the one
    /// found through windows: merges can leave such small excesses), and by how much at most.
    pub repaired: usize,
    pub repair_max_mm: f64,
    /// Whether the window limit cut the propagation short.
    pub limit_reached: bool,
}

impl DistanceField {
    /// The largest |F|.
    pub fn max_abs(&self) -> f64 {
        self.distance.iter().fold(0.0, |m, d| m.max(d.abs()))
    }
}

/// Geodesic distance from `source` to every vertex of `mesh`.
pub fn compute_distance(mesh: &TriMesh, source: &FieldSource) -> Result<DistanceField, FieldError> {
    let adjacency = Adjacency::new(mesh)?;
    let resolved = source.resolve(mesh, &adjacency)?;
    distance_from(mesh, &adjacency, resolved, source.is_signed(), &NoProgress)
}

/// Geodesic distance from an already resolved source (used again after cuts).
pub fn distance_from(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    source: ResolvedSource,
    signed: bool,
    progress: &dyn Progress,
) -> Result<DistanceField, FieldError> {
    let fans = fan::Fans::new(mesh, adjacency)?;
    let layouts = layout::Layouts::new(mesh, adjacency);
    let propagation = geodesic::propagate(mesh, adjacency, &fans, &layouts, &source, progress);
    let stats = FieldStats {
        windows: propagation.windows,
        pseudo_sources: propagation.pseudo_sources,
        merges: propagation.merges,
        repaired: propagation.repaired,
        repair_max_mm: propagation.repair_max_mm,
        limit_reached: propagation.limit_reached,
    };
    let mut distance = propagation.distance;
    let mut unreachable = (0usize, u32::MAX);
    for (v, d) in distance.iter_mut().enumerate() {
        if d.is_infinite() {
            if adjacency.vertex_faces(v as u32).is_empty() {
                *d = 0.0;
            } else {
                if unreachable.0 == 0 {
                    unreachable.1 = v as u32;
                }
                unreachable.0 += 1;
            }
        }
    }
    if unreachable.0 > 0 {
        return Err(FieldError::Unreachable {
            count: unreachable.0,
            first: unreachable.1,
        });
    }
    if signed {
        for (d, p) in distance.iter_mut().zip(&mesh.positions) {
            if source.side(p) < 0.0 {
                *d = -*d;
            }
        }
    }
    Ok(DistanceField {
        distance,
        signed,
        source,
        stats,
    })
}
