//! A uniform 3D hash grid for fixed-radius neighbour queries, and a small fast hasher for it.
//!
//! The stitch-mesh stage runs hundreds of thousands of neighbour queries; SipHash (the std
//! default) dominates their cost, and the keys here are small integer triples that need no DoS
//! protection, so a multiply-rotate hasher is used instead.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::Vector3;

/// Multiply-rotate hasher (the "Fx" hash used inside rustc) for small integer keys.
#[derive(Default, Clone, Copy)]
pub struct FxHasher {
    hash: u64,
}

const SEED: u64 = 0x51_7c_c1_b7_27_22_0a_95;

impl Hasher for FxHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.add(u64::from(b));
        }
    }
    fn write_u32(&mut self, i: u32) {
        self.add(u64::from(i));
    }
    fn write_i32(&mut self, i: i32) {
        self.add(u64::from(i as u32));
    }
    fn write_u64(&mut self, i: u64) {
        self.add(i);
    }
    fn write_usize(&mut self, i: usize) {
        self.add(i as u64);
    }
    fn finish(&self) -> u64 {
        self.hash
    }
}

impl FxHasher {
    #[inline]
    fn add(&mut self, word: u64) {
        self.hash = (self.hash.rotate_left(5) ^ word).wrapping_mul(SEED);
    }
}

pub type FxHashMap<K, V> = HashMap<K, V, BuildHasherDefault<FxHasher>>;

/// Integer cell coordinates of a point for a grid of cell size `cell`.
#[inline]
pub fn cell_of(p: &Vector3<f64>, cell: f64) -> [i32; 3] {
    [
        (p.x / cell).floor() as i32,
        (p.y / cell).floor() as i32,
        (p.z / cell).floor() as i32,
    ]
}

/// Points (by caller-chosen `u32` id) bucketed in cubic cells. A query of radius `r <= cell`
/// only needs the 27 cells around the query point.
#[derive(Debug, Clone)]
pub struct PointGrid {
    cell: f64,
    cells: FxHashMap<[i32; 3], Vec<u32>>,
}

impl PointGrid {
    pub fn new(cell: f64) -> Self {
        PointGrid {
            cell,
            cells: FxHashMap::default(),
        }
    }

    pub fn insert(&mut self, id: u32, p: &Vector3<f64>) {
        self.cells
            .entry(cell_of(p, self.cell))
            .or_default()
            .push(id);
    }

    /// Calls `f(id)` for every stored id in the 27 cells around `p` (a superset of the ids
    /// within `cell` of `p`; the caller measures the distance itself).
    pub fn for_each_near(&self, p: &Vector3<f64>, mut f: impl FnMut(u32)) {
        let [cx, cy, cz] = cell_of(p, self.cell);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(ids) = self.cells.get(&[cx + dx, cy + dy, cz + dz]) {
                        ids.iter().for_each(|&id| f(id));
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_every_point_within_one_cell() {
        let mut grid = PointGrid::new(1.0);
        let pts: Vec<Vector3<f64>> = (0..50)
            .map(|i| Vector3::new(i as f64 * 0.37, (i % 7) as f64 * 0.21, -(i as f64) * 0.05))
            .collect();
        for (i, p) in pts.iter().enumerate() {
            grid.insert(i as u32, p);
        }
        let q = Vector3::new(3.0, 0.5, -0.4);
        let mut found = Vec::new();
        grid.for_each_near(&q, |id| found.push(id));
        for (i, p) in pts.iter().enumerate() {
            if (p - q).norm() <= 1.0 {
                assert!(found.contains(&(i as u32)), "point {i} missing");
            }
        }
    }
}
