//! Flat layouts of every face seen from each of its edges, and which face lies across each edge:
//! what window propagation unfolds the surface with (Surazhsky et al. 2005, §3.1).
//!
//! The layout of edge k of face f puts corner k at the origin, corner k + 1 at `(len, 0)` and
//! corner k + 2 at `(rx, ry)` with ry > 0. It uses only the face's own edge lengths, so the
//! layouts of two faces agree on their shared edge.

use crate::mesh::{Adjacency, TriMesh, NO_FACE};

/// One face seen from one of its edges.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EdgeLayout {
    pub len: f64,
    pub rx: f64,
    pub ry: f64,
}

/// The face across an edge: its index, the edge's local index there, and whether that face
/// runs the edge in the same direction (only on inconsistently oriented meshes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Across {
    pub face: u32,
    pub edge: usize,
    pub same_direction: bool,
}

/// Layouts and neighbours of every face.
#[derive(Debug, Clone)]
pub struct Layouts {
    pub edges: Vec<[EdgeLayout; 3]>,
    /// `(face << 3) | (same_direction << 2) | local edge`, or `NO_FACE` on a boundary edge.
    across: Vec<[u32; 3]>,
}

impl Layouts {
    pub fn new(mesh: &TriMesh, adjacency: &Adjacency) -> Layouts {
        let edges = mesh
            .triangles
            .iter()
            .map(|tri| {
                std::array::from_fn(|k| {
                    let p0 = mesh.positions[tri[k] as usize];
                    let e = mesh.positions[tri[(k + 1) % 3] as usize] - p0;
                    let r = mesh.positions[tri[(k + 2) % 3] as usize] - p0;
                    let len = e.norm();
                    if len > 0.0 {
                        EdgeLayout {
                            len,
                            rx: r.dot(&e) / len,
                            ry: r.cross(&e).norm() / len,
                        }
                    } else {
                        EdgeLayout::default()
                    }
                })
            })
            .collect();
        let across = adjacency
            .face_edges
            .iter()
            .enumerate()
            .map(|(f, face_edges)| {
                std::array::from_fn(|k| {
                    let e = face_edges[k] as usize;
                    let [f0, f1] = adjacency.edge_faces[e];
                    let other = if f0 as usize == f { f1 } else { f0 };
                    if other == NO_FACE {
                        return NO_FACE;
                    }
                    let local = adjacency.face_edges[other as usize]
                        .iter()
                        .position(|&x| x as usize == e)
                        .unwrap_or(0);
                    let start = mesh.triangles[other as usize][local];
                    let same = start == mesh.triangles[f][k];
                    (other << 3) | (u32::from(same) << 2) | local as u32
                })
            })
            .collect();
        Layouts { edges, across }
    }

    /// The face across edge `k` of face `f`, if any.
    pub fn across(&self, f: usize, k: usize) -> Option<Across> {
        let a = self.across[f][k];
        (a != NO_FACE).then_some(Across {
            face: a >> 3,
            edge: (a & 3) as usize,
            same_direction: a & 4 != 0,
        })
    }
}
