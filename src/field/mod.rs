//! Geodesic distance field F on the garment mesh and the per-triangle course/wale frames.
//!
//! - [`compute_distance`]: the field from a [`FieldSource`] (signed for a plane source).
//! - [`frames::triangle_frames`]: course (∇F) / wale (n × ∇F) directions per triangle.

pub mod error;
pub mod fan;
pub mod frames;
pub mod geodesic;
pub mod isocurves;
pub mod prepare;
pub mod source;

pub use error::FieldError;
pub use frames::{triangle_frames, Frame};
pub use prepare::{prepare_deformed_field, prepare_field, CutReport, DeformedField, PreparedField};
pub use source::{FieldSource, ResolvedSource};

use crate::mesh::{Adjacency, TriMesh};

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
    distance_from(mesh, &adjacency, resolved, source.is_signed())
}

/// Geodesic distance from an already resolved source (used again after cuts).
pub fn distance_from(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    source: ResolvedSource,
    signed: bool,
) -> Result<DistanceField, FieldError> {
    let fans = fan::Fans::new(mesh, adjacency)?;
    let mut distance = geodesic::propagate(mesh, adjacency, &fans, &source);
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
    })
}
