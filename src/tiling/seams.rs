//! Where seams must go: the singular vertices of a region and the minimal spanning tree that
//! joins them to the region boundary (paper §5.2, Fig. 11).
//!
//! A vertex inside a region is *singular* when walking once around it, adding up the neighbour
//! offsets, does not come back to the same pattern coordinate modulo the tile (an apex pair, for
//! example, adds two rows on one side of its tip). Only singular vertices create incompatibility,
//! so they are the nodes of the paper's graph Υ — apexes whose holonomy happens to be a multiple of
//! the tile are left out because they cannot cause a seam. All vertices on the region boundary
//! form one virtual node.
//!
//! Instead of one shortest-path search per pair of nodes (quadratic in the apex count), one
//! multi-source Dijkstra grows a Voronoi cell around every node; every mesh edge joining two
//! cells gives a candidate Υ edge of length d(u) + |uv| + d(v). Mehlhorn (1988) showed that a
//! minimal spanning tree of this candidate graph is a minimal spanning tree of the complete
//! shortest-path graph, so the result equals the paper's construction in O(E log V).

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use petgraph::data::Element;
use petgraph::graph::{NodeIndex, UnGraph};

use crate::knitmap::Stitch;

use super::flood::{offset, TileSize};
use super::topology::{Topology, NONE};

/// Reusable per-vertex scratch arrays (allocated once per tiling, shared by all regions).
pub struct Scratch {
    dist: Vec<f64>,
    label: Vec<u32>,
    pred_edge: Vec<u32>,
    stamp: Vec<u32>,
}

impl Scratch {
    pub fn new(vertices: usize) -> Scratch {
        Scratch {
            dist: vec![f64::INFINITY; vertices],
            label: vec![NONE; vertices],
            pred_edge: vec![NONE; vertices],
            stamp: vec![NONE; vertices],
        }
    }
}

/// The holonomy (summed offsets) once around interior vertex `v`, or `None` if the stitches
/// around `v` do not form one closed fan (non-manifold vertex: treated as boundary).
pub fn holonomy(topo: &Topology, stitches: &[Stitch], v: u32) -> Option<(i64, i64)> {
    let edges = topo.edges_at(v as usize);
    let first = *edges.first()?;
    let start = topo.edge_faces[first as usize][0];
    if start == NONE {
        return None;
    }
    let touches = |e: u32| topo.edge_vertices[e as usize].contains(&v);
    let (mut f, mut came) = (start, NONE);
    let mut sum = (0i64, 0i64);
    let mut steps = 0usize;
    loop {
        let exit = topo
            .sides(f as usize)
            .find(|&side| topo.side_edge[side] != came && touches(topo.side_edge[side]))?;
        let g = topo.side_neighbour[exit];
        if g == NONE {
            return None;
        }
        let d = offset(&stitches[f as usize], &stitches[g as usize]);
        sum = (sum.0 + d.0, sum.1 + d.1);
        steps += 1;
        came = topo.side_edge[exit];
        f = g;
        if f == start {
            break;
        }
        if steps > edges.len() {
            return None;
        }
    }
    (steps == edges.len()).then_some(sum)
}

#[derive(PartialEq)]
struct Entry(f64, u32);

impl Eq for Entry {}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Entry {
    // Reversed: BinaryHeap is a max-heap and we want the nearest vertex first (ties by index,
    // so the search is deterministic).
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
    }
}

/// What the seam planner found in one region.
#[derive(Debug, Clone, Copy, Default)]
pub struct CutSummary {
    pub singular_vertices: usize,
    pub cut_edges: usize,
}

/// Marks in `cut` the mesh edges of the MST paths of one region: every singular vertex joined
/// to the others or to the region boundary by shortest paths along stitch-mesh edges.
/// `boundary[v]` says whether `v` lies on an edge that is not interior to a single region.
#[allow(clippy::too_many_arguments)]
pub fn plan_cuts(
    topo: &Topology,
    stitches: &[Stitch],
    region_of: &[u32],
    region: u32,
    faces: &[u32],
    boundary: &[bool],
    size: TileSize,
    scratch: &mut Scratch,
    cut: &mut [bool],
) -> CutSummary {
    let interior = |e: u32| {
        let [a, b] = topo.edge_faces[e as usize];
        a != NONE && b != NONE && region_of[a as usize] == region && region_of[b as usize] == region
    };
    // The region's vertices, once each, in a deterministic order.
    let mut vertices = Vec::new();
    for &f in faces {
        for &v in &stitches[f as usize].vertices {
            if scratch.stamp[v as usize] != region {
                scratch.stamp[v as usize] = region;
                vertices.push(v);
            }
        }
    }
    vertices.sort_unstable();
    let mut heap = BinaryHeap::new();
    let mut terminals = 1u32; // label 0 is the virtual boundary node
    for &v in &vertices {
        let vu = v as usize;
        scratch.pred_edge[vu] = NONE;
        let source_label = if boundary[vu] {
            Some(0)
        } else {
            match holonomy(topo, stitches, v) {
                None => Some(0),
                Some(h) if !size.is_trivial(h) => {
                    terminals += 1;
                    Some(terminals - 1)
                }
                Some(_) => None,
            }
        };
        match source_label {
            Some(l) => {
                scratch.dist[vu] = 0.0;
                scratch.label[vu] = l;
                heap.push(Entry(0.0, v));
            }
            None => {
                scratch.dist[vu] = f64::INFINITY;
                scratch.label[vu] = NONE;
            }
        }
    }
    let summary = CutSummary {
        singular_vertices: terminals as usize - 1,
        cut_edges: 0,
    };
    if terminals == 1 {
        return summary;
    }
    while let Some(Entry(d, u)) = heap.pop() {
        if d > scratch.dist[u as usize] {
            continue;
        }
        for &e in topo.edges_at(u as usize) {
            if !interior(e) {
                continue;
            }
            let w = topo.other_end(e as usize, u) as usize;
            let nd = d + topo.edge_length[e as usize];
            if nd < scratch.dist[w] {
                scratch.dist[w] = nd;
                scratch.label[w] = scratch.label[u as usize];
                scratch.pred_edge[w] = e;
                heap.push(Entry(nd, w as u32));
            }
        }
    }
    // Candidate Υ edges: the shortest mesh edge between each pair of neighbouring cells.
    let mut best: HashMap<(u32, u32), (f64, u32)> = HashMap::new();
    for &f in faces {
        for side in topo.sides(f as usize) {
            let e = topo.side_edge[side];
            let g = topo.side_neighbour[side];
            if g == NONE || g < f || !interior(e) {
                continue;
            }
            let [a, b] = topo.edge_vertices[e as usize];
            let (la, lb) = (scratch.label[a as usize], scratch.label[b as usize]);
            if la == lb || la == NONE || lb == NONE {
                continue;
            }
            let w =
                scratch.dist[a as usize] + topo.edge_length[e as usize] + scratch.dist[b as usize];
            let key = (la.min(lb), la.max(lb));
            let slot = best.entry(key).or_insert((w, e));
            if (w, e) < *slot {
                *slot = (w, e);
            }
        }
    }
    let mut candidates: Vec<((u32, u32), (f64, u32))> = best.into_iter().collect();
    candidates.sort_unstable_by_key(|c| c.0);
    let mut graph: UnGraph<(), (f64, u32)> =
        UnGraph::with_capacity(terminals as usize, candidates.len());
    for _ in 0..terminals {
        graph.add_node(());
    }
    for ((la, lb), weight) in candidates {
        graph.add_edge(
            NodeIndex::new(la as usize),
            NodeIndex::new(lb as usize),
            weight,
        );
    }
    let mut cut_edges = 0usize;
    let mut mark = |e: u32, cut: &mut [bool]| {
        if !cut[e as usize] {
            cut[e as usize] = true;
            cut_edges += 1;
        }
    };
    for element in petgraph::algo::min_spanning_tree(&graph) {
        let Element::Edge { weight: (_, e), .. } = element else {
            continue;
        };
        mark(e, cut);
        for end in topo.edge_vertices[e as usize] {
            let mut v = end;
            while scratch.pred_edge[v as usize] != NONE {
                let pe = scratch.pred_edge[v as usize];
                mark(pe, cut);
                v = topo.other_end(pe as usize, v);
            }
        }
    }
    CutSummary {
        cut_edges,
        ..summary
    }
}
