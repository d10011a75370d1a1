//! Pattern coordinates by flooding, and the seams (incompatible neighbours) they leave.
//!
//! Two edge-neighbouring stitches F(i,j), F(p,q) are compatible when their pattern coordinates
//! differ as their positions do: p−i ≡ p̄−ī (mod m), q−j ≡ q̄−j̄ (mod n) (paper §5.2). The position
//! offset of neighbours is read off the stitch mesh: across a wale curve (different wales) it is
//! (0, Δwale); along a wale (same wale) it is one row, up if the neighbour's course is knitted
//! later. Course *indices* are not used as rows directly: short rows elsewhere interleave their
//! courses, so the index gap between stitches stacked in one wale can be larger than one.

use std::collections::VecDeque;

use crate::knitmap::Stitch;

use super::topology::{Topology, NONE};

/// Offset (rows, columns) from stitch `a` to its edge-neighbour `b`.
pub fn offset(a: &Stitch, b: &Stitch) -> (i64, i64) {
    let dcol = b.wale as i64 - a.wale as i64;
    if dcol != 0 {
        (0, dcol)
    } else {
        ((b.course as i64 - a.course as i64).signum(), 0)
    }
}

/// Pattern size (m rows, n columns).
#[derive(Debug, Clone, Copy)]
pub struct TileSize {
    pub rows: i64,
    pub cols: i64,
}

impl TileSize {
    /// The coordinate reached from `from` by `offset`.
    pub fn step(&self, from: [u32; 2], offset: (i64, i64)) -> [u32; 2] {
        [
            (from[0] as i64 + offset.0).rem_euclid(self.rows) as u32,
            (from[1] as i64 + offset.1).rem_euclid(self.cols) as u32,
        ]
    }

    /// Whether an offset is zero modulo the tile (a closed loop with it is consistent).
    pub fn is_trivial(&self, offset: (i64, i64)) -> bool {
        offset.0.rem_euclid(self.rows) == 0 && offset.1.rem_euclid(self.cols) == 0
    }
}

/// Floods pattern coordinates over one region (its stitches `faces`, all with region id
/// `region` in `region_of`), starting at `faces[0]` with (0, 0). Crossing an edge with
/// `blocked[e]` is postponed until nothing else can be reached, so every stitch of the (connected)
/// region gets a coordinate and cuts are honoured wherever the region stays connected without
/// them. Writes into `coords`.
#[allow(clippy::too_many_arguments)]
pub fn flood_region(
    topo: &Topology,
    stitches: &[Stitch],
    region_of: &[u32],
    region: u32,
    faces: &[u32],
    size: TileSize,
    blocked: Option<&[bool]>,
    coords: &mut [[u32; 2]],
    assigned: &mut [bool],
) {
    let Some(&seed) = faces.first() else {
        return;
    };
    let mut queue = VecDeque::new();
    let mut postponed: VecDeque<(u32, u32)> = VecDeque::new();
    coords[seed as usize] = [0, 0];
    assigned[seed as usize] = true;
    queue.push_back(seed);
    loop {
        while let Some(f) = queue.pop_front() {
            let fu = f as usize;
            for side in topo.sides(fu) {
                let g = topo.side_neighbour[side];
                if g == NONE || region_of[g as usize] != region || assigned[g as usize] {
                    continue;
                }
                if blocked.is_some_and(|b| b[topo.side_edge[side] as usize]) {
                    postponed.push_back((f, g));
                    continue;
                }
                let gu = g as usize;
                coords[gu] = size.step(coords[fu], offset(&stitches[fu], &stitches[gu]));
                assigned[gu] = true;
                queue.push_back(g);
            }
        }
        // Everything reachable without crossing a cut is done: cross one cut and go on.
        let next = loop {
            match postponed.pop_front() {
                Some((f, g)) if !assigned[g as usize] => break Some((f, g)),
                Some(_) => continue,
                None => break None,
            }
        };
        let Some((f, g)) = next else {
            return;
        };
        let (fu, gu) = (f as usize, g as usize);
        coords[gu] = size.step(coords[fu], offset(&stitches[fu], &stitches[gu]));
        assigned[gu] = true;
        queue.push_back(g);
    }
}

/// A seam length: incompatible neighbour edges, counted and in millimetres.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct SeamLength {
    pub edges: u64,
    pub mm: f64,
}

impl SeamLength {
    pub fn add(&mut self, other: SeamLength) {
        self.edges += other.edges;
        self.mm += other.mm;
    }
}

/// Whether the edge `e` between two stitches of one region is a seam under `coords`.
pub fn is_seam(
    topo: &Topology,
    stitches: &[Stitch],
    coords: &[[u32; 2]],
    size: TileSize,
    e: usize,
) -> bool {
    let [a, b] = topo.edge_faces[e];
    let (a, b) = (a as usize, b as usize);
    size.step(coords[a], offset(&stitches[a], &stitches[b])) != coords[b]
}

/// The seam of a region: its interior edges (both stitches in `region`) that are incompatible.
/// Seam edges are pushed to `seam_edges` when given.
#[allow(clippy::too_many_arguments)]
pub fn measure_seam(
    topo: &Topology,
    stitches: &[Stitch],
    region_of: &[u32],
    region: u32,
    faces: &[u32],
    size: TileSize,
    coords: &[[u32; 2]],
    mut seam_edges: Option<&mut Vec<[u32; 2]>>,
) -> SeamLength {
    let mut seam = SeamLength::default();
    for &f in faces {
        for side in topo.sides(f as usize) {
            let g = topo.side_neighbour[side];
            // Each interior edge once: from its lower-numbered stitch.
            if g == NONE || g < f || region_of[g as usize] != region {
                continue;
            }
            let e = topo.side_edge[side] as usize;
            if is_seam(topo, stitches, coords, size, e) {
                seam.edges += 1;
                seam.mm += topo.edge_length[e];
                if let Some(list) = seam_edges.as_deref_mut() {
                    list.push(topo.edge_vertices[e]);
                }
            }
        }
    }
    seam
}
