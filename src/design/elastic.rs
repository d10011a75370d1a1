//! `[elastic]` of `design.toml`: the body motion the garment is designed for and the settings
//! of the inverse design of distributed elasticity (paper §3.1). Parsed and checked here; the
//! body (built in, or a mesh sequence read from the bundle) becomes a [`BodyTrack`].

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::error::DesignError;
use super::garment::invalid;
use super::material::{covered_triangles, MaterialSpec, Region};
use crate::body::builtin::{
    BuiltinBody, Motion, ELBOW_FLEXION_DEG, HIP_FLEXION_DEG, KNEE_FLEXION_DEG,
    SHOULDER_ABDUCTION_DEG,
};
use crate::body::BodyTrack;
use crate::mesh::TriMesh;

/// Largest sliding threshold d̄ accepted (mm): beyond it nothing would ever stop the loop.
const MAX_SLIDING_LIMIT_MM: f64 = 1000.0;
/// Most greedy iterations a design may ask for (each is one simulation).
pub const MAX_ITERATIONS: u32 = 100;
/// Most implicit-Euler steps of one simulation (poses × steps per pose + settling).
pub const MAX_STEPS: u64 = 100_000;

/// The raw `[elastic]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ElasticFile {
    body: BodyFile,
    /// d̄: the largest sliding allowed in Ω (mm).
    max_sliding_mm: f64,
    #[serde(default)]
    sliding_region: Vec<Region>,
    #[serde(default = "default_friction")]
    friction: f64,
    #[serde(default = "default_contact_thickness")]
    contact_thickness_mm: f64,
    #[serde(default)]
    ease_mm: f64,
    #[serde(default = "default_steps_per_pose")]
    steps_per_pose: u32,
    #[serde(default = "default_settle_steps")]
    settle_steps: u32,
    #[serde(default = "default_gravity")]
    gravity_m_per_s2: [f64; 3],
    #[serde(default = "default_max_iterations")]
    max_iterations: u32,
    #[serde(default)]
    write_poses: bool,
}

fn default_friction() -> f64 {
    0.3
}
fn default_contact_thickness() -> f64 {
    1.0
}
fn default_steps_per_pose() -> u32 {
    2
}
fn default_settle_steps() -> u32 {
    10
}
fn default_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}
fn default_max_iterations() -> u32 {
    12
}

/// The raw `[elastic.body]` table: a built-in motion or a mesh sequence.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct BodyFile {
    builtin: Option<String>,
    frames: Option<String>,
    fps: Option<f64>,
    poses: Option<usize>,
    duration_s: Option<f64>,
    hip_flexion_deg: Option<f64>,
    knee_flexion_deg: Option<f64>,
    shoulder_abduction_deg: Option<f64>,
    elbow_flexion_deg: Option<f64>,
}

/// Where the body comes from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum BodySource {
    Builtin(BuiltinBody),
    /// A folder of OBJ frames (one topology) played at `fps`.
    Sequence {
        folder: PathBuf,
        frames: usize,
        fps: f64,
    },
}

/// A checked `[elastic]`: everything the inverse design needs.
#[derive(Debug, Clone)]
pub struct ElasticDesign {
    pub body: BodySource,
    /// The body through its motion.
    pub track: BodyTrack,
    /// d̄ (mm).
    pub max_sliding_mm: f64,
    /// Per vertex of the worn garment: whether it is in the sliding region Ω.
    pub sliding_region: Vec<bool>,
    pub friction: f64,
    pub contact_thickness_mm: f64,
    /// The gap between the garment and the skin in pose 0 beyond the contact thickness (mm).
    pub ease_mm: f64,
    pub steps_per_pose: u32,
    pub settle_steps: u32,
    pub gravity_m_per_s2: Vector3<f64>,
    /// Cap on the greedy iterations (simulations after the two references).
    pub max_iterations: u32,
    /// Write the simulated garment of the chosen distribution per pose as PLY.
    pub write_poses: bool,
    /// Per triangle: the level a `[material]` region fixes (`None`: the inverse design chooses).
    pub fixed_levels: Vec<Option<u8>>,
}

impl ElasticFile {
    /// The built-in body, when `[elastic.body]` names one (needed before the garment is
    /// built, for `shape = "fitted"`).
    pub(super) fn builtin_body(&self, path: &Path) -> Result<Option<BuiltinBody>, DesignError> {
        let b = &self.body;
        let Some(name) = &b.builtin else {
            return Ok(None);
        };
        if b.frames.is_some() || b.fps.is_some() {
            return Err(invalid(
                path,
                "elastic.body",
                "both a built-in body and a mesh sequence",
                "give either `builtin = \"leg-squat\"` (or \"arm-raise\") or `frames = \"folder\"` with `fps`",
            ));
        }
        let (motion, foreign) = match name.as_str() {
            "leg-squat" => (
                Motion::LegSquat {
                    hip_flexion_deg: b.hip_flexion_deg.unwrap_or(HIP_FLEXION_DEG),
                    knee_flexion_deg: b.knee_flexion_deg.unwrap_or(KNEE_FLEXION_DEG),
                },
                [
                    ("shoulder_abduction_deg", b.shoulder_abduction_deg),
                    ("elbow_flexion_deg", b.elbow_flexion_deg),
                ],
            ),
            "arm-raise" => (
                Motion::ArmRaise {
                    shoulder_abduction_deg: b
                        .shoulder_abduction_deg
                        .unwrap_or(SHOULDER_ABDUCTION_DEG),
                    elbow_flexion_deg: b.elbow_flexion_deg.unwrap_or(ELBOW_FLEXION_DEG),
                },
                [
                    ("hip_flexion_deg", b.hip_flexion_deg),
                    ("knee_flexion_deg", b.knee_flexion_deg),
                ],
            ),
            other => {
                return Err(invalid(
                    path,
                    "elastic.body.builtin",
                    &format!("{other:?}, not a built-in body"),
                    "the built-in bodies are \"leg-squat\" and \"arm-raise\"",
                ))
            }
        };
        if let Some((key, _)) = foreign.iter().find(|(_, v)| v.is_some()) {
            return Err(invalid(
                path,
                &format!("elastic.body.{key}"),
                &format!("not a joint of the {name} body"),
                "leg-squat takes hip_flexion_deg and knee_flexion_deg; arm-raise takes shoulder_abduction_deg and elbow_flexion_deg",
            ));
        }
        let body = BuiltinBody {
            motion,
            poses: b.poses.unwrap_or(24),
            duration_s: b.duration_s.unwrap_or(2.0),
        };
        body.validate().map_err(|e| {
            use miette::Diagnostic as _;
            let help = e.help().map(|h| h.to_string()).unwrap_or_default();
            invalid(path, "elastic.body", &e.to_string(), &help)
        })?;
        Ok(Some(body))
    }

    /// The offset of a fitted garment from the skin: contact thickness plus ease.
    pub(super) fn fit_offset_mm(&self) -> f64 {
        self.contact_thickness_mm + self.ease_mm
    }

    /// Checks the numbers of `[elastic]` (before the garment is built: a fitted garment uses
    /// the contact thickness and the ease).
    pub(super) fn check_values(&self, path: &Path) -> Result<(), DesignError> {
        if self.body.builtin.is_none() && self.body.frames.is_none() {
            return Err(invalid(
                path,
                "elastic.body",
                "missing a body",
                "give `builtin = \"leg-squat\"` (or \"arm-raise\"), or `frames = \"folder\"` (OBJ frames) with `fps`",
            ));
        }
        let bounded = |key: &str, value: f64, lo: f64, hi: f64, help: &str| {
            if value.is_finite() && value >= lo && value <= hi {
                Ok(())
            } else {
                Err(invalid(
                    path,
                    &format!("elastic.{key}"),
                    &format!("{value}, outside {lo} to {hi}"),
                    help,
                ))
            }
        };
        bounded(
            "max_sliding_mm",
            self.max_sliding_mm,
            f64::MIN_POSITIVE,
            MAX_SLIDING_LIMIT_MM,
            "d̄ is the largest sliding of the garment over the skin allowed in the sliding region, in mm (the paper's leggings: 22)",
        )?;
        bounded(
            "friction",
            self.friction,
            0.0,
            5.0,
            "the Coulomb friction coefficient between fabric and skin, typically 0.2 to 0.6",
        )?;
        bounded(
            "contact_thickness_mm",
            self.contact_thickness_mm,
            1e-3,
            50.0,
            "the distance the garment keeps from the skin, a few mm at most",
        )?;
        bounded(
            "ease_mm",
            self.ease_mm,
            -50.0,
            200.0,
            "the gap between the garment's stress-free shape and the skin beyond the contact thickness, in mm: 0 for a garment that just touches, negative for a tight garment knitted smaller than the body (it is stretched on and presses on the skin)",
        )?;
        bounded(
            "steps_per_pose",
            self.steps_per_pose as f64,
            1.0,
            100.0,
            "implicit Euler steps between two poses, 1 to 100",
        )?;
        bounded(
            "settle_steps",
            self.settle_steps as f64,
            0.0,
            10_000.0,
            "steps in pose 0 before the motion starts, 0 to 10000",
        )?;
        bounded(
            "max_iterations",
            self.max_iterations as f64,
            1.0,
            MAX_ITERATIONS as f64,
            "the cap on greedy iterations (one simulation each)",
        )?;
        let g = Vector3::from(self.gravity_m_per_s2);
        if !(g.iter().all(|c| c.is_finite()) && g.norm() <= 100.0) {
            return Err(invalid(
                path,
                "elastic.gravity_m_per_s2",
                &format!("{:?}, not a gravity", self.gravity_m_per_s2),
                "gravity in m/s² in the body's coordinates, e.g. [0, 0, -9.81] for a z-up body",
            ));
        }
        Ok(())
    }

    /// Checks every value and loads the body.
    pub(super) fn build(
        &self,
        path: &Path,
        dir: &Path,
        worn: &TriMesh,
        material: &MaterialSpec,
    ) -> Result<ElasticDesign, DesignError> {
        self.check_values(path)?;
        let g = Vector3::from(self.gravity_m_per_s2);
        if material.default_level != 0 {
            return Err(invalid(
                path,
                "material.default_level",
                &format!("{} together with [elastic]", material.default_level),
                "with [elastic] the inverse design chooses the level of every triangle no [[material.region]] covers; remove default_level",
            ));
        }
        let (body, track) = match self.builtin_body(path)? {
            Some(body) => {
                let track = body.track().map_err(|e| {
                    invalid(path, "elastic.body", &e.to_string(), "check [elastic.body]")
                })?;
                (BodySource::Builtin(body), track)
            }
            None => self.load_sequence(path, dir)?,
        };
        let poses = track.frames.len() as u64;
        let steps = poses.saturating_sub(1) * self.steps_per_pose as u64 + self.settle_steps as u64;
        if steps > MAX_STEPS {
            return Err(invalid(
                path,
                "elastic.steps_per_pose",
                &format!("{} with {poses} poses, which makes {steps} simulation steps", self.steps_per_pose),
                &format!("one simulation may take at most {MAX_STEPS} steps: use fewer poses or steps per pose"),
            ));
        }
        let region_error = |e: super::material::MaterialError| {
            use miette::Diagnostic as _;
            let help = e.help().map(|h| h.to_string()).unwrap_or_default();
            invalid(path, "elastic.sliding_region", &e.to_string(), &help)
        };
        for (k, r) in self.sliding_region.iter().enumerate() {
            r.validate("elastic.sliding_region", k + 1)
                .map_err(region_error)?;
        }
        let covered = covered_triangles(worn, "elastic.sliding_region", &self.sliding_region)
            .map_err(region_error)?;
        let mut sliding_region = vec![false; worn.vertex_count()];
        for (t, tri) in worn.triangles.iter().enumerate() {
            if covered[t] {
                for &v in tri {
                    sliding_region[v as usize] = true;
                }
            }
        }
        if !sliding_region.iter().any(|&v| v) {
            return Err(invalid(
                path,
                "elastic.sliding_region",
                "selecting no triangle of the garment",
                "the sliding region Ω selects triangles by centroid (sphere, box), index (faces) or OBJ group; check the coordinates are the garment's (mm)",
            ));
        }
        let fixed_levels = material.painted(worn).map_err(|e| {
            use miette::Diagnostic as _;
            let help = e.help().map(|h| h.to_string()).unwrap_or_default();
            invalid(path, "material", &e.to_string(), &help)
        })?;
        Ok(ElasticDesign {
            body,
            track,
            max_sliding_mm: self.max_sliding_mm,
            sliding_region,
            friction: self.friction,
            contact_thickness_mm: self.contact_thickness_mm,
            ease_mm: self.ease_mm,
            steps_per_pose: self.steps_per_pose,
            settle_steps: self.settle_steps,
            gravity_m_per_s2: g,
            max_iterations: self.max_iterations,
            write_poses: self.write_poses,
            fixed_levels,
        })
    }

    /// A mesh sequence: `frames` (a folder in the bundle) and `fps`.
    fn load_sequence(
        &self,
        path: &Path,
        dir: &Path,
    ) -> Result<(BodySource, BodyTrack), DesignError> {
        let b = &self.body;
        let Some(folder) = &b.frames else {
            return Err(invalid(
                path,
                "elastic.body",
                "missing a body",
                "give `builtin = \"leg-squat\"` (or \"arm-raise\"), or `frames = \"folder\"` (OBJ frames) with `fps`",
            ));
        };
        for (key, given) in [
            ("poses", b.poses.is_some()),
            ("duration_s", b.duration_s.is_some()),
            ("hip_flexion_deg", b.hip_flexion_deg.is_some()),
            ("knee_flexion_deg", b.knee_flexion_deg.is_some()),
            ("shoulder_abduction_deg", b.shoulder_abduction_deg.is_some()),
            ("elbow_flexion_deg", b.elbow_flexion_deg.is_some()),
        ] {
            if given {
                return Err(invalid(
                    path,
                    &format!("elastic.body.{key}"),
                    "given for a mesh sequence",
                    "a mesh sequence has as many poses as OBJ frames, timed by `fps`; the other keys are for built-in bodies",
                ));
            }
        }
        let Some(fps) = b.fps else {
            return Err(invalid(
                path,
                "elastic.body.fps",
                "missing",
                "a mesh sequence needs its frame rate, e.g. `fps = 30.0`",
            ));
        };
        if !(fps.is_finite() && fps > 0.0 && fps <= 1000.0) {
            return Err(invalid(
                path,
                "elastic.body.fps",
                &format!("{fps}, outside 0 to 1000 frames per second"),
                "the frame rate of the OBJ sequence, e.g. 30.0",
            ));
        }
        let (folder_path, track) = super::body::read_sequence(path, dir, folder, fps)?;
        let frames = track.frames.len();
        Ok((
            BodySource::Sequence {
                folder: folder_path,
                frames,
                fps,
            },
            track,
        ))
    }
}
