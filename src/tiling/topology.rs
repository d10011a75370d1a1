//! Adjacency of a stitch mesh as the tiling needs it: the edges, which stitch lies across each
//! side of each stitch, and the edges at each vertex.
//!
//! Built from the knitting map's stitches (each stitch's `vertices` is its face) and the stitch
//! mesh's vertex positions. Edges are found by sorting (no hashing), so the build is linear-ish
//! and deterministic. An edge shared by more than two stitches (non-manifold) is treated as a
//! boundary edge on every side: nothing floods across it.

use crate::knitmap::{KnittingMap, StitchMesh};

use super::TilingError;

/// "No face / no edge" in the index arrays.
pub const NONE: u32 = u32::MAX;

/// Stitch-mesh adjacency.
#[derive(Debug, Clone)]
pub struct Topology {
    /// Per stitch, the range of its sides in `side_edge` / `side_neighbour`.
    pub face_sides: Vec<u32>,
    /// For each side of each stitch (side k runs from vertex k to vertex k+1), its edge.
    pub side_edge: Vec<u32>,
    /// For each side, the stitch across it (`NONE` on a boundary or non-manifold edge).
    pub side_neighbour: Vec<u32>,
    /// Edge end points (smaller index first).
    pub edge_vertices: Vec<[u32; 2]>,
    /// The (up to) two stitches of each manifold edge; `NONE` where missing. Non-manifold edges
    /// have `[NONE, NONE]`.
    pub edge_faces: Vec<[u32; 2]>,
    /// Edge lengths in millimetres.
    pub edge_length: Vec<f64>,
    /// CSR of the edges at each vertex.
    pub vertex_edge_start: Vec<u32>,
    pub vertex_edges: Vec<u32>,
}

impl Topology {
    /// Builds the adjacency of `map`'s stitches over `mesh`'s vertices.
    pub fn build(map: &KnittingMap, mesh: &StitchMesh) -> Result<Topology, TilingError> {
        let nv = mesh.vertices.len();
        let mut face_sides = Vec::with_capacity(map.stitches.len() + 1);
        face_sides.push(0u32);
        // (edge key, side index) for every side.
        let mut keyed: Vec<(u64, u32)> = Vec::with_capacity(map.stitches.len() * 4);
        for (s, stitch) in map.stitches.iter().enumerate() {
            let vs = &stitch.vertices;
            if vs.len() < 3 {
                return Err(TilingError::DegenerateStitch {
                    stitch: s,
                    course: stitch.course,
                    wale: stitch.wale,
                    count: vs.len(),
                });
            }
            if let Some(&bad) = vs.iter().find(|&&v| v as usize >= nv) {
                return Err(TilingError::VertexOutOfRange {
                    stitch: s,
                    course: stitch.course,
                    wale: stitch.wale,
                    vertex: bad,
                    vertices: nv,
                });
            }
            let base = keyed.len() as u32;
            for k in 0..vs.len() {
                let a = vs[k];
                let b = vs[(k + 1) % vs.len()];
                let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                keyed.push((((lo as u64) << 32) | hi as u64, base + k as u32));
            }
            face_sides.push(keyed.len() as u32);
        }
        let sides = keyed.len();
        // side -> face, to fill neighbours.
        let mut side_face = vec![0u32; sides];
        for f in 0..map.stitches.len() {
            for side in face_sides[f]..face_sides[f + 1] {
                side_face[side as usize] = f as u32;
            }
        }
        keyed.sort_unstable();
        let mut side_edge = vec![NONE; sides];
        let mut side_neighbour = vec![NONE; sides];
        let mut edge_vertices = Vec::with_capacity(sides / 2 + 1);
        let mut edge_faces = Vec::with_capacity(sides / 2 + 1);
        let mut edge_length = Vec::with_capacity(sides / 2 + 1);
        let mut i = 0;
        while i < keyed.len() {
            let key = keyed[i].0;
            let mut j = i + 1;
            while j < keyed.len() && keyed[j].0 == key {
                j += 1;
            }
            let e = edge_vertices.len() as u32;
            let lo = (key >> 32) as u32;
            let hi = (key & 0xffff_ffff) as u32;
            edge_vertices.push([lo, hi]);
            edge_length.push((mesh.vertices[hi as usize] - mesh.vertices[lo as usize]).norm());
            for &(_, side) in &keyed[i..j] {
                side_edge[side as usize] = e;
            }
            match j - i {
                1 => edge_faces.push([side_face[keyed[i].1 as usize], NONE]),
                2 => {
                    let (s0, s1) = (keyed[i].1 as usize, keyed[i + 1].1 as usize);
                    let (f0, f1) = (side_face[s0], side_face[s1]);
                    if f0 == f1 {
                        // A stitch using one edge twice is folded onto itself: no neighbour.
                        edge_faces.push([f0, NONE]);
                    } else {
                        side_neighbour[s0] = f1;
                        side_neighbour[s1] = f0;
                        edge_faces.push([f0.min(f1), f0.max(f1)]);
                    }
                }
                _ => edge_faces.push([NONE, NONE]),
            }
            i = j;
        }
        // Vertex -> edges CSR.
        let mut count = vec![0u32; nv + 1];
        for [a, b] in &edge_vertices {
            count[*a as usize + 1] += 1;
            count[*b as usize + 1] += 1;
        }
        for v in 0..nv {
            count[v + 1] += count[v];
        }
        let mut fill = count.clone();
        let mut vertex_edges = vec![0u32; count[nv] as usize];
        for (e, [a, b]) in edge_vertices.iter().enumerate() {
            for v in [*a, *b] {
                vertex_edges[fill[v as usize] as usize] = e as u32;
                fill[v as usize] += 1;
            }
        }
        Ok(Topology {
            face_sides,
            side_edge,
            side_neighbour,
            edge_vertices,
            edge_faces,
            edge_length,
            vertex_edge_start: count,
            vertex_edges,
        })
    }

    /// Number of stitches (faces).
    pub fn face_count(&self) -> usize {
        self.face_sides.len() - 1
    }

    /// The side indices of stitch `f`.
    pub fn sides(&self, f: usize) -> std::ops::Range<usize> {
        self.face_sides[f] as usize..self.face_sides[f + 1] as usize
    }

    /// The edges at vertex `v`.
    pub fn edges_at(&self, v: usize) -> &[u32] {
        &self.vertex_edges
            [self.vertex_edge_start[v] as usize..self.vertex_edge_start[v + 1] as usize]
    }

    /// The end of edge `e` that is not `v`.
    pub fn other_end(&self, e: usize, v: u32) -> u32 {
        let [a, b] = self.edge_vertices[e];
        if a == v {
            b
        } else {
            a
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::knitmap::{Stitch, StitchKind, KNITTING_MAP_FORMAT};
    use nalgebra::Vector3;

    fn map_of(faces: &[&[u32]]) -> KnittingMap {
        KnittingMap {
            format: KNITTING_MAP_FORMAT.into(),
            stitch_width_mm: 1.0,
            stitch_height_mm: 1.0,
            wales: faces.len() as u32,
            courses: 1,
            stitches: faces
                .iter()
                .enumerate()
                .map(|(w, f)| Stitch {
                    course: 0,
                    wale: w as u32,
                    kind: StitchKind::Quad,
                    vertices: f.to_vec(),
                    level: 0,
                    pattern: None,
                    pattern_coord: [0, 0],
                    yarn: Default::default(),
                })
                .collect(),
            course_order: vec![],
        }
    }

    fn mesh(n: usize) -> StitchMesh {
        StitchMesh {
            vertices: (0..n)
                .map(|i| Vector3::new(i as f64, (i * i) as f64, 0.0))
                .collect(),
            faces: vec![],
        }
    }

    #[test]
    fn shared_edges_link_stitches_and_non_manifold_edges_do_not() {
        // Two quads sharing edge 1-2, and a third triangle also on edge 1-2 in the second map.
        let two = map_of(&[&[0, 1, 2, 3], &[1, 4, 5, 2]]);
        let t = Topology::build(&two, &mesh(6)).unwrap();
        assert_eq!(t.face_count(), 2);
        assert_eq!(t.edge_vertices.len(), 7);
        let across: Vec<u32> = t.sides(0).map(|s| t.side_neighbour[s]).collect();
        // Sides of stitch 0: 0-1, 1-2, 2-3, 3-0; only 1-2 is shared.
        assert_eq!(across, vec![NONE, 1, NONE, NONE]);
        let e = t.side_edge[t.sides(0).start + 1] as usize;
        assert_eq!(t.edge_vertices[e], [1, 2]);
        assert_eq!(t.edge_faces[e], [0, 1]);
        assert_eq!(t.edges_at(1).len(), 3);

        let three = map_of(&[&[0, 1, 2, 3], &[1, 4, 5, 2], &[2, 1, 6]]);
        let t = Topology::build(&three, &mesh(7)).unwrap();
        assert!(t.side_neighbour.iter().all(|&g| g == NONE));
        assert!(t.edge_faces.contains(&[NONE, NONE]));
    }
}
