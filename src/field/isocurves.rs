//! Isocurve topology: counting closed isocurves at a level, and the interior extrema of a field
//! that enclose closed isocurves at wale levels (paper §4.1).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::mesh::path::shortest_edge_path;
use crate::mesh::{Adjacency, TriMesh, NO_FACE};

/// Number of closed curves in the isocurve `F = level`: components of the edges it crosses that
/// never reach a boundary edge. A vertex exactly at `level` counts as above it.
pub fn closed_isocurve_count(adjacency: &Adjacency, f: &[f64], level: f64) -> usize {
    let crosses = |e: usize| {
        let [a, b] = adjacency.edges[e];
        (f[a as usize] >= level) != (f[b as usize] >= level)
    };
    let mut parent: Vec<u32> = (0..adjacency.edges.len() as u32).collect();
    fn root(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            parent[i as usize] = parent[parent[i as usize] as usize];
            i = parent[i as usize];
        }
        i
    }
    for face_edges in &adjacency.face_edges {
        let crossing: Vec<u32> = face_edges
            .iter()
            .copied()
            .filter(|&e| crosses(e as usize))
            .collect();
        if crossing.len() == 2 {
            let (ra, rb) = (
                root(&mut parent, crossing[0]),
                root(&mut parent, crossing[1]),
            );
            parent[ra as usize] = rb;
        }
    }
    let mut open = vec![false; adjacency.edges.len()];
    let mut is_root = vec![false; adjacency.edges.len()];
    for e in 0..adjacency.edges.len() {
        if !crosses(e) {
            continue;
        }
        let r = root(&mut parent, e as u32) as usize;
        is_root[r] = true;
        if adjacency.edge_faces[e][1] == NO_FACE {
            open[r] = true;
        }
    }
    (0..adjacency.edges.len())
        .filter(|&r| is_root[r] && !open[r])
        .count()
}

/// An interior extremum of F that closed isocurves surround.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extremum {
    pub vertex: u32,
    /// F at the vertex (mm).
    pub value: f64,
    /// The level at which the isocurves around it open up to the boundary (mm): levels
    /// strictly between this and `value` are closed around the vertex.
    pub escape: f64,
}

/// Interior strict local extrema of F (maxima; for negative values of a signed field, minima),
/// ordered by (|F|, index) so that plateaus still yield one vertex, which enclose a closed
/// isocurve at some wale level `k·stitch_width` (k ≥ 1). Source vertices (F = 0) are skipped.
/// Sorted by decreasing |F| (then index).
pub fn closing_extrema(
    adjacency: &Adjacency,
    f: &[f64],
    boundary: &[bool],
    stitch_width: f64,
) -> Vec<Extremum> {
    // g = |F| oriented so that extrema of interest are maxima; ties broken by index.
    let g = |v: u32| f[v as usize].abs();
    let above = |a: u32, b: u32| match g(a).total_cmp(&g(b)) {
        Ordering::Equal => a > b,
        o => o == Ordering::Greater,
    };
    let mut found = Vec::new();
    for v in 0..f.len() as u32 {
        if boundary[v as usize] || f[v as usize] == 0.0 {
            continue;
        }
        let mut neighbours = adjacency.neighbours(v).peekable();
        if neighbours.peek().is_none() {
            continue;
        }
        // Same sign as all neighbours (a sign change means the source passes by) and above them.
        let sign = f[v as usize].signum();
        if !adjacency
            .neighbours(v)
            .all(|n| above(v, n) && f[n as usize] * sign >= 0.0)
        {
            continue;
        }
        let value = g(v);
        let escape = escape_level(adjacency, f, boundary, v);
        // Is some wale level k·s_w (k ≥ 1) strictly above the escape and at most the peak?
        let first_level_above = ((escape / stitch_width).floor() + 1.0) * stitch_width;
        if first_level_above <= value {
            found.push(Extremum {
                vertex: v,
                value: f[v as usize],
                escape: escape * sign,
            });
        }
    }
    found.sort_by(|a, b| {
        b.value
            .abs()
            .total_cmp(&a.value.abs())
            .then(a.vertex.cmp(&b.vertex))
    });
    found
}

/// The highest level ℓ such that a path from `peak` to the boundary stays at |F| ≥ ℓ (a
/// bottleneck / widest-path search: a Dijkstra that maximises the path minimum).
fn escape_level(adjacency: &Adjacency, f: &[f64], boundary: &[bool], peak: u32) -> f64 {
    #[derive(PartialEq)]
    struct Item(f64, u32);
    impl Eq for Item {}
    impl PartialOrd for Item {
        fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
            Some(self.cmp(other))
        }
    }
    impl Ord for Item {
        fn cmp(&self, other: &Self) -> Ordering {
            self.0.total_cmp(&other.0).then(other.1.cmp(&self.1))
        }
    }
    let g = |v: u32| f[v as usize].abs();
    let mut best = vec![f64::NEG_INFINITY; f.len()];
    let mut heap = BinaryHeap::new();
    best[peak as usize] = g(peak);
    heap.push(Item(g(peak), peak));
    while let Some(Item(level, v)) = heap.pop() {
        if level < best[v as usize] {
            continue;
        }
        if boundary[v as usize] {
            return level;
        }
        for n in adjacency.neighbours(v) {
            let through = level.min(g(n));
            if through > best[n as usize] {
                best[n as usize] = through;
                heap.push(Item(through, n));
            }
        }
    }
    0.0 // no boundary reachable: every level closes
}

/// The shortest edge path (Euclidean edge lengths) from `start` to the nearest boundary vertex,
/// both ends included; `None` if no boundary vertex is reachable.
pub fn shortest_path_to_boundary(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    boundary: &[bool],
    start: u32,
) -> Option<Vec<u32>> {
    if boundary[start as usize] {
        return Some(vec![start]);
    }
    shortest_edge_path(
        mesh,
        adjacency,
        &[start],
        |v| boundary[v as usize],
        |_| true,
    )
}
