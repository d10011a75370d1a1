//! Shortest paths along mesh edges (Euclidean edge lengths), deterministic.
//!
//! Used for the cuts of the field (paper §4.1: from an extremum to the boundary) and for the
//! seams that open a tube (from one boundary loop to another).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::{Adjacency, TriMesh};

/// The shortest edge path from any of `sources` to the nearest vertex for which `is_target`
/// holds, both ends included; `None` if no target is reachable.
///
/// A source is never a target. The search passes through a vertex only if it is a source or
/// `may_pass` allows it (targets end the path, so `may_pass` is not asked for them). Ties are
/// broken by the smaller vertex index, so the result depends only on the mesh.
pub fn shortest_edge_path(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    sources: &[u32],
    is_target: impl Fn(u32) -> bool,
    may_pass: impl Fn(u32) -> bool,
) -> Option<Vec<u32>> {
    #[derive(PartialEq)]
    struct Item(f64, u32);
    impl Eq for Item {}
    impl PartialOrd for Item {
        fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
            Some(self.cmp(other))
        }
    }
    impl Ord for Item {
        // Reversed: the heap pops the smallest distance (then the smallest index).
        fn cmp(&self, other: &Self) -> Ordering {
            other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
        }
    }
    let n = mesh.vertex_count();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![u32::MAX; n];
    let mut is_source = vec![false; n];
    let mut heap = BinaryHeap::new();
    for &s in sources {
        if (s as usize) < n && !is_source[s as usize] {
            is_source[s as usize] = true;
            dist[s as usize] = 0.0;
            heap.push(Item(0.0, s));
        }
    }
    while let Some(Item(d, v)) = heap.pop() {
        if d > dist[v as usize] {
            continue;
        }
        let source = is_source[v as usize];
        if !source && is_target(v) {
            let mut path = vec![v];
            let mut u = v;
            while !is_source[u as usize] {
                u = prev[u as usize];
                path.push(u);
            }
            path.reverse();
            return Some(path);
        }
        if !source && !may_pass(v) {
            continue;
        }
        for w in adjacency.neighbours(v) {
            if is_source[w as usize] {
                continue;
            }
            let nd = d + (mesh.positions[w as usize] - mesh.positions[v as usize]).norm();
            if nd < dist[w as usize] {
                dist[w as usize] = nd;
                prev[w as usize] = v;
                heap.push(Item(nd, w));
            }
        }
    }
    None
}

/// Length of an edge path (mm).
pub fn path_length(mesh: &TriMesh, path: &[u32]) -> f64 {
    path.windows(2)
        .map(|p| (mesh.positions[p[1] as usize] - mesh.positions[p[0] as usize]).norm())
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::Sheet;

    #[test]
    fn finds_the_straight_path_on_a_grid() {
        let mesh = Sheet {
            width_mm: 10.0,
            height_mm: 10.0,
            edge_mm: 1.0,
        }
        .build()
        .expect("valid");
        let adj = Adjacency::new(&mesh).expect("manifold");
        // From the left column (x = 0) to the vertex (5, 5) through anything.
        let left: Vec<u32> = (0..11).map(|j| j * 11).collect();
        let target = 5 * 11 + 5;
        let path =
            shortest_edge_path(&mesh, &adj, &left, |v| v == target, |_| true).expect("reachable");
        assert_eq!(path.first(), Some(&(5 * 11)));
        assert_eq!(path.last(), Some(&target));
        assert!((path_length(&mesh, &path) - 5.0).abs() < 1e-9);
        // Nothing may be passed: only direct neighbours of a source are reachable.
        assert!(shortest_edge_path(&mesh, &adj, &left, |v| v == target, |_| false).is_none());
        // Deterministic.
        assert_eq!(
            shortest_edge_path(&mesh, &adj, &left, |v| v == target, |_| true),
            Some(path)
        );
    }
}
