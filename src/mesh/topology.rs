//! Adjacency (edges, edge → faces, vertex → faces/neighbours), boundary loops and the topology
//! checks a garment must pass: manifold, consistently oriented, no degenerate or duplicate
//! faces, finite coordinates, and (for knitting) a topological disk.
//!
//! Everything is built by sorting rather than hashing so that it is deterministic and fast on
//! million-triangle meshes.

use super::{MeshError, TriMesh};

/// "No face" marker in [`Adjacency::edge_faces`].
pub const NO_FACE: u32 = u32::MAX;

/// Edge and vertex adjacency of a triangle mesh whose edges each have at most two faces.
#[derive(Debug, Clone)]
pub struct Adjacency {
    /// Undirected edges as `[low, high]` vertex indices, sorted.
    pub edges: Vec<[u32; 2]>,
    /// The faces on each edge (`NO_FACE` in the second slot for a boundary edge).
    pub edge_faces: Vec<[u32; 2]>,
    /// For face `f`, the edge index of its sides `(v0,v1)`, `(v1,v2)`, `(v2,v0)`.
    pub face_edges: Vec<[u32; 3]>,
    vertex_face_offsets: Vec<u32>,
    vertex_face_list: Vec<u32>,
    vertex_edge_offsets: Vec<u32>,
    /// Per vertex, `(neighbour, edge index)` sorted by neighbour.
    vertex_edge_list: Vec<(u32, u32)>,
}

impl Adjacency {
    /// Builds the adjacency. Fails on face indices out of range and on edges with more than two
    /// faces (the data structure cannot represent them).
    pub fn new(mesh: &TriMesh) -> Result<Adjacency, MeshError> {
        let n = mesh.vertex_count();
        check_indices(mesh)?;
        // Half-edges bucketed by their low vertex (a counting sort), each bucket then sorted by
        // (high vertex, half-edge id): equal neighbours sit together, which groups the (up to
        // two) faces of each edge, and edges come out sorted by (low, high).
        let mut bucket_offsets = vec![0u32; n + 1];
        for tri in &mesh.triangles {
            for k in 0..3 {
                let low = tri[k].min(tri[(k + 1) % 3]);
                bucket_offsets[low as usize + 1] += 1;
            }
        }
        for v in 0..n {
            bucket_offsets[v + 1] += bucket_offsets[v];
        }
        let mut fill = bucket_offsets.clone();
        // (high << 32) | half-edge id, where half-edge id = 3·face + side.
        let mut buckets = vec![0u64; mesh.triangles.len() * 3];
        for (f, tri) in mesh.triangles.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                let slot = &mut fill[a.min(b) as usize];
                buckets[*slot as usize] = (u64::from(a.max(b)) << 32) | (3 * f + k) as u64;
                *slot += 1;
            }
        }

        let mut edges = Vec::with_capacity(buckets.len() / 2 + 1);
        let mut edge_faces = Vec::with_capacity(buckets.len() / 2 + 1);
        let mut face_edges = vec![[0u32; 3]; mesh.triangles.len()];
        for low in 0..n {
            let bucket =
                &mut buckets[bucket_offsets[low] as usize..bucket_offsets[low + 1] as usize];
            bucket.sort_unstable();
            let mut i = 0;
            while i < bucket.len() {
                let high = (bucket[i] >> 32) as u32;
                let mut j = i;
                while j < bucket.len() && (bucket[j] >> 32) as u32 == high {
                    j += 1;
                }
                let half_edge = |h: u64| ((h & 0xffff_ffff) / 3, (h & 0xffff_ffff) % 3);
                if j - i > 2 {
                    return Err(MeshError::NonManifoldEdge {
                        a: low as u32,
                        b: high,
                        faces: j - i,
                        first_faces: bucket[i..j.min(i + 4)]
                            .iter()
                            .map(|&h| half_edge(h).0 as usize)
                            .collect(),
                    });
                }
                let e = edges.len() as u32;
                edges.push([low as u32, high]);
                let second = if j - i == 2 {
                    half_edge(bucket[i + 1]).0 as u32
                } else {
                    NO_FACE
                };
                edge_faces.push([half_edge(bucket[i]).0 as u32, second]);
                for &h in &bucket[i..j] {
                    let (f, k) = half_edge(h);
                    face_edges[f as usize][k as usize] = e;
                }
                i = j;
            }
        }

        // Vertex → faces (CSR).
        let mut vertex_face_offsets = vec![0u32; n + 1];
        for tri in &mesh.triangles {
            for &v in tri {
                vertex_face_offsets[v as usize + 1] += 1;
            }
        }
        for v in 0..n {
            vertex_face_offsets[v + 1] += vertex_face_offsets[v];
        }
        let mut fill = vertex_face_offsets.clone();
        let mut vertex_face_list = vec![0u32; mesh.triangles.len() * 3];
        for (f, tri) in mesh.triangles.iter().enumerate() {
            for &v in tri {
                vertex_face_list[fill[v as usize] as usize] = f as u32;
                fill[v as usize] += 1;
            }
        }

        // Vertex → (neighbour, edge) (CSR). Edges are sorted by (low, high), so each vertex v
        // first receives its lower neighbours (from edges (a, v), a < v, in increasing a) and
        // then its higher ones (from edges (v, b) in increasing b): the lists come out sorted.
        let mut vertex_edge_offsets = vec![0u32; n + 1];
        for &[a, b] in &edges {
            vertex_edge_offsets[a as usize + 1] += 1;
            vertex_edge_offsets[b as usize + 1] += 1;
        }
        for v in 0..n {
            vertex_edge_offsets[v + 1] += vertex_edge_offsets[v];
        }
        let mut fill = vertex_edge_offsets.clone();
        let mut vertex_edge_list = vec![(0u32, 0u32); edges.len() * 2];
        for (e, &[a, b]) in edges.iter().enumerate() {
            vertex_edge_list[fill[a as usize] as usize] = (b, e as u32);
            fill[a as usize] += 1;
            vertex_edge_list[fill[b as usize] as usize] = (a, e as u32);
            fill[b as usize] += 1;
        }

        Ok(Adjacency {
            edges,
            edge_faces,
            face_edges,
            vertex_face_offsets,
            vertex_face_list,
            vertex_edge_offsets,
            vertex_edge_list,
        })
    }

    /// The faces around vertex `v` (in increasing face order).
    pub fn vertex_faces(&self, v: u32) -> &[u32] {
        let v = v as usize;
        &self.vertex_face_list
            [self.vertex_face_offsets[v] as usize..self.vertex_face_offsets[v + 1] as usize]
    }

    /// `(neighbour, edge index)` of vertex `v`, sorted by neighbour.
    pub fn vertex_edges(&self, v: u32) -> &[(u32, u32)] {
        let v = v as usize;
        &self.vertex_edge_list
            [self.vertex_edge_offsets[v] as usize..self.vertex_edge_offsets[v + 1] as usize]
    }

    /// The neighbours of vertex `v`, sorted.
    pub fn neighbours(&self, v: u32) -> impl Iterator<Item = u32> + '_ {
        self.vertex_edges(v).iter().map(|&(n, _)| n)
    }

    /// The index of edge `a`–`b`, if it exists.
    pub fn edge_index(&self, a: u32, b: u32) -> Option<u32> {
        let list = self.vertex_edges(a);
        list.binary_search_by_key(&b, |&(n, _)| n)
            .ok()
            .map(|i| list[i].1)
    }

    pub fn is_boundary_edge(&self, e: u32) -> bool {
        self.edge_faces[e as usize][1] == NO_FACE
    }

    /// Whether vertex `v` lies on a boundary edge.
    pub fn is_boundary_vertex(&self, v: u32) -> bool {
        self.vertex_edges(v)
            .iter()
            .any(|&(_, e)| self.is_boundary_edge(e))
    }

    /// Per vertex, whether it lies on the boundary.
    pub fn boundary_vertices(&self, vertex_count: usize) -> Vec<bool> {
        let mut on = vec![false; vertex_count];
        for (e, &[a, b]) in self.edges.iter().enumerate() {
            if self.is_boundary_edge(e as u32) {
                on[a as usize] = true;
                on[b as usize] = true;
            }
        }
        on
    }

    /// The boundary loops, each a vertex cycle in the direction of its faces' orientation
    /// (first vertex not repeated). Loops start at their smallest vertex and are listed by it,
    /// so the result is deterministic. Assumes manifold vertices (see [`check_topology`]).
    pub fn boundary_loops(&self, mesh: &TriMesh) -> Vec<Vec<u32>> {
        // next[a] = b for each boundary half-edge a → b (as oriented in its face).
        let mut next = vec![u32::MAX; mesh.vertex_count()];
        for (e, faces) in self.edge_faces.iter().enumerate() {
            if faces[1] != NO_FACE {
                continue;
            }
            let [lo, hi] = self.edges[e];
            let tri = mesh.triangles[faces[0] as usize];
            let forward = (0..3).any(|k| tri[k] == lo && tri[(k + 1) % 3] == hi);
            let (a, b) = if forward { (lo, hi) } else { (hi, lo) };
            next[a as usize] = b;
        }
        let mut seen = vec![false; mesh.vertex_count()];
        let mut loops = Vec::new();
        for start in 0..mesh.vertex_count() {
            if next[start] == u32::MAX || seen[start] {
                continue;
            }
            let mut cycle = Vec::new();
            let mut v = start;
            while !seen[v] && next[v] != u32::MAX {
                seen[v] = true;
                cycle.push(v as u32);
                v = next[v] as usize;
            }
            loops.push(cycle);
        }
        loops
    }
}

/// Summary of a mesh's topology.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct TopologyReport {
    /// Vertices used by at least one face.
    pub vertices: usize,
    pub edges: usize,
    pub faces: usize,
    pub components: usize,
    pub boundary_loops: usize,
    /// V − E + F.
    pub euler_characteristic: i64,
    /// Genus of the surface (summed over components).
    pub genus: i64,
}

impl TopologyReport {
    /// One connected piece with one boundary loop and genus 0: what a knitting pattern needs.
    pub fn is_disk(&self) -> bool {
        self.components == 1 && self.boundary_loops == 1 && self.genus == 0
    }
}

/// Runs every check and reports the topology. The first problem found is returned as an error:
/// non-finite coordinates, indices out of range, degenerate faces, duplicate faces, edges with
/// more than two faces, inconsistent orientation, non-manifold vertices. Being a disk is not
/// required here (see [`TopologyReport::is_disk`]) since a cut may still make it one.
pub fn check_topology(mesh: &TriMesh) -> Result<TopologyReport, MeshError> {
    if let Some(vertex) = mesh
        .positions
        .iter()
        .position(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
    {
        return Err(MeshError::NonFiniteVertex { vertex });
    }
    check_indices(mesh)?;
    check_faces(mesh)?;
    let adjacency = Adjacency::new(mesh)?;
    check_orientation(mesh, &adjacency)?;
    check_vertex_fans(mesh, &adjacency)?;

    let mut used = vec![false; mesh.vertex_count()];
    for tri in &mesh.triangles {
        for &v in tri {
            used[v as usize] = true;
        }
    }
    let vertices = used.iter().filter(|&&u| u).count();
    let components = count_components(mesh, &adjacency);
    let boundary_loops = adjacency.boundary_loops(mesh).len();
    let euler = vertices as i64 - adjacency.edges.len() as i64 + mesh.triangles.len() as i64;
    // χ = Σ (2 − 2gᵢ − bᵢ) over components.
    let genus = (2 * components as i64 - boundary_loops as i64 - euler) / 2;
    Ok(TopologyReport {
        vertices,
        edges: adjacency.edges.len(),
        faces: mesh.triangles.len(),
        components,
        boundary_loops,
        euler_characteristic: euler,
        genus,
    })
}

/// Every face index must name an existing vertex.
fn check_indices(mesh: &TriMesh) -> Result<(), MeshError> {
    let n = mesh.vertex_count();
    for (face, tri) in mesh.triangles.iter().enumerate() {
        if let Some(&index) = tri.iter().find(|&&v| v as usize >= n) {
            return Err(MeshError::FaceIndexOutOfRange {
                face,
                index,
                vertex_count: n,
            });
        }
    }
    Ok(())
}

/// Degenerate (repeated vertex, zero area) and duplicate faces.
fn check_faces(mesh: &TriMesh) -> Result<(), MeshError> {
    for (face, tri) in mesh.triangles.iter().enumerate() {
        let [a, b, c] = *tri;
        if a == b || b == c || a == c {
            return Err(MeshError::DegenerateFace { face });
        }
        let [p, q, r] = mesh.corners(face);
        let cross = (q - p).cross(&(r - p)).norm();
        let scale = (q - p).norm_squared().max((r - p).norm_squared());
        // Relative test: an area below 1e-12 of the longest edge squared is numerically zero.
        if cross.is_nan() || cross <= 1e-12 * scale {
            return Err(MeshError::DegenerateFace { face });
        }
    }
    let mut keyed: Vec<([u32; 3], usize)> = mesh
        .triangles
        .iter()
        .enumerate()
        .map(|(f, tri)| {
            let mut key = *tri;
            key.sort_unstable();
            (key, f)
        })
        .collect();
    keyed.sort_unstable();
    for pair in keyed.windows(2) {
        if pair[0].0 == pair[1].0 {
            return Err(MeshError::DuplicateFace {
                face: pair[1].1,
                first: pair[0].1,
            });
        }
    }
    Ok(())
}

/// Every interior edge must be traversed in opposite directions by its two faces.
fn check_orientation(mesh: &TriMesh, adjacency: &Adjacency) -> Result<(), MeshError> {
    for (e, &[f, g]) in adjacency.edge_faces.iter().enumerate() {
        if g == NO_FACE {
            continue;
        }
        let [lo, hi] = adjacency.edges[e];
        let forward = |face: u32| {
            let tri = mesh.triangles[face as usize];
            (0..3).any(|k| tri[k] == lo && tri[(k + 1) % 3] == hi)
        };
        if forward(f) == forward(g) {
            return Err(MeshError::InconsistentOrientation {
                face: f as usize,
                other: g as usize,
                a: lo,
                b: hi,
            });
        }
    }
    Ok(())
}

/// The faces around each vertex must form a single fan (one cycle or one open chain).
fn check_vertex_fans(mesh: &TriMesh, adjacency: &Adjacency) -> Result<(), MeshError> {
    for v in 0..mesh.vertex_count() as u32 {
        let faces = adjacency.vertex_faces(v);
        if faces.is_empty() {
            continue;
        }
        // Union the faces that share an edge through v; more than one group = several fans.
        let mut parent: Vec<usize> = (0..faces.len()).collect();
        fn root(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                parent[i] = parent[parent[i]];
                i = parent[i];
            }
            i
        }
        for &(_, e) in adjacency.vertex_edges(v) {
            let [f, g] = adjacency.edge_faces[e as usize];
            if g == NO_FACE {
                continue;
            }
            // Both faces contain v (the edge does), so both are in `faces` (sorted).
            let (Ok(i), Ok(j)) = (faces.binary_search(&f), faces.binary_search(&g)) else {
                continue;
            };
            let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
            parent[ri] = rj;
        }
        let fans = (0..faces.len())
            .filter(|&i| root(&mut parent, i) == i)
            .count();
        if fans > 1 {
            return Err(MeshError::NonManifoldVertex { vertex: v, fans });
        }
    }
    Ok(())
}

/// Connected components of the faces (through shared edges).
fn count_components(mesh: &TriMesh, adjacency: &Adjacency) -> usize {
    let mut component = vec![u32::MAX; mesh.triangles.len()];
    let mut count = 0;
    let mut stack = Vec::new();
    for start in 0..mesh.triangles.len() {
        if component[start] != u32::MAX {
            continue;
        }
        component[start] = count as u32;
        stack.push(start as u32);
        while let Some(f) = stack.pop() {
            for &e in &adjacency.face_edges[f as usize] {
                for g in adjacency.edge_faces[e as usize] {
                    if g != NO_FACE && component[g as usize] == u32::MAX {
                        component[g as usize] = count as u32;
                        stack.push(g);
                    }
                }
            }
        }
        count += 1;
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::{Hemisphere, Shape, Sheet, Sleeve, TriplePeak};
    use nalgebra::Vector3;

    fn square() -> TriMesh {
        TriMesh::new(
            vec![
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(1.0, 0.0, 0.0),
                Vector3::new(1.0, 1.0, 0.0),
                Vector3::new(0.0, 1.0, 0.0),
            ],
            vec![[0, 1, 2], [0, 2, 3]],
        )
    }

    #[test]
    fn every_shape_is_a_disk() {
        for shape in [
            Shape::Hemisphere(Hemisphere::default()),
            Shape::TriplePeak(TriplePeak::default()),
            Shape::Sleeve(Sleeve::default()),
            Shape::Sheet(Sheet::default()),
        ] {
            let mesh = shape.build().expect("valid defaults");
            let report = check_topology(&mesh).expect("clean mesh");
            assert!(report.is_disk(), "{}: {report:?}", shape.name());
            assert_eq!(report.euler_characteristic, 1, "{}", shape.name());
        }
    }

    #[test]
    fn adjacency_of_a_square() {
        let mesh = square();
        let adj = Adjacency::new(&mesh).expect("manifold");
        assert_eq!(adj.edges.len(), 5);
        let diagonal = adj.edge_index(2, 0).expect("diagonal exists");
        assert_eq!(adj.edge_faces[diagonal as usize], [0, 1]);
        assert!(adj.edge_index(1, 3).is_none());
        assert_eq!(adj.neighbours(0).collect::<Vec<_>>(), vec![1, 2, 3]);
        assert_eq!(adj.vertex_faces(2), &[0, 1]);
        assert_eq!(adj.boundary_loops(&mesh), vec![vec![0, 1, 2, 3]]);
        assert!(adj.is_boundary_vertex(0));
    }

    #[test]
    fn neighbour_lists_are_sorted_and_consistent() {
        let mesh = Hemisphere::default().build().expect("valid");
        let adj = Adjacency::new(&mesh).expect("manifold");
        for v in 0..mesh.vertex_count() as u32 {
            let list = adj.vertex_edges(v);
            assert!(list.windows(2).all(|w| w[0].0 < w[1].0), "vertex {v}");
            for &(w, e) in list {
                let [lo, hi] = adj.edges[e as usize];
                assert_eq!((lo, hi), (v.min(w), v.max(w)));
                assert_eq!(adj.edge_index(w, v), Some(e));
            }
        }
        for (f, edges) in adj.face_edges.iter().enumerate() {
            for &e in edges {
                assert!(adj.edge_faces[e as usize].contains(&(f as u32)));
            }
        }
    }

    #[test]
    fn detects_each_problem() {
        let mut m = square();
        m.positions[1].y = f64::NAN;
        assert!(matches!(
            check_topology(&m),
            Err(MeshError::NonFiniteVertex { vertex: 1 })
        ));

        let mut m = square();
        m.triangles[1] = [0, 2, 2];
        assert!(matches!(
            check_topology(&m),
            Err(MeshError::DegenerateFace { face: 1 })
        ));

        let mut m = square();
        m.positions[2] = Vector3::new(0.5, 0.0, 0.0); // face 0 collinear
        assert!(matches!(
            check_topology(&m),
            Err(MeshError::DegenerateFace { face: 0 })
        ));

        let mut m = square();
        m.triangles.push([2, 0, 1]);
        assert!(matches!(
            check_topology(&m),
            Err(MeshError::DuplicateFace { face: 2, first: 0 })
        ));

        let mut m = square();
        m.triangles[1] = [0, 3, 2];
        assert!(matches!(
            check_topology(&m),
            Err(MeshError::InconsistentOrientation { .. })
        ));

        let mut m = square();
        m.positions.push(Vector3::new(0.5, 0.5, 1.0));
        m.positions.push(Vector3::new(0.5, 0.5, -1.0));
        m.triangles.push([0, 2, 4]);
        m.triangles.push([2, 0, 5]);
        assert!(matches!(
            check_topology(&m),
            Err(MeshError::NonManifoldEdge { faces: 4, .. })
        ));

        let mut m = square();
        m.triangles[1] = [0, 5, 4];
        m.positions.push(Vector3::new(-1.0, 0.0, 0.0));
        m.positions.push(Vector3::new(0.0, -1.0, 0.0));
        assert!(matches!(
            check_topology(&m),
            Err(MeshError::NonManifoldVertex { vertex: 0, fans: 2 })
        ));

        let mut m = square();
        m.triangles[0] = [0, 1, 7];
        assert!(matches!(
            check_topology(&m),
            Err(MeshError::FaceIndexOutOfRange { index: 7, .. })
        ));
    }

    #[test]
    fn closed_and_annular_surfaces() {
        // A closed sleeve (seam welded) is an annulus: two boundary loops, genus 0.
        let mut tube = Sleeve::default().build().expect("valid");
        let nu = tube
            .positions
            .iter()
            .skip(1)
            .position(|p| (p - tube.positions[0]).norm() < 1e-9)
            .expect("seam duplicate exists")
            + 1;
        for tri in &mut tube.triangles {
            for v in tri.iter_mut() {
                if (*v as usize + 1) % (nu + 1) == 0 {
                    *v -= nu as u32;
                }
            }
        }
        let report = check_topology(&tube).expect("still manifold");
        assert_eq!(report.boundary_loops, 2);
        assert_eq!(report.genus, 0);
        assert!(!report.is_disk());
    }
}
