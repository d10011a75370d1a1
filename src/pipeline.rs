//! The design pipeline from a loaded design to a plan, and writing a plan folder.
//!
//! [`plan`] is the whole method of the paper for one design: geodesic field (with cuts),
//! stitch-size compensation, stitch mesh, knitting map, tiling, floats and the machine programs.
//! It does no IO; its only contact with the outside is the [`Progress`] it reports to and the
//! clock it reads for the `timings` section of the report. [`write_plan`] writes the result
//! atomically, file by file; [`plan_to_dir`] is load + plan + write, as the daemon runs it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use miette::Diagnostic;
use serde::Serialize;
use thiserror::Error;

use crate::compensate::{self, CompensateError, CompensateOptions, LevelCompensation};
use crate::courses::{self, CourseError, CourseParams, CourseReport};
use crate::design::elastic::{BodySource, ElasticDesign};
use crate::design::{self, Design, DesignError};
use crate::elastic::{self, ElasticError, ElasticInput, ElasticOutcome, ElasticReport};
use crate::field::FieldSource;
use crate::field::{self, CutReport, FieldError, PreparedField};
use crate::knitmap::{KnittingMap, StitchMesh};
use crate::machine::outputs::{self, OutputError, OutputFile};
use crate::machine::profile::{MachineCatalog, ProfileError};
use crate::material::{self, PatternError, PatternLibrary};
use crate::mesh::seam::{edges_nearest_seam, Seam, Segment};
use crate::mesh::{self, Adjacency, TriMesh};
use crate::progress::Progress;
use crate::render::elastic::ElasticScene;
use crate::render::{self, RenderError, RenderOptions};
use crate::sim::SimSettings;
use crate::stitch::{self, StitchError, StitchParams, StitchReport};
use crate::tiling::floats::{self, FloatReport};
use crate::tiling::{self, TilingError, TilingOptions, TilingReport};

/// The `format` tag of `report.json`.
pub const REPORT_FORMAT: &str = "knitd/report@1";

/// What the pipeline needs besides the design: the pattern library and the machine profiles.
#[derive(Debug, Clone)]
pub struct PlanConfig {
    pub patterns: PatternLibrary,
    pub machines: MachineCatalog,
}

impl PlanConfig {
    /// The bundled `config/patterns.toml` and `config/machines.toml`, or the files given.
    pub fn load(patterns: Option<&Path>, machines: Option<&Path>) -> Result<PlanConfig, PlanError> {
        let patterns = match patterns {
            Some(path) => {
                PatternLibrary::from_toml_str(&read_site_file(path)?, &path.display().to_string())?
            }
            None => PatternLibrary::bundled()?,
        };
        let machines = match machines {
            Some(path) => {
                MachineCatalog::from_toml(&read_site_file(path)?, &path.display().to_string())?
            }
            None => MachineCatalog::bundled(),
        };
        Ok(PlanConfig { patterns, machines })
    }

    /// The bundled configuration.
    pub fn bundled() -> Result<PlanConfig, PlanError> {
        PlanConfig::load(None, None)
    }
}

/// Largest site configuration file (`patterns.toml`, `machines.toml`) read.
const MAX_SITE_FILE_BYTES: u64 = 4 * 1024 * 1024;

/// Reads a site configuration file: a regular file, bounded in size (as design files are).
fn read_site_file(path: &Path) -> Result<String, PlanError> {
    crate::design::read_design_file(path, MAX_SITE_FILE_BYTES).map_err(|e| PlanError::ReadConfig {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    })
}

/// Errors of planning a design, one variant per stage.
#[derive(Debug, Error, Diagnostic)]
pub enum PlanError {
    #[error(transparent)]
    #[diagnostic(transparent)]
    Design(#[from] DesignError),

    #[error("cannot read {path}: {source}")]
    #[diagnostic(help("check the path given for the pattern library or machine profiles"))]
    ReadConfig {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error(transparent)]
    #[diagnostic(transparent)]
    Patterns(#[from] PatternError),

    #[error(transparent)]
    #[diagnostic(transparent)]
    Profiles(#[from] ProfileError),

    #[error("material distribution: {0}")]
    #[diagnostic(help("check the [material] regions of design.toml"))]
    Material(#[from] crate::design::material::MaterialError),

    #[error(transparent)]
    #[diagnostic(transparent)]
    Field(#[from] FieldError),

    #[error(transparent)]
    #[diagnostic(transparent)]
    Compensate(#[from] CompensateError),

    #[error(transparent)]
    #[diagnostic(transparent)]
    Stitch(#[from] StitchError),

    #[error(transparent)]
    #[diagnostic(transparent)]
    Courses(#[from] CourseError),

    #[error(transparent)]
    #[diagnostic(transparent)]
    Tiling(#[from] TilingError),

    #[error(transparent)]
    #[diagnostic(transparent)]
    Render(#[from] RenderError),

    #[error(transparent)]
    #[diagnostic(transparent)]
    Machine(#[from] OutputError),

    #[error(transparent)]
    #[diagnostic(transparent)]
    Elastic(#[from] ElasticError),

    #[error("the knitting map breaks an invariant: {0}")]
    #[diagnostic(help("this is a bug in knitd; please report it with the design attached"))]
    Invariant(String),

    #[error("cannot write the plan folder {path}: {source}")]
    #[diagnostic(help("check that the folder is writable and the disk is not full; files already there are untouched"))]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

impl PlanError {
    /// Whether planning stopped because the caller cancelled it (`Progress::cancelled`).
    pub fn is_cancelled(&self) -> bool {
        matches!(self, PlanError::Elastic(ElasticError::Cancelled))
    }

    /// The help text of this error (for `error.txt` and one-line reports).
    pub fn help_text(&self) -> String {
        self.help().map(|h| h.to_string()).unwrap_or_default()
    }
}

/// Settings of the surface stages (everything from the field to the floats).
#[derive(Debug, Clone)]
pub struct SurfaceParams {
    pub stitch: StitchParams,
    pub courses: CourseParams,
    /// The inverse geometry M̃, built when patterns' stitch sizes differ from the standard one
    /// and `compensate.enabled` (off: M̃ = M, for comparisons).
    pub compensate: CompensateOptions,
    pub tiling: TilingOptions,
    /// The longest float the target machines allow.
    pub max_float: u32,
    /// Tie long floats in at their middle (the report counts the changed stitches).
    pub break_long_floats: bool,
}

impl SurfaceParams {
    /// Defaults for stitch size `s_w × s_h` (mm) and a float limit: apex diffusion and
    /// compensation on, MST seams, long floats reported but not broken.
    pub fn new(stitch_width_mm: f64, stitch_height_mm: f64, max_float: u32) -> SurfaceParams {
        SurfaceParams {
            stitch: StitchParams::new(stitch_width_mm, stitch_height_mm),
            courses: CourseParams::default(),
            compensate: CompensateOptions::default(),
            tiling: TilingOptions::default(),
            max_float,
            break_long_floats: false,
        }
    }
}

/// What the surface stages produced.
#[derive(Debug, Clone)]
pub struct SurfacePlan {
    /// The material level of every garment triangle (painted, or chosen by the inverse design).
    pub triangle_levels: Vec<u8>,
    /// The inverse design, when the levels came from it.
    pub elastic: Option<ElasticOutcome>,
    /// The garment after the cuts that open closed isocurves, with its field F.
    pub field: PreparedField,
    /// The inverse geometry M̃ (connectivity of the cut garment; equal to it when no
    /// compensation was needed) and the field F̃ on it, which the stitch mesh is built on.
    pub mesh_tilde: TriMesh,
    pub distance_tilde: Vec<f64>,
    pub stitch_mesh: StitchMesh,
    /// The tiled knitting map.
    pub map: KnittingMap,
    pub course_report: CourseReport,
    /// Material level of every stitch, carried back from M̃.
    pub stitch_levels: Vec<u8>,
    pub report: SurfaceReport,
    /// Seconds per stage.
    pub timings: BTreeMap<String, f64>,
}

/// The statistics of the surface stages (the bulk of `report.json`).
#[derive(Debug, Clone, Serialize)]
pub struct SurfaceReport {
    pub cuts: Vec<CutReport>,
    /// The geodesic field on the cut garment: windows, merges, repairs, straight-line check.
    pub field: field::FieldReport,
    pub compensation: CompensationReport,
    pub stitch_mesh: StitchReport,
    pub knitting_map: CourseReport,
    /// Stitches per (area of M̃ / (s_w·s_h)): 1 for a perfect cover.
    pub stitch_count_ratio: f64,
    pub tiling: TilingReport,
    pub floats: FloatReport,
    /// Stitches whose yarn was changed to break long floats.
    pub float_breaks: usize,
    /// Stitches per material level (0 firm, 1 medium, 2 soft).
    pub stitches_per_level: Vec<usize>,
}

/// The compensation part of `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct CompensationReport {
    /// Whether M̃ was built (some pattern's stitch size is not the standard one).
    pub enabled: bool,
    /// Local/global iterations run.
    pub iterations: usize,
    /// The most one more iteration would move a vertex of M̃ (mm), and the tolerance it was
    /// held to (`tolerance` × the garment's bounding-box diagonal).
    pub residual_mm: f64,
    pub tolerance_mm: f64,
    /// Whether the residual reached the tolerance.
    pub converged: bool,
    /// Cuts added because F̃ on M̃ closed isocurves that F on M did not (the last entries of
    /// `cuts`).
    pub recuts: usize,
    /// Per material level: wanted and achieved scales, areas, pattern stitch sizes.
    pub per_level: Vec<LevelCompensation>,
}

/// Records each stage's seconds and tells the progress display.
struct StageClock<'p> {
    progress: &'p dyn Progress,
    timings: BTreeMap<String, f64>,
}

impl StageClock<'_> {
    fn run<T>(&mut self, name: &str, stage: impl FnOnce() -> T) -> T {
        let start = Instant::now();
        let out = stage();
        let seconds = start.elapsed().as_secs_f64();
        self.progress.finish_stage(name, seconds);
        *self.timings.entry(name.to_string()).or_default() += seconds;
        out
    }
}

/// How the material level of every triangle is chosen.
#[derive(Debug, Clone, Copy)]
pub enum LevelSource<'a> {
    /// Painted by the design (`[material]`), one level per triangle.
    Painted(&'a [u8]),
    /// Computed by the inverse design for a body motion (`[elastic]`) after the field, on the
    /// garment as worn (same triangles as the knitted garment).
    Elastic {
        worn: &'a TriMesh,
        design: &'a ElasticDesign,
    },
}

/// The surface stages on a garment: field (with cuts), compensation (M̃ and F̃), stitch mesh,
/// knitting map, levels carried back, tiling and floats.
pub fn plan_surface(
    garment: &TriMesh,
    source: &FieldSource,
    triangle_levels: &[u8],
    library: &PatternLibrary,
    params: &SurfaceParams,
    progress: &dyn Progress,
) -> Result<SurfacePlan, PlanError> {
    plan_surface_with(
        garment,
        source,
        LevelSource::Painted(triangle_levels),
        library,
        params,
        progress,
    )
}

/// [`plan_surface`] with the levels painted or computed by the inverse design, which runs
/// between the field (it needs the course/wale frames) and compensation.
pub fn plan_surface_with(
    garment: &TriMesh,
    source: &FieldSource,
    levels: LevelSource<'_>,
    library: &PatternLibrary,
    params: &SurfaceParams,
    progress: &dyn Progress,
) -> Result<SurfacePlan, PlanError> {
    let mut clock = StageClock {
        progress,
        timings: BTreeMap::new(),
    };
    if let LevelSource::Painted(painted) = levels {
        library.require_levels(painted)?;
    }
    let stitch_width = params.stitch.stitch_width_mm;
    let prepared = clock.run("field", || {
        // Vertices with their final distance (cuts add a few: the bar then grows).
        progress.stage("field", garment.vertex_count() as u64);
        field::prepare_field(garment, source, stitch_width, progress)
    })?;
    let (triangle_levels, elastic) = match levels {
        LevelSource::Painted(painted) => (painted.to_vec(), None),
        LevelSource::Elastic { worn, design } => {
            let outcome = clock.run("elastic", || {
                inverse_design(worn, design, &prepared, library, progress)
            })?;
            library.require_levels(&outcome.levels)?;
            (outcome.levels.clone(), Some(outcome))
        }
    };
    let triangle_levels = &triangle_levels[..];
    // Cutting only duplicates vertices: triangle t of the cut mesh is triangle t of the garment,
    // so the per-triangle levels apply to it as they are.
    let inverse = clock.run("compensation", || {
        inverse_geometry(
            &prepared,
            triangle_levels,
            library,
            &params.compensate,
            progress,
        )
    })?;
    let (prepared, compensated) = clock.run("field-compensated", || {
        progress.stage("field-compensated", prepared.mesh.vertex_count() as u64);
        field_on_inverse_geometry(prepared, inverse, triangle_levels, stitch_width, progress)
    })?;
    let build = clock.run("stitch-mesh", || {
        stitch::stitch_mesh(
            &compensated.mesh,
            &compensated.distance,
            &params.stitch,
            progress,
        )
    })?;
    let (mut map, stitch_mesh, course_report) = clock.run("knitting-map", || {
        courses::knitting_map(&build, &params.courses, progress)
    })?;
    map.check_invariants(Some(&stitch_mesh))
        .map_err(PlanError::Invariant)?;
    let (stitch_levels, tiling, float_breaks, floats) = clock.run("tiling", || {
        let levels =
            compensate::carry_levels(&compensated.mesh, triangle_levels, &map, &stitch_mesh)?;
        let tiling = tiling::tile(
            &mut map,
            &stitch_mesh,
            &levels,
            library,
            &params.tiling,
            progress,
        )?;
        let breaks = if params.break_long_floats {
            floats::break_long_floats(&mut map, params.max_float)
        } else {
            0
        };
        let floats = floats::analyse(&map, params.max_float);
        Ok::<_, PlanError>((levels, tiling, breaks, floats))
    })?;
    let stitches_per_level = material::count_per_level(&stitch_levels);
    let s = &params.stitch;
    let nominal = compensated.mesh.area() / (s.stitch_width_mm * s.stitch_height_mm);
    let report = SurfaceReport {
        cuts: prepared.cuts.clone(),
        field: prepared.report(),
        compensation: compensated.report,
        stitch_mesh: build.report.clone(),
        knitting_map: course_report.clone(),
        stitch_count_ratio: map.stitches.len() as f64 / nominal,
        tiling,
        floats,
        float_breaks,
        stitches_per_level,
    };
    Ok(SurfacePlan {
        triangle_levels: triangle_levels.to_vec(),
        elastic,
        field: prepared,
        mesh_tilde: compensated.mesh,
        distance_tilde: compensated.distance,
        stitch_mesh,
        map,
        course_report,
        stitch_levels,
        report,
        timings: clock.timings,
    })
}

/// The inverse design on the worn garment with the frames of the field on the cut garment
/// (triangle t of one is triangle t of the other) and the membranes of the library's patterns.
fn inverse_design(
    worn: &TriMesh,
    design: &ElasticDesign,
    prepared: &PreparedField,
    library: &PatternLibrary,
    progress: &dyn Progress,
) -> Result<ElasticOutcome, PlanError> {
    let frames = field::triangle_frames(&prepared.mesh, &prepared.distance);
    let membranes = [
        library.for_level(0)?.membrane,
        library.for_level(1)?.membrane,
        library.for_level(2)?.membrane,
    ];
    let input = ElasticInput {
        worn,
        frames: &frames,
        fixed_levels: &design.fixed_levels,
        membranes,
        body: &design.track,
        settings: SimSettings {
            friction: design.friction,
            contact_thickness_mm: design.contact_thickness_mm,
            steps_per_pose: design.steps_per_pose,
            settle_steps: design.settle_steps,
            gravity_m_per_s2: design.gravity_m_per_s2,
            sliding_region: design.sliding_region.clone(),
            ..SimSettings::default()
        },
        max_sliding_mm: design.max_sliding_mm,
        max_iterations: design.max_iterations,
    };
    // The pure stage reads no clock: it gets this one, from the edge.
    let origin = Instant::now();
    let clock = move || origin.elapsed().as_secs_f64();
    let outcome = elastic::inverse_design(&input, &clock, progress)?;
    if !outcome.report.met_limit {
        tracing::warn!(
            d_max_mm = outcome.report.all_firm.d_max_mm,
            max_sliding_mm = design.max_sliding_mm,
            "even all-firm slides more than max_sliding_mm: all-firm is kept"
        );
    }
    Ok(outcome)
}

/// The surface the stitch mesh is built on, with its field.
struct Compensated {
    mesh: TriMesh,
    distance: Vec<f64>,
    report: CompensationReport,
}

/// What the compensation stage solved: the course frames and scales it used and M̃ (`None`
/// when no pattern's stitch differs from the standard one, or compensation is off).
struct Inverse {
    frames: Vec<field::Frame>,
    scales: Vec<(f64, f64)>,
    solved: Option<compensate::InverseGeometry>,
}

/// Stitch-size compensation (paper §5.1): when the patterns' stitches differ from the standard
/// size, build the inverse geometry M̃ of the cut garment.
fn inverse_geometry(
    prepared: &PreparedField,
    triangle_levels: &[u8],
    library: &PatternLibrary,
    options: &CompensateOptions,
    progress: &dyn Progress,
) -> Result<Inverse, PlanError> {
    let frames = field::triangle_frames(&prepared.mesh, &prepared.distance);
    let scales = compensate::scales_from_levels(triangle_levels, library)?;
    let needed = options.enabled
        && scales
            .iter()
            .any(|&(c, w)| (c - 1.0).abs() > 1e-9 || (w - 1.0).abs() > 1e-9);
    let solved = if needed {
        Some(compensate::solve_inverse_geometry(
            &prepared.mesh,
            &frames,
            &scales,
            options,
            progress,
        )?)
    } else {
        progress.stage("compensation", 1);
        None
    };
    Ok(Inverse {
        frames,
        scales,
        solved,
    })
}

/// The field F̃ on M̃ from the source of F (it carries over by connectivity: vertices stay
/// vertices and points on edges keep their edge parameter, the paper's "keeping the barycentric
/// coordinates"), with the garment and M̃ cut again where F̃ closes an isocurve that F did not.
/// Returns the (possibly further cut) garment with F, and M̃ with F̃.
fn field_on_inverse_geometry(
    prepared: PreparedField,
    inverse: Inverse,
    triangle_levels: &[u8],
    stitch_width_mm: f64,
    progress: &dyn Progress,
) -> Result<(PreparedField, Compensated), PlanError> {
    let Some(solved) = inverse.solved else {
        let unit = vec![(1.0, 1.0); inverse.scales.len()];
        let per_level = compensate::compensation_report(
            &prepared.mesh,
            &prepared.mesh,
            &inverse.frames,
            triangle_levels,
            &unit,
        )?;
        let compensated = Compensated {
            mesh: prepared.mesh.clone(),
            distance: prepared.distance.clone(),
            report: CompensationReport {
                enabled: false,
                iterations: 0,
                residual_mm: 0.0,
                tolerance_mm: 0.0,
                converged: true,
                recuts: 0,
                per_level,
            },
        };
        return Ok((prepared, compensated));
    };
    // The per-level figures compare M and M̃ before any recut (cutting moves no vertex).
    let per_level = compensate::compensation_report(
        &prepared.mesh,
        &solved.mesh,
        &inverse.frames,
        triangle_levels,
        &inverse.scales,
    )?;
    let deformed =
        field::prepare_deformed_field(&prepared, &solved.mesh, stitch_width_mm, progress)?;
    if !solved.converged {
        tracing::warn!(
            iterations = solved.iterations,
            residual_mm = solved.residual_mm,
            tolerance_mm = solved.tolerance_mm,
            "the inverse geometry did not reach its tolerance; the plan uses the last iterate"
        );
    }
    let compensated = Compensated {
        report: CompensationReport {
            enabled: true,
            iterations: solved.iterations,
            residual_mm: solved.residual_mm,
            tolerance_mm: solved.tolerance_mm,
            converged: solved.converged,
            recuts: deformed.recuts.len(),
            per_level,
        },
        mesh: deformed.mesh,
        distance: deformed.distance,
    };
    Ok((deformed.prepared, compensated))
}

/// Everything the pipeline produced for one design.
#[derive(Debug, Clone)]
pub struct Plan {
    pub design_name: String,
    pub surface: SurfacePlan,
    pub report: PlanReport,
    /// Machine programs named by the design's targets (`needles.jsonl`, `program.k`, …).
    pub machine_files: Vec<OutputFile>,
    /// Stitch-mesh edges along the garment's seams (a tube's cut), drawn on the map picture.
    pub garment_seam_edges: Vec<[u32; 2]>,
    /// The inverse design's pictures and, when asked, its PLY per pose.
    pub elastic_files: Vec<OutputFile>,
}

/// `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct PlanReport {
    pub format: &'static str,
    pub design: String,
    pub garment: GarmentReport,
    #[serde(flatten)]
    pub surface: SurfaceReport,
    /// The inverse design (`[elastic]` designs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub elastic: Option<ElasticSection>,
    /// Seconds per stage. The only part of a plan folder that differs between runs.
    pub timings: BTreeMap<String, f64>,
}

/// The `elastic` section of `report.json`: the inverse design's record and its inputs.
#[derive(Debug, Clone, Serialize)]
pub struct ElasticSection {
    #[serde(flatten)]
    pub report: ElasticReport,
    pub body: BodySource,
    /// Body poses of the motion.
    pub poses: usize,
    /// Garment vertices in the sliding region Ω.
    pub sliding_region_vertices: usize,
    pub friction: f64,
    pub contact_thickness_mm: f64,
    pub ease_mm: f64,
    pub steps_per_pose: u32,
}

#[derive(Debug, Clone, Serialize)]
pub struct GarmentReport {
    pub vertices: usize,
    pub triangles: usize,
    pub area_mm2: f64,
    pub stitch_width_mm: f64,
    pub stitch_height_mm: f64,
    /// Triangles per material level (0 firm, 1 medium, 2 soft).
    pub triangles_per_level: Vec<usize>,
    /// The seams a tube was opened along (`[garment] cut`), in the vertex numbers of the
    /// garment as given; empty for a garment that is a disk.
    pub seams: Vec<Seam>,
    /// Stitch-mesh edges along those seams (marked on `knitting_map.png`).
    pub seam_stitch_edges: usize,
}

/// Runs the whole pipeline on a loaded design.
pub fn plan(
    design: &Design,
    config: &PlanConfig,
    progress: &dyn Progress,
) -> Result<Plan, PlanError> {
    let k = &design.knitting;
    let library = config
        .patterns
        .with_overrides(&design.pattern_overrides, "design.toml [patterns]")?;
    let max_float = max_float_of_targets(design, config)?;
    library.validate(max_float)?;
    let painted: Vec<u8>;
    let levels = match &design.elastic {
        Some(e) => LevelSource::Elastic {
            worn: &design.worn,
            design: e,
        },
        None => {
            painted = design.material.levels(&design.garment)?;
            LevelSource::Painted(&painted)
        }
    };
    let params = SurfaceParams {
        stitch: StitchParams {
            apex_diffusion: k.apex_diffusion,
            ..StitchParams::new(k.stitch_width_mm, k.stitch_height_mm)
        },
        compensate: design.compensation,
        tiling: TilingOptions {
            seams: design.tiling.seams,
            collect_seam_edges: design.tiling.show_seams,
        },
        break_long_floats: design.tiling.break_long_floats,
        ..SurfaceParams::new(k.stitch_width_mm, k.stitch_height_mm, max_float)
    };
    let surface = plan_surface_with(
        &design.garment,
        &k.source,
        levels,
        &library,
        &params,
        progress,
    )?;
    let mut timings = surface.timings.clone();

    let start = Instant::now();
    progress.stage("machine", 1);
    let m = &design.machine;
    let machine_files = outputs::render_targets(
        &surface.map,
        &m.targets,
        m.placement,
        &m.vbed,
        &config.machines,
    )?;
    let seconds = start.elapsed().as_secs_f64();
    progress.finish_stage("machine", seconds);
    timings.insert("machine".into(), seconds);

    let garment_seam_edges = garment_seam_edges(design, &surface)?;
    let triangles_per_level = material::count_per_level(&surface.triangle_levels);
    let (elastic, elastic_files) = match (&design.elastic, &surface.elastic) {
        (Some(e), Some(outcome)) => (
            Some(ElasticSection {
                report: outcome.report.clone(),
                body: e.body.clone(),
                poses: e.track.frames.len(),
                sliding_region_vertices: e.sliding_region.iter().filter(|&&v| v).count(),
                friction: e.friction,
                contact_thickness_mm: e.contact_thickness_mm,
                ease_mm: e.ease_mm,
                steps_per_pose: e.steps_per_pose,
            }),
            elastic_files(design, e, outcome)?,
        ),
        _ => (None, Vec::new()),
    };
    let report = PlanReport {
        format: REPORT_FORMAT,
        design: design.name.clone(),
        garment: GarmentReport {
            vertices: design.garment.vertex_count(),
            triangles: design.garment.triangle_count(),
            area_mm2: design.garment.area(),
            stitch_width_mm: k.stitch_width_mm,
            stitch_height_mm: k.stitch_height_mm,
            triangles_per_level,
            seams: design.seams.clone(),
            seam_stitch_edges: garment_seam_edges.len(),
        },
        surface: surface.report.clone(),
        elastic,
        timings,
    };
    Ok(Plan {
        design_name: design.name.clone(),
        surface,
        report,
        machine_files,
        garment_seam_edges,
        elastic_files,
    })
}

/// `elastic_levels.png`, `elastic_stress.png`, `elastic_sliding.png` and, with `write_poses`,
/// `elastic_pose_NNN.ply` per body pose (the kept distribution's simulated garment).
fn elastic_files(
    design: &Design,
    e: &ElasticDesign,
    outcome: &ElasticOutcome,
) -> Result<Vec<OutputFile>, PlanError> {
    let pictures = ElasticScene {
        triangles: &design.worn.triangles,
        rest_positions: &design.worn.positions,
        body: &e.track,
        levels: &outcome.levels,
        result: &outcome.chosen,
        sliding_region: &e.sliding_region,
        stress_scale_kpa: outcome.all_firm_sigma_max_kpa,
        max_sliding_mm: e.max_sliding_mm,
    }
    .render()?;
    let mut files = vec![
        OutputFile {
            name: "elastic_levels.png".into(),
            bytes: pictures.levels,
        },
        OutputFile {
            name: "elastic_stress.png".into(),
            bytes: pictures.stress,
        },
        OutputFile {
            name: "elastic_sliding.png".into(),
            bytes: pictures.sliding,
        },
    ];
    if e.write_poses {
        let levels: Vec<f64> = outcome.levels.iter().map(|&l| l as f64).collect();
        for snapshot in &outcome.chosen.poses {
            let comment = format!(
                "knitd simulated garment, pose {} at {:.4} s, millimetres; sliding_mm per vertex, stress_kpa and level per face (quality repeats them for MeshLab)",
                snapshot.pose, snapshot.time_s
            );
            files.push(OutputFile {
                name: format!("elastic_pose_{:03}.ply", snapshot.pose),
                bytes: mesh::format_ply(
                    &snapshot.positions_mm,
                    &design.worn.triangles,
                    &comment,
                    &[
                        ("sliding_mm", &snapshot.vertex_sliding_mm),
                        ("quality", &snapshot.vertex_sliding_mm),
                    ],
                    &[
                        ("stress_kpa", &snapshot.triangle_stress_kpa),
                        ("level", &levels),
                        ("quality", &snapshot.triangle_stress_kpa),
                    ],
                ),
            });
        }
    }
    Ok(files)
}

/// Peak memory (bytes) that planning `design` is expected to need, from its size: the stitch
/// count (garment area over the stitch size) and the triangle count. The service refuses a
/// design whose estimate exceeds its planning budget before it starts. The factors were
/// measured as the peak resident size of `knitd plan` on sheets and hemispheres (docs/daemon.md,
/// "Planning limits"), with a margin.
pub fn estimate_plan_memory(design: &Design) -> u64 {
    // Measured peak resident sizes (docs/daemon.md, "Planning limits"): about 1.2 KiB per
    // stitch and 0.83 KiB per garment triangle over a ~10 MiB base; here with a 1.5× margin.
    const BASE: f64 = 32.0 * (1 << 20) as f64;
    const PER_STITCH: f64 = 1.8 * 1024.0;
    const PER_TRIANGLE: f64 = 1.25 * 1024.0;
    let k = &design.knitting;
    let stitches = design.garment.area() / (k.stitch_width_mm * k.stitch_height_mm);
    let triangles = design.garment.triangle_count() as f64;
    let bytes = BASE + PER_STITCH * stitches + PER_TRIANGLE * triangles;
    if bytes.is_finite() {
        bytes.min(u64::MAX as f64) as u64
    } else {
        u64::MAX
    }
}

/// The boundary edges of the stitch mesh that lie along the garment's seams on M̃: nearer to a
/// seam edge of M̃'s boundary than to any other boundary edge (the seam's vertices keep their
/// numbers through the cuts and M̃; both sides of each seam count).
fn garment_seam_edges(design: &Design, surface: &SurfacePlan) -> Result<Vec<[u32; 2]>, PlanError> {
    if design.seams.is_empty() {
        return Ok(Vec::new());
    }
    let key = |a: u32, b: u32| if a < b { [a, b] } else { [b, a] };
    let mut seam_edges: Vec<[u32; 2]> = design
        .seams
        .iter()
        .flat_map(|seam| seam.sides.iter())
        .flat_map(|side| side.windows(2).map(|w| key(w[0], w[1])))
        .collect();
    seam_edges.sort_unstable();
    let tilde = &surface.mesh_tilde;
    let adjacency = Adjacency::new(tilde).map_err(FieldError::from)?;
    let boundary: Vec<Segment> = adjacency
        .edges
        .iter()
        .enumerate()
        .filter(|&(e, _)| adjacency.is_boundary_edge(e as u32))
        .map(|(_, &[a, b])| {
            (
                tilde.positions[a as usize],
                tilde.positions[b as usize],
                seam_edges.binary_search(&[a, b]).is_ok(),
            )
        })
        .collect();
    let mut edges: Vec<[u32; 2]> = surface
        .stitch_mesh
        .faces
        .iter()
        .flat_map(|f| (0..f.len()).map(move |k| key(f[k], f[(k + 1) % f.len()])))
        .collect();
    edges.sort_unstable();
    // Boundary edges: used by one stitch only.
    let stitch_boundary: Vec<[u32; 2]> = edges
        .chunk_by(|a, b| a == b)
        .filter(|run| run.len() == 1)
        .map(|run| run[0])
        .collect();
    Ok(edges_nearest_seam(
        &surface.stitch_mesh.vertices,
        stitch_boundary,
        &boundary,
    ))
}

/// The float limit: the smallest `max_float` of the machines the design targets.
fn max_float_of_targets(design: &Design, config: &PlanConfig) -> Result<u32, PlanError> {
    let mut limit = u32::MAX;
    for target in &design.machine.targets {
        let name = match target.as_str() {
            outputs::TARGET_KNITOUT | outputs::TARGET_SHIMA_DAT => design.machine.vbed.as_str(),
            other => other,
        };
        limit = limit.min(config.machines.profile(name)?.max_float);
    }
    Ok(limit)
}

/// What a written plan folder holds.
#[derive(Debug, Clone, Serialize)]
pub struct PlanSummary {
    pub design_name: String,
    pub stitches: usize,
    pub courses: u32,
    pub wales: u32,
    pub yarn_regions: u32,
    /// Every file written, in order.
    pub outputs: Vec<PathBuf>,
    /// The Shima DAT file, when the design asked for one.
    pub dat: Option<PathBuf>,
    /// The Brother needle stream, when the design asked for one.
    pub needles: Option<PathBuf>,
}

/// Writes a plan folder atomically, file by file; returns the files written.
pub fn write_plan(plan: &Plan, dir: &Path) -> Result<PlanSummary, PlanError> {
    let write_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| PlanError::Write { path, source }
    };
    std::fs::create_dir_all(dir).map_err(write_err(dir))?;
    let json_err = |e: serde_json::Error| PlanError::Write {
        path: dir.to_path_buf(),
        source: e.into(),
    };
    let mut files: Vec<OutputFile> = vec![
        OutputFile {
            name: "field.ply".into(),
            bytes: mesh::format_ply_with_distance(
                &plan.surface.field.mesh,
                &plan.surface.field.distance,
            ),
        },
        OutputFile {
            name: "field_compensated.ply".into(),
            bytes: mesh::format_ply_with_distance(
                &plan.surface.mesh_tilde,
                &plan.surface.distance_tilde,
            ),
        },
        OutputFile {
            name: "stitch_mesh.obj".into(),
            bytes: plan.surface.stitch_mesh.to_obj_bytes(),
        },
        OutputFile {
            name: "knitting_map.json".into(),
            bytes: plan.surface.map.to_json_bytes().map_err(json_err)?,
        },
        OutputFile {
            name: "knitting_map.png".into(),
            bytes: render::knitting_map_png_with_marks(
                &plan.surface.map,
                &RenderOptions::default(),
                &plan.surface.report.tiling.seam_edges,
                &plan.garment_seam_edges,
            )?,
        },
        OutputFile {
            name: "report.json".into(),
            bytes: pretty_json(&plan.report).map_err(json_err)?,
        },
    ];
    files.extend(plan.machine_files.iter().cloned());
    files.extend(plan.elastic_files.iter().cloned());
    let outputs = outputs::write_outputs(dir, &files)?;
    let find = |name: &str| {
        outputs
            .iter()
            .find(|p| p.file_name().is_some_and(|f| f == name))
            .cloned()
    };
    Ok(PlanSummary {
        design_name: plan.design_name.clone(),
        stitches: plan.surface.map.stitches.len(),
        courses: plan.surface.map.courses,
        wales: plan.surface.map.wales,
        yarn_regions: plan.surface.course_report.yarn_regions,
        dat: find("program.dat"),
        needles: find("needles.jsonl"),
        outputs,
    })
}

/// Pretty JSON with a final newline.
fn pretty_json<T: Serialize>(value: &T) -> Result<Vec<u8>, serde_json::Error> {
    let mut bytes = serde_json::to_vec_pretty(value)?;
    bytes.push(b'\n');
    Ok(bytes)
}

/// Loads the design in `design_dir` (a bundle folder or its `design.toml`), plans it with the
/// bundled configuration and writes the plan folder `out_dir`.
pub fn plan_to_dir(
    design_dir: &Path,
    out_dir: &Path,
    progress: &dyn Progress,
) -> Result<PlanSummary, PlanError> {
    plan_to_dir_with(design_dir, out_dir, &PlanConfig::bundled()?, progress)
}

/// [`plan_to_dir`] with a given configuration.
pub fn plan_to_dir_with(
    design_dir: &Path,
    out_dir: &Path,
    config: &PlanConfig,
    progress: &dyn Progress,
) -> Result<PlanSummary, PlanError> {
    let design = design::load(design_dir)?;
    let plan = plan(&design, config, progress)?;
    write_plan(&plan, out_dir)
}
