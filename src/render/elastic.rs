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
    /// The pose shown next to pose 0: the one where the garment's largest stress is highest
    /// (the first such; the last pose when no snapshot was kept).
    fn demanding_pose(&self) -> (usize, &[Vector3<f64>]) {
        let mut best: Option<(f64, usize)> = None;
        for (k, snapshot) in self.result.poses.iter().enumerate() {
            let top = snapshot
                .triangle_stress_kpa
                .iter()
                .copied()
                .fold(0.0, f64::max);
            if best.is_none_or(|(b, _)| top > b) {
                best = Some((top, k));
            }
        }
        match best {
            Some((_, k)) => (
                self.result.poses[k].pose,
                &self.result.poses[k].positions_mm,
            ),
            None => (0, self.rest_positions),
        }
    }

    fn camera(&self, moved: &[Vector3<f64>]) -> Camera {
        let extent = |axis: usize| {
            let (lo, hi) = self
                .rest_positions
                .iter()
                .chain(moved)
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

    fn panels<'b>(&'b self, colouring: Colouring<'b>) -> Vec<Panel<'b>> {
        let (pose, moved) = self.demanding_pose();
        let body_at = |k: usize| self.body.frames.get(k).map(|f| f.as_slice()).unwrap_or(&[]);
        [(0, self.rest_positions), (pose, moved)]
            .into_iter()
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
        let (_, moved) = self.demanding_pose();
        let camera = self.camera(moved);

        let level_colours: Vec<Rgb<u8>> = self
            .levels
            .iter()
            .map(|&l| LEVEL_COLOURS[(l as usize).min(2)])
            .collect();
        let levels = scene_png(
            &self.panels(Colouring::PerFace(&level_colours)),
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
            &self.panels(Colouring::PerFace(&stress_colours)),
            camera,
            &Legend::Scale {
                title: "kPa".into(),
                min_label: "0".into(),
                max_label: format!("{:.2}", self.stress_scale_kpa),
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
            &self.panels(Colouring::PerVertex(&sliding_colours)),
            camera,
            &Legend::Scale {
                title: "mm".into(),
                min_label: "0".into(),
                max_label: format!("{:.1}", self.max_sliding_mm),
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
