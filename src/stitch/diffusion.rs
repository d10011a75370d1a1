//! Apex diffusion (paper §4.3): the penalty w·exp(−D²) for placing an apex at distance D (in
//! units of `diffusion_length_mm`) from the nearest apex already placed on an earlier strip.

use nalgebra::Vector3;

use super::grid::{cell_key, cell_of, FxHashMap};

/// Beyond this D the penalty w·e^(−D²) is below 1e−5·s_w and is taken as zero.
const CUTOFF_D: f64 = 4.0;

/// The apexes placed so far, bucketed in cells as large as the cut-off radius, with a cache of
/// the candidates around the last queried cell (queries walk along a curve, so consecutive ones
/// mostly fall in the same cell).
pub struct ApexIndex {
    cell: f64,
    length: f64,
    weight: f64,
    cells: FxHashMap<u64, Vec<Vector3<f64>>>,
    cache_key: Option<[i32; 3]>,
    cache: Vec<Vector3<f64>>,
}

impl ApexIndex {
    pub fn new(diffusion_length_mm: f64, weight: f64) -> Self {
        ApexIndex {
            cell: CUTOFF_D * diffusion_length_mm,
            length: diffusion_length_mm,
            weight,
            cells: FxHashMap::default(),
            cache_key: None,
            cache: Vec::new(),
        }
    }

    pub fn insert(&mut self, p: Vector3<f64>) {
        self.cells
            .entry(cell_key(cell_of(&p, self.cell)))
            .or_default()
            .push(p);
        self.cache_key = None;
    }

    /// w·exp(−D²) for an apex at `p`.
    pub fn penalty(&mut self, p: &Vector3<f64>) -> f64 {
        if self.cells.is_empty() {
            return 0.0;
        }
        let key = cell_of(p, self.cell);
        if self.cache_key != Some(key) {
            self.cache.clear();
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(pts) =
                            self.cells
                                .get(&cell_key([key[0] + dx, key[1] + dy, key[2] + dz]))
                        {
                            self.cache.extend_from_slice(pts);
                        }
                    }
                }
            }
            self.cache_key = Some(key);
        }
        let best = self
            .cache
            .iter()
            .map(|q| (q - p).norm_squared())
            .fold(f64::INFINITY, f64::min);
        let d2 = best / (self.length * self.length);
        if d2 > CUTOFF_D * CUTOFF_D {
            0.0
        } else {
            self.weight * (-d2).exp()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn penalty_falls_off_with_distance() {
        let mut idx = ApexIndex::new(2.0, 100.0);
        assert_eq!(idx.penalty(&Vector3::zeros()), 0.0);
        idx.insert(Vector3::zeros());
        let at = |idx: &mut ApexIndex, d: f64| idx.penalty(&Vector3::new(d, 0.0, 0.0));
        assert!((at(&mut idx, 0.0) - 100.0).abs() < 1e-12);
        assert!((at(&mut idx, 2.0) - 100.0 * (-1.0f64).exp()).abs() < 1e-9);
        assert!(at(&mut idx, 3.0) < at(&mut idx, 2.0));
        assert_eq!(at(&mut idx, 9.0), 0.0);
        // A later, nearer apex wins.
        idx.insert(Vector3::new(6.0, 0.0, 0.0));
        assert!((at(&mut idx, 6.0) - 100.0).abs() < 1e-12);
    }
}
