//! Intrinsic angles around each vertex ("fan angles"), used to carry a virtual source's
//! direction from one triangle of a vertex's fan to another without leaving the surface.
//!
//! Around vertex v the corners of its faces are laid out counter-clockwise one after the other:
//! the corner of face f at v spans the fan angles `[start, start + angle]`, from the spoke
//! v → next corner of f to the spoke v → previous corner of f. Angles of an interior vertex run
//! modulo its total angle (2π minus its angle defect); a boundary vertex's fan starts at a
//! boundary edge and does not wrap.

use crate::mesh::{Adjacency, MeshError, TriMesh};

/// One corner of a face in its vertex's fan.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Corner {
    /// The fan angle where the corner starts.
    pub start: f64,
    /// The corner's interior angle.
    pub angle: f64,
}

/// One vertex's fan.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VertexFan {
    /// The sum of the vertex's corner angles.
    pub total: f64,
    /// Whether the vertex is on the boundary (its fan does not wrap).
    pub boundary: bool,
}

/// Fan angles of every corner of a mesh (stored per face and per vertex, each record together
/// so that the propagation touches one cache line per lookup).
#[derive(Debug, Clone)]
pub struct Fans {
    /// For face f, its corners in local order.
    pub corners: Vec<[Corner; 3]>,
    /// Per vertex.
    pub vertices: Vec<VertexFan>,
}

/// The interior angle at `p` of the triangle `p, q, r`.
pub fn corner_angle(
    p: &nalgebra::Vector3<f64>,
    q: &nalgebra::Vector3<f64>,
    r: &nalgebra::Vector3<f64>,
) -> f64 {
    let (u, w) = (q - p, r - p);
    u.cross(&w).norm().atan2(u.dot(&w))
}

impl Fans {
    /// Lays out every vertex's fan. Fails on a vertex whose faces do not form one fan.
    pub fn new(mesh: &TriMesh, adjacency: &Adjacency) -> Result<Fans, MeshError> {
        let nf = mesh.triangle_count();
        let mut corners_of = vec![[Corner::default(); 3]; nf];
        for (f, tri) in mesh.triangles.iter().enumerate() {
            for k in 0..3 {
                corners_of[f][k].angle = corner_angle(
                    &mesh.positions[tri[k] as usize],
                    &mesh.positions[tri[(k + 1) % 3] as usize],
                    &mesh.positions[tri[(k + 2) % 3] as usize],
                );
            }
        }
        let n = mesh.vertex_count();
        let mut vertices = vec![VertexFan::default(); n];
        // Corners of the current vertex: (face, local index, spoke from, spoke to).
        let mut corners: Vec<(u32, usize, u32, u32)> = Vec::new();
        for v in 0..n as u32 {
            corners.clear();
            for &f in adjacency.vertex_faces(v) {
                let tri = mesh.triangles[f as usize];
                // The face contains v (it is in v's face list), so the position exists.
                let k = tri.iter().position(|&x| x == v).unwrap_or(0);
                corners.push((f, k, tri[(k + 1) % 3], tri[(k + 2) % 3]));
            }
            if corners.is_empty() {
                continue;
            }
            // A boundary fan starts at the corner whose first spoke ends no other corner.
            let first = corners
                .iter()
                .position(|c| !corners.iter().any(|d| d.3 == c.2));
            vertices[v as usize].boundary = first.is_some();
            let mut current = first.unwrap_or(0);
            let mut placed = 0usize;
            let mut accumulated = 0.0;
            loop {
                let (f, k, _, to) = corners[current];
                let corner = &mut corners_of[f as usize][k];
                corner.start = accumulated;
                accumulated += corner.angle;
                placed += 1;
                match corners.iter().position(|c| c.2 == to) {
                    Some(next) if next != first.unwrap_or(0) && placed < corners.len() => {
                        current = next
                    }
                    _ => break,
                }
            }
            if placed != corners.len() {
                return Err(MeshError::NonManifoldVertex { vertex: v, fans: 2 });
            }
            vertices[v as usize].total = accumulated;
        }
        Ok(Fans {
            corners: corners_of,
            vertices,
        })
    }
}
