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
use crate::field::{self, CutReport, FieldError, PreparedField};
use crate::knitmap::{KnittingMap, StitchMesh};
use crate::machine::outputs::{self, OutputError, OutputFile};
use crate::machine::profile::{MachineCatalog, ProfileError};
use crate::mesh::{self, Adjacency, TriMesh};
use crate::progress::Progress;
use crate::render::{self, RenderError, RenderOptions};
use crate::stitch::{self, StitchError, StitchParams, StitchReport};
use crate::tiling::floats::{self, FloatReport};
use crate::tiling::{self, PatternError, PatternLibrary, TilingError, TilingOptions, TilingReport};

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

/// Everything the pipeline produced for one design.
#[derive(Debug, Clone)]
pub struct Plan {
    pub design_name: String,
    /// The (cut, compensated) surface the stitch mesh was built on, and its field.
    pub field_mesh: TriMesh,
    pub distance: Vec<f64>,
    pub stitch_mesh: StitchMesh,
    pub map: KnittingMap,
    pub report: PlanReport,
    /// Machine programs named by the design's targets (`needles.jsonl`, `program.k`, …).
    pub machine_files: Vec<OutputFile>,
}

/// `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct PlanReport {
    pub format: &'static str,
    pub design: String,
    pub garment: GarmentReport,
    pub cuts: Vec<CutReport>,
    pub compensation: CompensationReport,
    pub stitch_mesh: StitchReport,
    pub knitting_map: CourseReport,
    /// Stitches per (area / (s_w·s_h)) of the garment: 1 for a perfect cover.
    pub stitch_count_ratio: f64,
    pub tiling: TilingReport,
    pub floats: FloatSummary,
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
    pub triangles_per_level: [usize; 3],
}

/// The float part of the report: the limit used, what was broken and the analysis after it.
#[derive(Debug, Clone, Serialize)]
pub struct FloatSummary {
    /// The smallest limit of the design's target machines.
    pub max_float: u32,
    pub broken_stitches: usize,
    pub analysis: FloatReport,
}

/// Runs the whole pipeline on a loaded design.
pub fn plan(
    design: &Design,
    config: &PlanConfig,
    progress: &dyn Progress,
) -> Result<Plan, PlanError> {
    let mut timings = BTreeMap::new();
    let mut timed = |name: &str, start: Instant| {
        let seconds = start.elapsed().as_secs_f64();
        progress.finish_stage(name, seconds);
        timings.insert(name.to_string(), seconds);
    };
    let k = &design.knitting;

    let start = Instant::now();
    let library = config
        .patterns
        .with_overrides(&design.pattern_overrides, "design.toml [patterns]")?;
    let max_float = max_float_of_targets(design, config)?;
    library.validate(max_float)?;
    let triangle_levels = design.material.levels(&design.garment)?;
    library.require_levels(&triangle_levels)?;
    timed("material", start);

    let start = Instant::now();
    progress.stage("field", 1);
    let prepared: PreparedField =
        field::prepare_field(&design.garment, &k.source, k.stitch_width_mm)?;
    timed("field", start);

    // Cutting only duplicates vertices: triangle t of the cut mesh is triangle t of the garment,
    // so the per-triangle levels carry over as they are.
    let start = Instant::now();
    progress.stage("compensation", 1);
    let scales = compensate::scales_from_levels(&triangle_levels, &library)?;
    let compensated =
        compensate_geometry(&prepared, &triangle_levels, &scales, &design.compensation)?;
    timed("compensation", start);
    let Compensated {
        mesh: field_mesh,
        distance,
        report: compensation,
    } = compensated;

    let start = Instant::now();
    let params = StitchParams {
        apex_diffusion: k.apex_diffusion,
        ..StitchParams::new(k.stitch_width_mm, k.stitch_height_mm)
    };
    let build = stitch::stitch_mesh(&field_mesh, &distance, &params, progress)?;
    timed("stitch-mesh", start);

    let start = Instant::now();
    let (mut map, stitch_mesh, course_report) =
        courses::knitting_map(&build, &CourseParams::default(), progress)?;
    map.check_invariants(Some(&stitch_mesh))
        .map_err(PlanError::Invariant)?;
    timed("knitting-map", start);

    let start = Instant::now();
    progress.stage("tiling", 1);
    let stitch_levels =
        compensate::carry_levels(&field_mesh, &triangle_levels, &map, &stitch_mesh)?;
    let options = TilingOptions {
        seams: design.tiling.seams,
        collect_seam_edges: false,
    };
    let tiling_report = tiling::tile(&mut map, &stitch_mesh, &stitch_levels, &library, &options)?;
    let broken_stitches = if design.tiling.break_long_floats {
        floats::break_long_floats(&mut map, max_float)
    } else {
        0
    };
    let float_analysis = floats::analyse(&map, max_float);
    timed("tiling", start);

    let start = Instant::now();
    progress.stage("machine", 1);
    let m = &design.machine;
    let machine_files =
        outputs::render_targets(&map, &m.targets, m.placement, &m.vbed, &config.machines)?;
    timed("machine", start);

    // The stitch mesh covers M̃ with standard-size stitches.
    let nominal = field_mesh.area() / (k.stitch_width_mm * k.stitch_height_mm);
    let mut triangles_per_level = [0usize; 3];
    for &l in &triangle_levels {
        if let Some(n) = triangles_per_level.get_mut(l as usize) {
            *n += 1;
        }
    }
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
        },
        cuts: prepared.cuts,
        compensation,
        stitch_mesh: build.report.clone(),
        knitting_map: course_report,
        stitch_count_ratio: map.stitches.len() as f64 / nominal,
        tiling: tiling_report,
        floats: FloatSummary {
            max_float,
            broken_stitches,
            analysis: float_analysis,
        },
        timings,
    };
    Ok(Plan {
        design_name: design.name.clone(),
        field_mesh,
        distance,
        stitch_mesh,
        map,
        report,
        machine_files,
    })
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

/// The surface the stitch mesh is built on, with its field.
struct Compensated {
    mesh: TriMesh,
    distance: Vec<f64>,
    report: CompensationReport,
}

/// Stitch-size compensation (paper §5.1): when the patterns' stitches differ from the standard
/// size, build the inverse geometry M̃ and recompute the field on it from the same source
/// (vertex and edge-point sources carry over by connectivity, i.e. by barycentric coordinates).
fn compensate_geometry(
    prepared: &PreparedField,
    triangle_levels: &[u8],
    scales: &[(f64, f64)],
    options: &CompensateOptions,
) -> Result<Compensated, PlanError> {
    let frames = field::triangle_frames(&prepared.mesh, &prepared.distance);
    let needed = scales
        .iter()
        .any(|&(c, w)| (c - 1.0).abs() > 1e-9 || (w - 1.0).abs() > 1e-9);
    if !needed {
        let levels = compensate::compensation_report(
            &prepared.mesh,
            &prepared.mesh,
            &frames,
            triangle_levels,
            scales,
        )?;
        return Ok(Compensated {
            mesh: prepared.mesh.clone(),
            distance: prepared.distance.clone(),
            report: CompensationReport {
                applied: false,
                iterations: 0,
                last_move_mm: 0.0,
                levels,
            },
        });
    }
    let inverse = compensate::solve_inverse_geometry(&prepared.mesh, &frames, scales, options)?;
    let adjacency = Adjacency::new(&inverse.mesh).map_err(FieldError::from)?;
    let mut field =
        field::distance_from(&inverse.mesh, &adjacency, prepared.source.clone(), false)?;
    if prepared.signed {
        // The side of the source is a property of the vertex, not of where M̃ moved it.
        for (d, &before) in field.distance.iter_mut().zip(&prepared.distance) {
            if before < 0.0 {
                *d = -*d;
            }
        }
    }
    let levels = compensate::compensation_report(
        &prepared.mesh,
        &inverse.mesh,
        &frames,
        triangle_levels,
        scales,
    )?;
    Ok(Compensated {
        report: CompensationReport {
            applied: true,
            iterations: inverse.iterations,
            last_move_mm: inverse.last_move_mm,
            levels,
        },
        mesh: inverse.mesh,
        distance: field.distance,
    })
}

/// The compensation part of `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct CompensationReport {
    /// Whether M̃ differs from M (some pattern's stitch size is not the standard one).
    pub applied: bool,
    pub iterations: usize,
    pub last_move_mm: f64,
    /// Per material level: wanted and achieved scales, areas, pattern stitch sizes.
    pub levels: Vec<LevelCompensation>,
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
            bytes: mesh::format_ply_with_distance(&plan.field_mesh, &plan.distance),
        },
        OutputFile {
            name: "stitch_mesh.obj".into(),
            bytes: plan.stitch_mesh.to_obj_bytes(),
        },
        OutputFile {
            name: "knitting_map.json".into(),
            bytes: plan.map.to_json_bytes().map_err(json_err)?,
        },
        OutputFile {
            name: "knitting_map.png".into(),
            bytes: render::knitting_map_png(&plan.map, &RenderOptions::default())?,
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
        stitches: plan.map.stitches.len(),
        courses: plan.map.courses,
        wales: plan.map.wales,
        yarn_regions: plan.report.knitting_map.yarn_regions,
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
