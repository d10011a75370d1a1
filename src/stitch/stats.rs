//! Report statistics: bridge lengths and apex spacing.

use nalgebra::Vector3;
use serde::Serialize;

use super::grid::PointGrid;

/// Bridge lengths relative to s_w.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct BridgeStats {
    pub count: usize,
    pub mean: f64,
    pub p95: f64,
    pub max: f64,
}

impl BridgeStats {
    /// `ratios` are bridge length / s_w; reorders the slice.
    pub fn from_ratios(ratios: &mut [f64]) -> Self {
        if ratios.is_empty() {
            return BridgeStats::default();
        }
        let n = ratios.len();
        let mean = ratios.iter().sum::<f64>() / n as f64;
        let max = ratios.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let k = ((n as f64 * 0.95).ceil() as usize).clamp(1, n) - 1;
        let (_, p95, _) = ratios.select_nth_unstable_by(k, f64::total_cmp);
        BridgeStats {
            count: n,
            mean,
            p95: *p95,
            max,
        }
    }
}

/// Nearest-neighbour distances between apex vertices, in mm and in stitch widths.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct ApexSpacing {
    pub count: usize,
    pub mean_mm: f64,
    pub min_mm: f64,
    pub median_mm: f64,
    /// `mean_mm / s_w`.
    pub mean_stitch_widths: f64,
}

impl ApexSpacing {
    /// Exact nearest-neighbour distances (grid search with growing radius).
    pub fn measure(points: &[Vector3<f64>], s_w: f64) -> Self {
        if points.len() < 2 {
            return ApexSpacing {
                count: points.len(),
                ..Default::default()
            };
        }
        let mut nn: Vec<f64> = vec![f64::INFINITY; points.len()];
        let mut pending: Vec<usize> = (0..points.len()).collect();
        let mut radius = 4.0 * s_w;
        while !pending.is_empty() {
            let mut grid = PointGrid::new(radius);
            for (i, p) in points.iter().enumerate() {
                grid.insert(i as u32, p);
            }
            pending.retain(|&i| {
                let p = points[i];
                let mut best = f64::INFINITY;
                grid.for_each_near(&p, |j| {
                    if j as usize != i {
                        best = best.min((points[j as usize] - p).norm());
                    }
                });
                if best <= radius {
                    nn[i] = best;
                    false
                } else {
                    true
                }
            });
            radius *= 4.0;
        }
        let mean = nn.iter().sum::<f64>() / nn.len() as f64;
        let min = nn.iter().cloned().fold(f64::INFINITY, f64::min);
        let mid = nn.len() / 2;
        let (_, median, _) = nn.select_nth_unstable_by(mid, f64::total_cmp);
        ApexSpacing {
            count: points.len(),
            mean_mm: mean,
            min_mm: min,
            median_mm: *median,
            mean_stitch_widths: mean / s_w,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bridge_percentiles() {
        let mut r: Vec<f64> = (1..=100).map(|i| i as f64).collect();
        let s = BridgeStats::from_ratios(&mut r);
        assert_eq!(s.count, 100);
        assert!((s.mean - 50.5).abs() < 1e-12);
        assert_eq!(s.p95, 95.0);
        assert_eq!(s.max, 100.0);
    }

    #[test]
    fn apex_spacing_of_a_line() {
        let pts: Vec<Vector3<f64>> = [0.0, 1.0, 3.0, 100.0]
            .iter()
            .map(|&x| Vector3::new(x, 0.0, 0.0))
            .collect();
        let s = ApexSpacing::measure(&pts, 1.0);
        // nn: 1, 1, 2, 97
        assert!((s.mean_mm - 101.0 / 4.0).abs() < 1e-12);
        assert_eq!(s.min_mm, 1.0);
    }
}
