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
use crate::design::{self, Design, DesignError};
use crate::field::FieldSource;
use crate::field::{self, CutReport, FieldError, PreparedField};
use crate::knitmap::{KnittingMap, StitchMesh};
use crate::machine::outputs::{self, OutputError, OutputFile};
use crate::machine::profile::{MachineCatalog, ProfileError};
use crate::material::{self, PatternError, PatternLibrary};
use crate::mesh::seam::{edges_nearest_seam, Seam, Segment};
use crate::mesh::{self, Adjacency, TriMesh};
use crate::progress::Progress;
use crate::render::{self, RenderError, RenderOptions};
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
                let text =
                    std::fs::read_to_string(path).map_err(|source| PlanError::ReadConfig {
                        path: path.to_path_buf(),
                        source,
                    })?;
                PatternLibrary::from_toml_str(&text, &path.display().to_string())?
            }
            None => PatternLibrary::bundled()?,
        };
        let machines = match machines {
            Some(path) => MachineCatalog::load(path)?,
            None => MachineCatalog::bundled(),
        };
        Ok(PlanConfig { patterns, machines })
    }

    /// The bundled configuration.
    pub fn bundled() -> Result<PlanConfig, PlanError> {
        PlanConfig::load(None, None)
    }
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

    #[error("the design asks for the inverse design of [elastic], which needs the cloth simulator; this build of knitd does not have it yet")]
    #[diagnostic(help("remove [elastic] and paint the levels with [material] regions, or plan the design with a newer knitd"))]
    ElasticUnavailable,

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
    pub compensate: CompensateOptions,
    /// Build the inverse geometry M̃ when patterns' stitch sizes differ from the standard one
    /// (off: M̃ = M, for comparisons).
    pub compensate_enabled: bool,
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
            compensate_enabled: true,
            tiling: TilingOptions::default(),
            max_float,
            break_long_floats: false,
        }
    }
}

/// What the surface stages produced.
#[derive(Debug, Clone)]
pub struct SurfacePlan {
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
    pub iterations: usize,
    pub last_move_mm: f64,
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
    let mut clock = StageClock {
        progress,
        timings: BTreeMap::new(),
    };
    library.require_levels(triangle_levels)?;
    let stitch_width = params.stitch.stitch_width_mm;
    let prepared = clock.run("field", || {
        progress.stage("field", 1);
        field::prepare_field(garment, source, stitch_width)
    })?;
    // Cutting only duplicates vertices: triangle t of the cut mesh is triangle t of the garment,
    // so the per-triangle levels apply to it as they are.
    let compensated = clock.run("compensation", || {
        progress.stage("compensation", 1);
        compensate_geometry(&prepared, triangle_levels, library, params)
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
        progress.stage("tiling", 1);
        let levels =
            compensate::carry_levels(&compensated.mesh, triangle_levels, &map, &stitch_mesh)?;
        let tiling = tiling::tile(&mut map, &stitch_mesh, &levels, library, &params.tiling)?;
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

/// The surface the stitch mesh is built on, with its field.
struct Compensated {
    mesh: TriMesh,
    distance: Vec<f64>,
    report: CompensationReport,
}

/// Stitch-size compensation (paper §5.1): when the patterns' stitches differ from the standard
/// size, build the inverse geometry M̃ and recompute the field on it from the same source. The
/// source resolved on the cut garment carries over by connectivity: vertices stay vertices and
/// points on edges keep their edge parameter (the paper's "keeping the barycentric coordinates").
fn compensate_geometry(
    prepared: &PreparedField,
    triangle_levels: &[u8],
    library: &PatternLibrary,
    params: &SurfaceParams,
) -> Result<Compensated, PlanError> {
    let frames = field::triangle_frames(&prepared.mesh, &prepared.distance);
    let scales = compensate::scales_from_levels(triangle_levels, library)?;
    let needed = params.compensate_enabled
        && scales
            .iter()
            .any(|&(c, w)| (c - 1.0).abs() > 1e-9 || (w - 1.0).abs() > 1e-9);
    if !needed {
        let unit = vec![(1.0, 1.0); scales.len()];
        let per_level = compensate::compensation_report(
            &prepared.mesh,
            &prepared.mesh,
            &frames,
            triangle_levels,
            &unit,
        )?;
        return Ok(Compensated {
            mesh: prepared.mesh.clone(),
            distance: prepared.distance.clone(),
            report: CompensationReport {
                enabled: false,
                iterations: 0,
                last_move_mm: 0.0,
                per_level,
            },
        });
    }
    let inverse =
        compensate::solve_inverse_geometry(&prepared.mesh, &frames, &scales, &params.compensate)?;
    let adjacency = Adjacency::new(&inverse.mesh).map_err(FieldError::from)?;
    let mut tilde =
        field::distance_from(&inverse.mesh, &adjacency, prepared.source.clone(), false)?;
    if prepared.signed {
        // The side of the source is a property of the vertex, not of where M̃ moved it.
        for (d, &before) in tilde.distance.iter_mut().zip(&prepared.distance) {
            if before < 0.0 {
                *d = -*d;
            }
        }
    }
    let per_level = compensate::compensation_report(
        &prepared.mesh,
        &inverse.mesh,
        &frames,
        triangle_levels,
        &scales,
    )?;
    Ok(Compensated {
        report: CompensationReport {
            enabled: true,
            iterations: inverse.iterations,
            last_move_mm: inverse.last_move_mm,
            per_level,
        },
        mesh: inverse.mesh,
        distance: tilde.distance,
    })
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
}

/// `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct PlanReport {
    pub format: &'static str,
    pub design: String,
    pub garment: GarmentReport,
    #[serde(flatten)]
    pub surface: SurfaceReport,
    /// Seconds per stage. The only part of a plan folder that differs between runs.
    pub timings: BTreeMap<String, f64>,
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
    if design.elastic.is_some() {
        return Err(PlanError::ElasticUnavailable);
    }
    let max_float = max_float_of_targets(design, config)?;
    library.validate(max_float)?;
    let triangle_levels = design.material.levels(&design.garment)?;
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
    let surface = plan_surface(
        &design.garment,
        &k.source,
        &triangle_levels,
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
    let triangles_per_level = material::count_per_level(&triangle_levels);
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
        timings,
    };
    Ok(Plan {
        design_name: design.name.clone(),
        surface,
        report,
        machine_files,
        garment_seam_edges,
    })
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
