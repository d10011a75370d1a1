//! Triangle meshes: the garment surface every stage works on.
//!
//! Units are millimetres throughout. Indices are `u32` (a garment never has 4 billion vertices)
//! to halve the memory of index buffers.

use nalgebra::Vector3;

pub mod cut;
pub mod error;
pub mod obj;
pub mod path;
pub mod ply;
pub mod seam;
pub mod shapes;
pub mod topology;

pub use cut::{cut_across, cut_along_path, CutMesh};
pub use error::MeshError;
pub use obj::{format_obj, parse_obj};
pub use ply::{format_ply, format_ply_with_distance};
pub use shapes::Shape;
pub use topology::{check_topology, Adjacency, TopologyReport, NO_FACE};

/// A triangle mesh with optional face groups (OBJ `g`/`o` names, used by material regions).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriMesh {
    /// Vertex positions in millimetres.
    pub positions: Vec<Vector3<f64>>,
    /// Triangles as vertex indices, counter-clockwise seen from the outside (normal side).
    pub triangles: Vec<[u32; 3]>,
    /// For each triangle, an index into `group_names` (empty when the mesh has no groups).
    pub face_groups: Vec<u32>,
    /// Group names in order of first appearance.
    pub group_names: Vec<String>,
}

impl TriMesh {
    /// A mesh without face groups.
    pub fn new(positions: Vec<Vector3<f64>>, triangles: Vec<[u32; 3]>) -> Self {
        TriMesh {
            positions,
            triangles,
            face_groups: Vec::new(),
            group_names: Vec::new(),
        }
    }

    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// The three corner positions of triangle `t`.
    pub fn corners(&self, t: usize) -> [Vector3<f64>; 3] {
        let [a, b, c] = self.triangles[t];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }

    /// Area of triangle `t` in mm².
    pub fn triangle_area(&self, t: usize) -> f64 {
        let [a, b, c] = self.corners(t);
        0.5 * (b - a).cross(&(c - a)).norm()
    }

    /// Total surface area in mm².
    pub fn area(&self) -> f64 {
        (0..self.triangles.len())
            .map(|t| self.triangle_area(t))
            .sum()
    }
}
