//! Cutting a mesh open along a vertex path, so that the path becomes boundary.
//!
//! Used to remove closed isocurves (paper §4.1): a path from an interior vertex to the boundary
//! is slit open by giving the faces on its left side their own copies of the path's vertices.
//! The first vertex (the slit's tip) stays one vertex; the last (on the boundary) is split too,
//! otherwise two fans would touch there.
//!
//! Also used to open a tube (a sleeve, a legging) along a seam that joins two boundary loops
//! ([`cut_across`]); there both ends are split.

use super::{Adjacency, MeshError, TriMesh, NO_FACE};

/// A mesh produced by cutting, with where each of its vertices came from.
#[derive(Debug, Clone, PartialEq)]
pub struct CutMesh {
    pub mesh: TriMesh,
    /// For each vertex of `mesh`, the vertex of the input it was copied from (identity for the
    /// input's own vertices, which keep their indices; copies are appended).
    pub origin: Vec<u32>,
}

/// Cuts `mesh` along `path` (vertex indices joined by edges): the first vertex must be
/// interior, the last on the boundary, those between interior, and no vertex may repeat.
pub fn cut_along_path(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    path: &[u32],
) -> Result<CutMesh, MeshError> {
    let invalid = |reason: String| Err(MeshError::InvalidCutPath { reason });
    if path.len() < 2 {
        return invalid(format!(
            "the path has {} vertices, at least 2 needed",
            path.len()
        ));
    }
    let n = mesh.vertex_count();
    let mut on_path = vec![false; n];
    for (i, &v) in path.iter().enumerate() {
        if v as usize >= n {
            return invalid(format!("vertex {v} does not exist"));
        }
        if on_path[v as usize] {
            return invalid(format!("vertex {v} appears twice (position {i})"));
        }
        on_path[v as usize] = true;
        let last = i + 1 == path.len();
        if adjacency.is_boundary_vertex(v) != last {
            return invalid(if last {
                format!("the last vertex {v} is not on the boundary")
            } else {
                format!("vertex {v} (position {i}) is on the boundary before the path's end")
            });
        }
    }
    split_along(mesh, adjacency, path, 1)
}

/// Cuts `mesh` along `path` from one boundary loop to another (a seam that opens a tube): the
/// first and last vertices must lie on two different boundary loops, those between must be
/// interior, and no vertex may repeat. Every path vertex is split, so the two loops and the
/// two sides of the path become one boundary loop. The copies are appended in path order.
pub fn cut_across(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    path: &[u32],
) -> Result<CutMesh, MeshError> {
    let invalid = |reason: String| Err(MeshError::InvalidSeam { reason });
    if path.len() < 2 {
        return invalid(format!(
            "the chain has {} vertices, at least 2 needed",
            path.len()
        ));
    }
    let n = mesh.vertex_count();
    let mut on_path = vec![false; n];
    for (i, &v) in path.iter().enumerate() {
        if v as usize >= n {
            return invalid(format!(
                "vertex {v} does not exist (the mesh has {n} vertices)"
            ));
        }
        if on_path[v as usize] {
            return invalid(format!("vertex {v} appears twice (position {i})"));
        }
        on_path[v as usize] = true;
        let end = i == 0 || i + 1 == path.len();
        if adjacency.is_boundary_vertex(v) != end {
            return invalid(if end {
                format!("its end vertex {v} is not on a boundary loop")
            } else {
                format!("vertex {v} (position {i}) is on a boundary loop before the chain's end")
            });
        }
    }
    let loops = adjacency.boundary_loops(mesh);
    let loop_of = |v: u32| loops.iter().position(|l| l.contains(&v));
    let (first, last) = (path[0], path[path.len() - 1]);
    if loop_of(first) == loop_of(last) {
        return invalid(format!(
            "it starts and ends on the same boundary loop (vertices {first} and {last}), so it does not join two loops"
        ));
    }
    split_along(mesh, adjacency, path, 0).map_err(|e| match e {
        MeshError::InvalidCutPath { reason } => MeshError::InvalidSeam { reason },
        other => other,
    })
}

/// Splits the vertices `path[from..]` of an already validated path: the faces on the left of
/// the path get their own copies (appended in path order).
fn split_along(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    path: &[u32],
    from: usize,
) -> Result<CutMesh, MeshError> {
    let invalid = |reason: String| Err(MeshError::InvalidCutPath { reason });
    let n = mesh.vertex_count();
    let mut path_edges = Vec::with_capacity(path.len() - 1);
    for pair in path.windows(2) {
        match adjacency.edge_index(pair[0], pair[1]) {
            Some(e) => path_edges.push(e),
            None => {
                return invalid(format!(
                    "vertices {} and {} share no edge",
                    pair[0], pair[1]
                ))
            }
        }
    }
    let path_edge_of = path_edges.clone();
    path_edges.sort_unstable();

    let mut triangles = mesh.triangles.clone();
    let mut positions = mesh.positions.clone();
    let mut origin: Vec<u32> = (0..n as u32).collect();
    let mut left = Vec::new();
    let mut stack = Vec::new();
    for i in from..path.len() {
        // The face left of the directed path edge at v (prev → v, or v → next for the first
        // vertex) holds it in counter-clockwise order.
        let (v, (a, b), e) = if i == 0 {
            (path[0], (path[0], path[1]), path_edge_of[0])
        } else {
            (path[i], (path[i - 1], path[i]), path_edge_of[i - 1])
        };
        let Some(start) = adjacency.edge_faces[e as usize]
            .into_iter()
            .filter(|&f| f != NO_FACE)
            .find(|&f| {
                let t = mesh.triangles[f as usize];
                (0..3).any(|k| t[k] == a && t[(k + 1) % 3] == b)
            })
        else {
            return invalid(format!("edge {a}-{b} has no face on its left side"));
        };
        // Flood v's fan from that face without crossing a path edge: the left side.
        left.clear();
        left.push(start);
        stack.clear();
        stack.push(start);
        while let Some(f) = stack.pop() {
            for &fe in &adjacency.face_edges[f as usize] {
                let [a, b] = adjacency.edges[fe as usize];
                if (a != v && b != v) || path_edges.binary_search(&fe).is_ok() {
                    continue;
                }
                for g in adjacency.edge_faces[fe as usize] {
                    if g != NO_FACE && !left.contains(&g) {
                        left.push(g);
                        stack.push(g);
                    }
                }
            }
        }
        let copy = positions.len() as u32;
        positions.push(mesh.positions[v as usize]);
        origin.push(v);
        for &f in &left {
            for corner in triangles[f as usize].iter_mut() {
                if *corner == v {
                    *corner = copy;
                }
            }
        }
    }
    Ok(CutMesh {
        mesh: TriMesh {
            positions,
            triangles,
            face_groups: mesh.face_groups.clone(),
            group_names: mesh.group_names.clone(),
        },
        origin,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::check_topology;
    use crate::mesh::shapes::{Hemisphere, Sheet};

    #[test]
    fn cutting_a_hemisphere_from_the_pole_keeps_a_disk() {
        let mesh = Hemisphere::default().build().expect("valid");
        let adj = Adjacency::new(&mesh).expect("manifold");
        // Walk down from the pole (vertex 0) greedily to the equator.
        let mut path = vec![0u32];
        while !adj.is_boundary_vertex(*path.last().expect("non-empty")) {
            let v = *path.last().expect("non-empty");
            let next = adj
                .neighbours(v)
                .min_by(|&a, &b| {
                    mesh.positions[a as usize]
                        .z
                        .total_cmp(&mesh.positions[b as usize].z)
                })
                .expect("has neighbours");
            path.push(next);
        }
        let cut = cut_along_path(&mesh, &adj, &path).expect("valid path");
        assert_eq!(
            cut.mesh.vertex_count(),
            mesh.vertex_count() + path.len() - 1
        );
        let report = check_topology(&cut.mesh).expect("still clean");
        assert!(report.is_disk(), "{report:?}");
        let adj2 = Adjacency::new(&cut.mesh).expect("manifold");
        // Every path vertex is now on the boundary, and so are its copies.
        for v in path
            .iter()
            .copied()
            .chain(mesh.vertex_count() as u32..cut.mesh.vertex_count() as u32)
        {
            assert!(adj2.is_boundary_vertex(v), "vertex {v}");
        }
        assert_eq!(cut.origin[mesh.vertex_count()], path[1]);
        assert!((cut.mesh.area() - mesh.area()).abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_paths() {
        let mesh = Sheet {
            width_mm: 10.0,
            height_mm: 10.0,
            edge_mm: 1.0,
        }
        .build()
        .expect("valid");
        let adj = Adjacency::new(&mesh).expect("manifold");
        let centre = 5 * 11 + 5;
        for path in [
            vec![centre],
            vec![centre, centre + 2],
            vec![centre, centre + 1],
            vec![0, 1],
            vec![centre, centre + 1, centre, 1],
        ] {
            assert!(
                matches!(
                    cut_along_path(&mesh, &adj, &path),
                    Err(MeshError::InvalidCutPath { .. })
                ),
                "accepted {path:?}"
            );
        }
        let ok: Vec<u32> = (0..=5).map(|j| (5 - j) * 11 + 5).collect();
        let cut = cut_along_path(&mesh, &adj, &ok).expect("valid path");
        assert!(check_topology(&cut.mesh).expect("clean").is_disk());
    }
}
