//! Inverse design of distributed elasticity for a body motion (paper §3.1, Figs. 5(b), 13, 16):
//! the greedy loop of [`greedy`] with the cloth simulation of [`crate::sim`] as its evaluation.
//!
//! A pure stage between the field on the cut garment M (which gives each triangle's course and
//! wale directions) and compensation: the garment as worn (a tube with its seam closed), the
//! frames, the body motion and the pattern library's `membrane` constants per level go in; the
//! material level of every triangle and the record of every simulation come out. It reads no
//! clock: the pipeline passes one in for the `seconds` of the report.

pub mod greedy;

use nalgebra::Vector3;
use serde::Serialize;

use crate::body::BodyTrack;
use crate::field::Frame;
use crate::material::Membrane;
use crate::mesh::{Adjacency, MeshError, TriMesh, NO_FACE};
use crate::progress::Progress;
use crate::sim::{self, SimError, SimGarment, SimResult, SimSettings, SimStats};
use greedy::{triangles_per_level, Evaluation, Greedy, GreedyRun, Label, Stop};

/// Errors of the inverse design.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum ElasticError {
    // The simulator's sentence is part of this one (not a `#[source]`): one-line reports
    // (error.txt, the daemon's job error) carry it, and miette does not print it twice.
    #[error("simulating the {label} distribution: {error}")]
    #[diagnostic(help("{help}"))]
    Simulation {
        label: String,
        error: SimError,
        help: String,
    },

    #[error("the inverse design was cancelled")]
    #[diagnostic(help("the job was cancelled while it was being simulated; nothing was written"))]
    Cancelled,

    #[error("the garment has {triangles} triangles but {frames} course/wale frames")]
    #[diagnostic(help("this is a bug in knitd: the field and the garment disagree"))]
    FrameCount { triangles: usize, frames: usize },

    #[error(transparent)]
    #[diagnostic(transparent)]
    Mesh(#[from] MeshError),
}

/// What the inverse design needs.
#[derive(Debug, Clone)]
pub struct ElasticInput<'a> {
    /// The garment as worn (a tube with its seam closed), pose 0.
    pub worn: &'a TriMesh,
    /// Per triangle, the course/wale frame from the field on the cut garment (same triangles).
    pub frames: &'a [Frame],
    /// Per triangle, the level fixed by `[material]` (`None`: chosen here).
    pub fixed_levels: &'a [Option<u8>],
    /// The membrane constants of each level's pattern (index = level).
    pub membranes: [Membrane; 3],
    pub body: &'a BodyTrack,
    /// Simulation settings; `keep_poses` is managed here.
    pub settings: SimSettings,
    /// d̄ (mm).
    pub max_sliding_mm: f64,
    pub max_iterations: u32,
}

/// The figures of one simulation in `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimFigures {
    pub sigma_max_kpa: f64,
    pub sigma_p99_kpa: f64,
    pub d_max_mm: f64,
    /// Wall-clock seconds of the simulation (varies between runs, like `timings`).
    pub seconds: f64,
    pub solver: SimStats,
}

/// One greedy iteration in `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IterationFigures {
    #[serde(flatten)]
    pub figures: SimFigures,
    /// Triangles at level 0 (firm), 1 (medium), 2 (soft).
    pub triangles_per_level: [usize; 3],
}

/// The `elastic` section of `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ElasticReport {
    /// d̄ (mm).
    pub max_sliding_mm: f64,
    pub all_firm: SimFigures,
    pub all_soft: SimFigures,
    /// Iteration 0 is the all-firm start (the all-firm simulation, not repeated).
    pub iterations: Vec<IterationFigures>,
    /// Index into `iterations` of the distribution kept.
    pub chosen: usize,
    /// Why the loop stopped.
    pub stop: Stop,
    /// Whether the kept distribution's d_max is within d̄ (false only when all-firm exceeds it).
    pub met_limit: bool,
    /// Triangles whose level a `[material]` region fixed.
    pub fixed_triangles: usize,
}

/// What the inverse design produced.
#[derive(Debug, Clone)]
pub struct ElasticOutcome {
    /// The kept material level of every triangle.
    pub levels: Vec<u8>,
    pub report: ElasticReport,
    /// The kept distribution's simulation, with a snapshot of every pose.
    pub chosen: SimResult,
    /// All-firm's σ_max (kPa): the top of the stress pictures' scale, as in Fig. 13.
    pub all_firm_sigma_max_kpa: f64,
}

/// Per triangle, the unit course direction of its frame.
fn course_directions(frames: &[Frame]) -> Vec<Vector3<f64>> {
    frames.iter().map(|f| f.course).collect()
}

/// Per triangle, the triangles that share an edge with it.
pub fn triangle_neighbours(mesh: &TriMesh) -> Result<Vec<Vec<u32>>, MeshError> {
    let adjacency = Adjacency::new(mesh)?;
    let mut neighbours = vec![Vec::new(); mesh.triangle_count()];
    for faces in &adjacency.edge_faces {
        if faces[1] != NO_FACE {
            neighbours[faces[0] as usize].push(faces[1]);
            neighbours[faces[1] as usize].push(faces[0]);
        }
    }
    for list in &mut neighbours {
        list.sort_unstable();
    }
    Ok(neighbours)
}

/// Renames the simulator's stage after the distribution it simulates ("simulate all-firm",
/// "simulate iteration 3 of at most 12"), so the terminal bar and the daemon's job progress say
/// which simulation runs; its units are the body poses.
struct SimulationProgress<'p> {
    inner: &'p dyn Progress,
    name: String,
}

impl Progress for SimulationProgress<'_> {
    fn stage(&self, _name: &str, total: u64) {
        self.inner.stage(&self.name, total);
    }
    fn advance(&self, done: u64) {
        self.inner.advance(done);
    }
    fn finish_stage(&self, _name: &str, seconds: f64) {
        self.inner.finish_stage(&self.name, seconds);
    }
    fn cancelled(&self) -> bool {
        self.inner.cancelled()
    }
}

/// The simulator's signature ([`sim::simulate`]).
pub type Simulator<'a> = dyn Fn(&SimGarment, &BodyTrack, &SimSettings, &dyn Progress) -> Result<SimResult, SimError>
    + 'a;

/// Runs the inverse design with the cloth simulator. `clock()` returns seconds from any fixed
/// origin (the pipeline's monotonic clock); only differences are used.
pub fn inverse_design(
    input: &ElasticInput<'_>,
    clock: &dyn Fn() -> f64,
    progress: &dyn Progress,
) -> Result<ElasticOutcome, ElasticError> {
    inverse_design_with(input, clock, progress, &sim::simulate)
}

/// [`inverse_design`] with the simulation passed in (the unit tests check the bookkeeping with a
/// stand-in whose answers are known).
pub fn inverse_design_with(
    input: &ElasticInput<'_>,
    clock: &dyn Fn() -> f64,
    progress: &dyn Progress,
    simulate: &Simulator<'_>,
) -> Result<ElasticOutcome, ElasticError> {
    let triangles = input.worn.triangle_count();
    if input.frames.len() != triangles {
        return Err(ElasticError::FrameCount {
            triangles,
            frames: input.frames.len(),
        });
    }
    let neighbours = triangle_neighbours(input.worn)?;
    let greedy = Greedy {
        neighbours: &neighbours,
        fixed: input.fixed_levels,
        max_sliding_mm: input.max_sliding_mm,
        max_iterations: input.max_iterations,
    };
    let course_direction = course_directions(input.frames);
    // Pose snapshots are only needed for the kept distribution, which is all-firm, the last
    // iteration or the one before it: keep those (by evaluation number: 0 all-firm, 1 all-soft,
    // i + 1 iteration i) and drop the others' snapshots.
    let mut snapshots: Vec<(usize, SimResult)> = Vec::new();
    let mut evaluations = 0usize;
    let run: GreedyRun<SimResult> = greedy.run(|levels, label| {
        let number = evaluations;
        evaluations += 1;
        if progress.cancelled() {
            return Err(ElasticError::Cancelled);
        }
        let garment = SimGarment {
            rest: input.worn.clone(),
            course_direction: course_direction.clone(),
            membrane: levels
                .iter()
                .map(|&l| input.membranes[(l as usize).min(2)])
                .collect(),
        };
        let settings = SimSettings {
            keep_poses: label != Label::AllSoft,
            ..input.settings.clone()
        };
        let labelled = SimulationProgress {
            inner: progress,
            name: format!("simulate {label}"),
        };
        let start = clock();
        let mut result = simulate(&garment, input.body, &settings, &labelled).map_err(
            |source| match source {
                SimError::Cancelled => ElasticError::Cancelled,
                error => {
                    use miette::Diagnostic as _;
                    let help = error.help().map(|h| h.to_string()).unwrap_or_default();
                    ElasticError::Simulation {
                        label: label.to_string(),
                        error,
                        help,
                    }
                }
            },
        )?;
        let seconds = clock() - start;
        tracing::info!(
            %label,
            sigma_max_kpa = result.sigma_max_kpa,
            d_max_mm = result.d_max_mm,
            seconds,
            "simulated"
        );
        if settings.keep_poses {
            snapshots.push((number, result.clone()));
            snapshots.retain(|(n, _)| *n == 0 || *n + 1 >= number);
            result.poses = Vec::new();
        }
        Ok(Evaluation {
            sigma_max_kpa: result.sigma_max_kpa,
            sigma_p99_kpa: result.sigma_p99_kpa,
            d_max_mm: result.d_max_mm,
            triangle_sigma_kpa: result.triangle_sigma_max_kpa.clone(),
            seconds,
            detail: result,
        })
    })?;
    let chosen_number = if run.chosen == 0 { 0 } else { run.chosen + 1 };
    let chosen = snapshots
        .into_iter()
        .find(|(n, _)| *n == chosen_number)
        .map(|(_, r)| r)
        .unwrap_or_else(|| run.iterations[run.chosen].evaluation.detail.clone());
    let figures = |e: &Evaluation<SimResult>| SimFigures {
        sigma_max_kpa: e.sigma_max_kpa,
        sigma_p99_kpa: e.sigma_p99_kpa,
        d_max_mm: e.d_max_mm,
        seconds: e.seconds,
        solver: e.detail.stats,
    };
    let report = ElasticReport {
        max_sliding_mm: input.max_sliding_mm,
        all_firm: figures(&run.all_firm),
        all_soft: figures(&run.all_soft),
        iterations: run
            .iterations
            .iter()
            .map(|step| IterationFigures {
                figures: figures(&step.evaluation),
                triangles_per_level: triangles_per_level(&step.levels),
            })
            .collect(),
        chosen: run.chosen,
        stop: run.stop,
        met_limit: run.met_limit(input.max_sliding_mm),
        fixed_triangles: input.fixed_levels.iter().filter(|f| f.is_some()).count(),
    };
    Ok(ElasticOutcome {
        levels: run.iterations[run.chosen].levels.clone(),
        report,
        chosen,
        all_firm_sigma_max_kpa: run.all_firm.sigma_max_kpa,
    })
}

#[cfg(test)]
mod tests;
