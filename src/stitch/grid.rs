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

/// A cell packed into one word (21 bits per axis) so hashing is a single multiply. Cells that
/// collide after wrapping (2 million cells apart) merely share a bucket: callers measure
/// distances themselves.
#[inline]
pub fn cell_key(c: [i32; 3]) -> u64 {
    const MASK: u64 = (1 << 21) - 1;
    ((c[0] as u64 & MASK) << 42) | ((c[1] as u64 & MASK) << 21) | (c[2] as u64 & MASK)
}

/// Points (by caller-chosen `u32` id) bucketed in cubic cells.
#[derive(Debug, Clone)]
pub struct PointGrid {
    cell: f64,
    cells: FxHashMap<u64, Vec<u32>>,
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
            .entry(cell_key(cell_of(p, self.cell)))
            .or_default()
            .push(id);
    }

    /// Calls `f(id)` for every stored id in the cells the ball of radius `r` around `p`
    /// touches (a superset of the ids within `r`; the caller measures the distance itself).
    pub fn for_each_within(&self, p: &Vector3<f64>, r: f64, mut f: impl FnMut(u32)) {
        let lo = cell_of(&p.add_scalar(-r), self.cell);
        let hi = cell_of(&p.add_scalar(r), self.cell);
        for x in lo[0]..=hi[0] {
            for y in lo[1]..=hi[1] {
                for z in lo[2]..=hi[2] {
                    if let Some(ids) = self.cells.get(&cell_key([x, y, z])) {
                        ids.iter().for_each(|&id| f(id));
                    }
                }
            }
        }
    }

    /// [`PointGrid::for_each_within`] with r = the cell size.
    pub fn for_each_near(&self, p: &Vector3<f64>, f: impl FnMut(u32)) {
        self.for_each_within(p, self.cell, f)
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
        for r in [0.3, 0.5, 1.0, 2.5] {
            let mut found = Vec::new();
            grid.for_each_within(&q, r, |id| found.push(id));
            for (i, p) in pts.iter().enumerate() {
                if (p - q).norm() <= r {
                    assert!(found.contains(&(i as u32)), "point {i} missing at r = {r}");
                }
            }
        }
    }
}
