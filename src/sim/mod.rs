//! Cloth simulation of a knitted garment on a moving body (paper §3.1 and §6.3).
//!
//! The inverse design of distributed elasticity evaluates a garment under a body motion by the
//! largest stress σ_max over all triangles and time steps and the largest sliding d_max of the
//! garment over the body inside a region Ω. This module computes both with an energy-based
//! finite-element model (docs/simulation.md has the equations, units and validation):
//! a per-triangle orthotropic St. Venant–Kirchhoff membrane in the course/wale frame, weak
//! dihedral bending, lumped mass, penalty contact with the moving body surface and lagged Coulomb
//! friction, integrated by implicit Euler with a projected Newton solver on a sparse SPD system.
//!
//! A pure stage: data in, data out. No files, no clock, no randomness, no threads: the same
//! inputs give the same bits.
//!
//! Units at the interface: millimetres, seconds, kilopascals (stress through the thickness);
//! membrane constants as the pattern library gives them (N/m, mm, kg/m³).

use nalgebra::Vector3;

use crate::body::BodyTrack;
use crate::material::Membrane;
use crate::mesh::TriMesh;
use crate::progress::Progress;

mod bending;
mod contact;
pub mod error;
mod integrator;
mod linear;
mod orthotropic;
mod run;
pub mod scenes;
mod surface;
#[cfg(test)]
mod uniaxial_tests;

pub use error::SimError;

/// The largest garment the simulator accepts (a bound on memory and time).
pub const MAX_TRIANGLES: usize = 400_000;
/// The largest number of time steps of one simulation (poses × steps per pose + settling).
pub const MAX_STEPS: u64 = 100_000;

/// The garment to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct SimGarment {
    /// The garment as worn in pose 0, in mm: both its stress-free reference shape and its
    /// starting position. A tube has its seam closed (one connected surface). It should lie
    /// outside the body by about [`SimSettings::contact_thickness_mm`] plus its ease.
    pub rest: TriMesh,
    /// Per triangle: the unit course direction (∇F/|∇F|) in the triangle's plane; the wale
    /// direction is `normal × course`.
    pub course_direction: Vec<Vector3<f64>>,
    /// Per triangle: the membrane constants of its material level's pattern.
    pub membrane: Vec<Membrane>,
}

/// How to simulate. `SimSettings::default()` documents every default.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    /// Coulomb friction coefficient μ between garment and body. Default 0.3 (ARCSim's default,
    /// the paper calibrated theirs by a ball-draping experiment).
    pub friction: f64,
    /// Contact thickness d̂ in mm: the garment is pushed out to this distance from the body
    /// surface. Default 1.0 mm.
    pub contact_thickness_mm: f64,
    /// Penalty contact stiffness: contact pressure in kPa per mm of penetration into the
    /// thickness. Default 10 kPa/mm (a 1 kPa garment pressure sinks 0.1 mm into d̂).
    pub contact_stiffness_kpa_per_mm: f64,
    /// Sliding speed in mm/s below which friction sticks (the regularisation ε_v of the smooth
    /// Coulomb law): a stuck vertex creeps at most ε_v·h per step. Default 1 mm/s.
    pub stick_speed_mm_per_s: f64,
    /// Bending rigidity B of the fabric in N·mm (moment per unit length per unit curvature).
    /// Weak: it keeps the solve stable and does not carry the stress. Default 1e-3 N·mm.
    pub bending_rigidity_n_mm: f64,
    /// Gravity in m/s² in the body's coordinates. Default (0, 0, −9.81) for a z-up body.
    pub gravity_m_per_s2: Vector3<f64>,
    /// Implicit Euler steps between two consecutive body poses. Default 2.
    pub steps_per_pose: u32,
    /// Steps with the body held in pose 0 before the motion starts, so the garment settles
    /// onto the body; each as long as one step of the first pose interval. Sliding anchors
    /// are taken after settling. Default 10.
    pub settle_steps: u32,
    /// Per garment vertex: whether it is in the sliding region Ω. Empty means every vertex.
    pub sliding_region: Vec<bool>,
    /// Keep a snapshot (positions, stress, sliding) of every pose in [`SimResult::poses`].
    /// Default false.
    pub keep_poses: bool,
    /// Newton converges when its step moves no vertex by more than this, in mm. Default 0.01
    /// (in tension Newton converges quadratically, so the stressed regions are far more
    /// accurate than this; the slowest are soft wrinkling regions).
    pub newton_tolerance_mm: f64,
    /// Newton iterations allowed per time step before [`SimError::NoConvergence`]. Default 200.
    pub max_newton_iterations: u32,
}

impl Default for SimSettings {
    fn default() -> Self {
        SimSettings {
            friction: 0.3,
            contact_thickness_mm: 1.0,
            contact_stiffness_kpa_per_mm: 10.0,
            stick_speed_mm_per_s: 1.0,
            bending_rigidity_n_mm: 1e-3,
            gravity_m_per_s2: Vector3::new(0.0, 0.0, -9.81),
            steps_per_pose: 2,
            settle_steps: 10,
            sliding_region: Vec::new(),
            keep_poses: false,
            newton_tolerance_mm: 0.01,
            max_newton_iterations: 200,
        }
    }
}

/// The garment in one body pose (kept when [`SimSettings::keep_poses`] is set).
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSnapshot {
    /// Index of the body pose (keyframe).
    pub pose: usize,
    /// Time of the pose in s.
    pub time_s: f64,
    /// Garment vertex positions in mm.
    pub positions_mm: Vec<Vector3<f64>>,
    /// Per triangle: maximum principal Cauchy stress in kPa at this pose.
    pub triangle_stress_kpa: Vec<f64>,
    /// Per vertex: tangential distance in mm to the body point it was anchored to at t = 0.
    pub vertex_sliding_mm: Vec<f64>,
}

/// Solver statistics of one simulation.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct SimStats {
    /// Time steps taken during the motion (poses − 1) × steps per pose.
    pub steps: u64,
    /// Settling steps taken before the motion.
    pub settle_steps: u64,
    /// Newton iterations over all steps.
    pub newton_iterations: u64,
    /// Sparse Cholesky factorisations and solves.
    pub linear_solves: u64,
    /// The largest final Newton step (mm) over all time steps: every step converged below it.
    pub max_final_step_mm: f64,
    /// The final Newton step (mm) of the last time step.
    pub last_final_step_mm: f64,
    /// The deepest penetration into the contact thickness seen at the end of a step, in mm.
    pub max_penetration_mm: f64,
}

/// What a simulation measured.
#[derive(Debug, Clone, PartialEq)]
pub struct SimResult {
    /// σ_max: the largest maximum principal Cauchy stress over all triangles and steps, kPa
    /// (membrane stress in N/m divided by the triangle's fabric thickness).
    pub sigma_max_kpa: f64,
    /// The 99th percentile over triangles of each triangle's largest stress over time, kPa.
    pub sigma_p99_kpa: f64,
    /// The triangle where σ_max occurred.
    pub sigma_max_triangle: usize,
    /// d_max: the largest sliding over the region Ω and all steps, mm.
    pub d_max_mm: f64,
    /// The vertex where d_max occurred.
    pub d_max_vertex: usize,
    /// Per triangle: its largest stress over time, kPa.
    pub triangle_sigma_max_kpa: Vec<f64>,
    /// Per vertex: its largest sliding over time, mm (all vertices, not only Ω).
    pub vertex_sliding_max_mm: Vec<f64>,
    /// One snapshot per body pose when [`SimSettings::keep_poses`] is set, else empty.
    pub poses: Vec<PoseSnapshot>,
    pub stats: SimStats,
}

/// Simulate `garment` on `body` through its motion.
///
/// Reports the stage `"simulate"` to `progress` with one unit per body pose, and stops with
/// [`SimError::Cancelled`] between steps when `progress.cancelled()`.
pub fn simulate(
    garment: &SimGarment,
    body: &BodyTrack,
    settings: &SimSettings,
    progress: &dyn Progress,
) -> Result<SimResult, SimError> {
    body.validate().map_err(|e| SimError::BadBody {
        reason: e.to_string(),
    })?;
    let keyframes = run::Keyframes {
        triangles: body.triangles.clone(),
        times: body.times.clone(),
        positions: body
            .frames
            .iter()
            .map(|frame| frame.iter().map(|p| p * 1e-3).collect())
            .collect(),
    };
    run::run(garment, &keyframes, settings, progress)
}
