//! `SimError`: everything that can stop a cloth simulation, each with what to do about it.

use miette::Diagnostic;
use thiserror::Error;

/// Errors of the cloth simulator.
#[derive(Debug, Error, Diagnostic)]
pub enum SimError {
    #[error("the garment has {found} {what}, but {expected} were given for it")]
    #[diagnostic(
        code(knitd::sim::length_mismatch),
        help("give one course direction and one membrane per triangle, one sliding-region flag per vertex (or none for all vertices)")
    )]
    LengthMismatch {
        what: &'static str,
        expected: usize,
        found: usize,
    },

    #[error("the garment has {triangles} triangles, more than the simulator's limit of {limit}")]
    #[diagnostic(
        code(knitd::sim::too_large),
        help("coarsen the garment mesh (the paper's leggings have about 16k triangles)")
    )]
    TooLarge { triangles: usize, limit: usize },

    #[error("the simulation would take {steps} time steps, more than the limit of {limit}")]
    #[diagnostic(
        code(knitd::sim::too_many_steps),
        help("use fewer poses or fewer steps per pose ([elastic] steps_per_pose)")
    )]
    TooManySteps { steps: u64, limit: u64 },

    #[error("the garment is empty (no triangles)")]
    #[diagnostic(
        code(knitd::sim::empty_garment),
        help("the simulator needs the garment mesh as worn in pose 0")
    )]
    EmptyGarment,

    #[error("garment vertex {vertex} has a non-finite position")]
    #[diagnostic(
        code(knitd::sim::non_finite_garment),
        help("the garment mesh is corrupt; check it with `knitd shape` or re-export it")
    )]
    NonFiniteGarment { vertex: usize },

    #[error("garment triangle {triangle} refers to vertex {vertex}, but the mesh has {vertices} vertices")]
    #[diagnostic(
        code(knitd::sim::bad_index),
        help("the garment mesh is corrupt; check it with `knitd shape` or re-export it")
    )]
    BadIndex {
        triangle: usize,
        vertex: u32,
        vertices: usize,
    },

    #[error(
        "garment triangle {triangle} has a rest area of {area_mm2:e} mm², too small to simulate"
    )]
    #[diagnostic(
        code(knitd::sim::degenerate_triangle),
        help("remove zero-area (sliver) triangles from the garment mesh, e.g. by remeshing it")
    )]
    DegenerateTriangle { triangle: usize, area_mm2: f64 },

    #[error("garment triangle {triangle}: its course direction {direction} is not a unit vector in the triangle's plane")]
    #[diagnostic(
        code(knitd::sim::bad_course_direction),
        help(
            "pass the course frame of the field stage (field::frames::triangle_frames(..).course)"
        )
    )]
    BadCourseDirection { triangle: usize, direction: String },

    #[error("garment triangle {triangle}: membrane {field} = {value} is not allowed ({why})")]
    #[diagnostic(
        code(knitd::sim::bad_membrane),
        help("membrane constants come from the pattern library (config/patterns.toml); moduli, thickness and density must be positive and ν₁₂·ν₂₁ < 1")
    )]
    BadMembrane {
        triangle: usize,
        field: &'static str,
        value: f64,
        why: &'static str,
    },

    #[error("simulation setting `{setting}` = {value} is not allowed: {why}")]
    #[diagnostic(
        code(knitd::sim::bad_setting),
        help("see docs/simulation.md for every setting, its unit and its default")
    )]
    BadSetting {
        setting: &'static str,
        value: String,
        why: &'static str,
    },

    #[error("the body motion cannot be simulated: {reason}")]
    #[diagnostic(
        code(knitd::sim::bad_body),
        help("the body needs at least one triangle, one pose, strictly increasing pose times and finite positions")
    )]
    BadBody { reason: String },

    #[error(
        "the Newton solve of time step {step} (t = {time_s:.4} s) did not converge in {iterations} iterations: the last step moved a vertex by {residual_mm:.3e} mm (tolerance {tolerance_mm:.1e} mm)"
    )]
    #[diagnostic(
        code(knitd::sim::no_convergence),
        help("take smaller time steps ([elastic] steps_per_pose), check the garment fits the body in pose 0 (no deep penetration), or raise the iteration limit")
    )]
    NoConvergence {
        step: u64,
        time_s: f64,
        iterations: u32,
        residual_mm: f64,
        tolerance_mm: f64,
    },

    #[error("time step {step} (t = {time_s:.4} s): the linear system is not positive definite ({detail})")]
    #[diagnostic(
        code(knitd::sim::linear_solve),
        help("this indicates non-finite positions (an exploded simulation): take smaller time steps or check the material constants")
    )]
    LinearSolve {
        step: u64,
        time_s: f64,
        detail: String,
    },

    #[error("the simulator is not implemented yet")]
    #[diagnostic(
        code(knitd::sim::not_yet),
        help("the interface is published so callers can be written against it; the physics lands next")
    )]
    NotYetImplemented,

    #[error("the simulation was cancelled")]
    #[diagnostic(
        code(knitd::sim::cancelled),
        help("nothing was kept; run it again to get the metrics")
    )]
    Cancelled,
}
