//! The inverse design's pictures (paper Fig. 13): the material levels, the stress map and the
//! sliding map of the kept distribution on the simulated garment, in pose 0 and in the pose of
//! the largest stress, with the body in grey behind it, from one fixed camera.
//!
//! The camera looks horizontally along x or y, whichever the garment moves least along (the
//! side of a squat, the front of an arm raise), from the positive side. The stress scale runs
//! from 0 to all-firm's σ_max, so the pictures of different designs of one garment compare; the
//! sliding scale runs from 0 to d̄, and vertices outside the sliding region Ω are grey.

use image::Rgb;
use nalgebra::Vector3;

use super::scene::{
    colour_of, scale_colours, scene_png, Camera, Colouring, Legend, Panel, SceneMesh,
};
use super::RenderError;
use crate::body::BodyTrack;
use crate::sim::SimResult;

/// Colours of the material levels (0 firm, 1 medium, 2 soft).
pub const LEVEL_COLOURS: [Rgb<u8>; 3] =
    [Rgb([40, 70, 160]), Rgb([70, 170, 120]), Rgb([245, 200, 60])];
const BODY: Rgb<u8> = Rgb([205, 205, 205]);
const OUTSIDE_REGION: Rgb<u8> = Rgb([150, 150, 150]);

/// `x` with three significant digits (the legend's numbers: stresses run from 0.001 to 1000 kPa).
fn significant(x: f64) -> String {
    if !x.is_finite() || x == 0.0 {
        return format!("{x}");
    }
    let digits = (2 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.digits$}")
}

/// What the pictures show.
#[derive(Debug, Clone, Copy)]
pub struct ElasticScene<'a> {
    /// The garment's triangles (as worn) and its pose-0 positions.
    pub triangles: &'a [[u32; 3]],
    pub rest_positions: &'a [Vector3<f64>],
    pub body: &'a BodyTrack,
    /// The kept distribution and its simulation (with pose snapshots).
    pub levels: &'a [u8],
    pub result: &'a SimResult,
    /// Per garment vertex: whether it is in Ω.
    pub sliding_region: &'a [bool],
    pub stress_scale_kpa: f64,
    pub max_sliding_mm: f64,
}

/// `elastic_levels.png`, `elastic_stress.png`, `elastic_sliding.png`.
pub struct ElasticPictures {
    pub levels: Vec<u8>,
    pub stress: Vec<u8>,
    pub sliding: Vec<u8>,
}

impl ElasticScene<'_> {
    /// The two poses shown: pose 0 (the start of the motion, after settling) and the pose where
    /// the garment's largest stress is highest among the later ones (the first such). Without
    /// snapshots, the garment as worn alone.
    fn shown_poses(&self) -> Vec<(usize, &[Vector3<f64>])> {
        let snapshots = &self.result.poses;
        let Some(first) = snapshots.first() else {
            return vec![(0, self.rest_positions)];
        };
        let mut best: Option<(f64, usize)> = None;
        for (k, snapshot) in snapshots.iter().enumerate().skip(1) {
            let top = snapshot
                .triangle_stress_kpa
                .iter()
                .copied()
                .fold(0.0, f64::max);
            if best.is_none_or(|(b, _)| top > b) {
                best = Some((top, k));
            }
        }
        let mut shown = vec![(first.pose, first.positions_mm.as_slice())];
        if let Some((_, k)) = best {
            shown.push((snapshots[k].pose, snapshots[k].positions_mm.as_slice()));
        }
        shown
    }

    fn camera(&self, shown: &[(usize, &[Vector3<f64>])]) -> Camera {
        let extent = |axis: usize| {
            let (lo, hi) = shown
                .iter()
                .flat_map(|(_, positions)| positions.iter())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(p[axis]), hi.max(p[axis]))
                });
            hi - lo
        };
        let forward = if extent(0) <= extent(1) {
            -Vector3::x()
        } else {
            -Vector3::y()
        };
        Camera { forward }
    }

    fn panels<'b>(
        &'b self,
        shown: &[(usize, &'b [Vector3<f64>])],
        colouring: Colouring<'b>,
    ) -> Vec<Panel<'b>> {
        let body_at = |k: usize| self.body.frames.get(k).map(|f| f.as_slice()).unwrap_or(&[]);
        shown
            .iter()
            .copied()
            .map(|(k, positions)| Panel {
                caption: format!("pose {k}"),
                meshes: vec![
                    SceneMesh {
                        positions: body_at(k),
                        triangles: &self.body.triangles,
                        colouring: Colouring::Uniform(BODY),
                    },
                    SceneMesh {
                        positions,
                        triangles: self.triangles,
                        colouring,
                    },
                ],
            })
            .collect()
    }

    /// Renders the three pictures.
    pub fn render(&self) -> Result<ElasticPictures, RenderError> {
        let shown = self.shown_poses();
        let camera = self.camera(&shown);

        let level_colours: Vec<Rgb<u8>> = self
            .levels
            .iter()
            .map(|&l| LEVEL_COLOURS[(l as usize).min(2)])
            .collect();
        let levels = scene_png(
            &self.panels(&shown, Colouring::PerFace(&level_colours)),
            camera,
            &Legend::Swatches {
                title: "level".into(),
                entries: vec![
                    ("firm".into(), LEVEL_COLOURS[0]),
                    ("medium".into(), LEVEL_COLOURS[1]),
                    ("soft".into(), LEVEL_COLOURS[2]),
                ],
            },
        )?;

        let scale = self.stress_scale_kpa.max(1e-12);
        let stress_colours: Vec<Rgb<u8>> = self
            .result
            .triangle_sigma_max_kpa
            .iter()
            .map(|&s| colour_of(s / scale))
            .collect();
        let stress = scene_png(
            &self.panels(&shown, Colouring::PerFace(&stress_colours)),
            camera,
            &Legend::Scale {
                title: "kPa".into(),
                min_label: "0".into(),
                max_label: significant(self.stress_scale_kpa),
                colours: scale_colours(64),
            },
        )?;

        let limit = self.max_sliding_mm.max(1e-12);
        let sliding_colours: Vec<Rgb<u8>> = self
            .result
            .vertex_sliding_max_mm
            .iter()
            .enumerate()
            .map(|(v, &d)| {
                if self.sliding_region.get(v).copied().unwrap_or(true) {
                    colour_of(d / limit)
                } else {
                    OUTSIDE_REGION
                }
            })
            .collect();
        let sliding = scene_png(
            &self.panels(&shown, Colouring::PerVertex(&sliding_colours)),
            camera,
            &Legend::Scale {
                title: "mm".into(),
                min_label: "0".into(),
                max_label: significant(self.max_sliding_mm),
                colours: scale_colours(64),
            },
        )?;
        Ok(ElasticPictures {
            levels,
            stress,
            sliding,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{PoseSnapshot, SimStats};

    /// An open cylinder along z (radius `r`, `rings` × `around` vertices), outward-facing.
    fn cylinder(r: f64, around: usize, rings: usize) -> (Vec<Vector3<f64>>, Vec<[u32; 3]>) {
        let mut positions = Vec::new();
        for j in 0..rings {
            for i in 0..around {
                let a = std::f64::consts::TAU * i as f64 / around as f64;
                positions.push(Vector3::new(r * a.cos(), r * a.sin(), -20.0 * j as f64));
            }
        }
        let at = |i: usize, j: usize| (j * around + i % around) as u32;
        let mut triangles = Vec::new();
        for j in 0..rings - 1 {
            for i in 0..around {
                triangles.push([at(i, j), at(i, j + 1), at(i + 1, j + 1)]);
                triangles.push([at(i, j), at(i + 1, j + 1), at(i + 1, j)]);
            }
        }
        (positions, triangles)
    }

    /// Pixels whose colour is a shade of `colour` (the same proportions, shading only darkens).
    fn shade_count(png: &[u8], colour: Rgb<u8>) -> usize {
        let img = image::load_from_memory(png).unwrap().to_rgb8();
        let [r, g, b] = colour.0.map(|c| c as f64);
        img.pixels()
            .filter(|p| {
                let [pr, pg, pb] = p.0.map(|c| c as f64);
                let k = pg / g;
                pg > 20.0 && (pr - k * r).abs() < 6.0 && (pb - k * b).abs() < 6.0
            })
            .count()
    }

    #[test]
    fn legend_numbers_keep_three_significant_digits() {
        assert_eq!(significant(0.004321), "0.00432");
        assert_eq!(significant(12.345), "12.3");
        assert_eq!(significant(15.0), "15.0");
        assert_eq!(significant(4321.0), "4321");
        assert_eq!(significant(0.0), "0");
    }

    #[test]
    fn the_three_pictures_show_levels_stress_and_sliding() {
        let (body_positions, body_triangles) = cylinder(40.0, 24, 11);
        let (garment, triangles) = cylinder(42.0, 16, 8);
        let body = BodyTrack {
            triangles: body_triangles,
            frames: vec![body_positions.clone(), body_positions],
            times: vec![0.0, 1.0],
        };
        let stress: Vec<f64> = (0..triangles.len()).map(|t| t as f64 * 0.01).collect();
        let sliding = vec![3.0; garment.len()];
        let result = SimResult {
            sigma_max_kpa: stress[stress.len() - 1],
            sigma_p99_kpa: 0.0,
            sigma_max_triangle: stress.len() - 1,
            d_max_mm: 3.0,
            d_max_vertex: 0,
            triangle_sigma_max_kpa: stress.clone(),
            vertex_sliding_max_mm: sliding.clone(),
            poses: (0..2)
                .map(|k| PoseSnapshot {
                    pose: k,
                    time_s: k as f64,
                    positions_mm: garment.clone(),
                    triangle_stress_kpa: stress.iter().map(|s| s * k as f64).collect(),
                    vertex_sliding_mm: sliding.clone(),
                })
                .collect(),
            stats: SimStats::default(),
        };
        let region = vec![true; garment.len()];
        let firm = vec![0u8; triangles.len()];
        let half_soft: Vec<u8> = (0..triangles.len())
            .map(|t| if t < triangles.len() / 2 { 2 } else { 0 })
            .collect();
        let scene = |levels| ElasticScene {
            triangles: &triangles,
            rest_positions: &garment,
            body: &body,
            levels,
            result: &result,
            sliding_region: &region,
            stress_scale_kpa: 2.0,
            max_sliding_mm: 10.0,
        };
        let all_firm = scene(&firm).render().unwrap();
        let mixed = scene(&half_soft).render().unwrap();
        // Soft triangles show in the soft colour: many more such pixels than the legend's swatch.
        let soft_firm = shade_count(&all_firm.levels, LEVEL_COLOURS[2]);
        let soft_mixed = shade_count(&mixed.levels, LEVEL_COLOURS[2]);
        assert!(soft_mixed > soft_firm + 2000, "{soft_firm} vs {soft_mixed}");
        // Same data, same bytes; the stress and sliding pictures do not depend on the levels.
        assert_eq!(scene(&firm).render().unwrap().levels, all_firm.levels);
        assert_eq!(all_firm.stress, mixed.stress);
        assert_eq!(all_firm.sliding, mixed.sliding);
        for png in [&mixed.levels, &mixed.stress, &mixed.sliding] {
            let img = image::load_from_memory(png).unwrap();
            assert_eq!((img.width(), img.height()), (2 * 420 + 150, 620));
        }
        // Sliding of 3 mm on a 10 mm scale is one colour everywhere on the garment.
        let expected = colour_of(0.3);
        assert!(shade_count(&mixed.sliding, expected) > 2000);
        // Outside Ω the garment is grey.
        let outside = vec![false; garment.len()];
        let grey = ElasticScene {
            sliding_region: &outside,
            ..scene(&firm)
        }
        .render()
        .unwrap();
        assert!(shade_count(&grey.sliding, expected) < shade_count(&mixed.sliding, expected) / 4);
    }
}
