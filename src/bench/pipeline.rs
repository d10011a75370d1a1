//! `knitd bench pipeline`: field → wale curves → stitch mesh → knitting map on a hemisphere at
//! the paper's scale (radius 400 mm, 1.25 × 1.0 mm stitches on ~20k triangles ≈ 800k
//! stitches), printing seconds per stage and stitches per second. A benchmark, not a test:
//! it measures wall-clock time, so it lives at the edge (the stages themselves are pure).

use std::time::Instant;

use miette::IntoDiagnostic;

use crate::courses::{knitting_map, CourseParams};
use crate::field::{prepare_field, FieldSource};
use crate::mesh::shapes::{Hemisphere, Shape};
use crate::progress::NoProgress;
use crate::render::{knitting_map_png, RenderOptions};
use crate::stitch::{build_stitch_mesh, wale_curves, PathSolver, StitchParams};

/// Options of `knitd bench pipeline`.
#[derive(Debug, Clone, clap::Args)]
pub struct PipelineArgs {
    /// Approximate triangle count of the hemisphere.
    #[arg(long, default_value_t = 20_000)]
    pub triangles: u64,
    /// Hemisphere radius in mm.
    #[arg(long, default_value_t = 400.0)]
    pub radius_mm: f64,
    /// s_w in mm.
    #[arg(long, default_value_t = 1.25)]
    pub stitch_width_mm: f64,
    /// s_h in mm.
    #[arg(long, default_value_t = 1.0)]
    pub stitch_height_mm: f64,
    /// Field source: `point` (a boundary point) or `boundary` (the whole rim; needs a cut).
    #[arg(long, default_value = "point")]
    pub source: String,
    /// Switch apex diffusion off.
    #[arg(long)]
    pub no_diffusion: bool,
    /// Find shortest paths with petgraph's Dijkstra instead of the layered relaxation.
    #[arg(long)]
    pub petgraph: bool,
    /// Also time JSON, OBJ and PNG encoding of the outputs.
    #[arg(long)]
    pub encode: bool,
    /// Write knitting_map.json, stitch_mesh.obj and knitting_map.png into this folder
    /// (implies --encode).
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
}

/// Runs the pipeline benchmark and prints its figures.
pub fn run(args: PipelineArgs) -> miette::Result<()> {
    let r = args.radius_mm;
    // Area 2πr² over the area of an equilateral triangle of side h (the shape's own estimate).
    let edge = (std::f64::consts::TAU * r * r / (0.433 * args.triangles.max(1) as f64)).sqrt();
    let source = match args.source.as_str() {
        "point" => FieldSource::Point(nalgebra::Vector3::new(r, 0.0, 0.0)),
        "boundary" => FieldSource::Boundary,
        other => {
            return Err(miette::miette!(
                help = "use --source point or --source boundary",
                "unknown source {other:?}"
            ))
        }
    };
    let mut times: Vec<(&str, f64)> = Vec::new();
    let mut lap = Instant::now();
    let mut mark = |name: &'static str, times: &mut Vec<(&str, f64)>| {
        times.push((name, lap.elapsed().as_secs_f64()));
        lap = Instant::now();
    };

    let hemisphere = |edge_mm: f64| {
        Shape::Hemisphere(Hemisphere {
            radius_mm: r,
            edge_mm,
        })
        .build()
    };
    // The area estimate is rough; one rebuild with the measured ratio lands near the target.
    let first = hemisphere(edge)?;
    let ratio = first.triangle_count() as f64 / args.triangles.max(1) as f64;
    let mesh = hemisphere(edge * ratio.sqrt())?;
    mark("shape", &mut times);
    let field = prepare_field(&mesh, &source, args.stitch_width_mm, &NoProgress)?;
    mark("field", &mut times);
    let curves = wale_curves(
        &field.mesh,
        &field.distance,
        args.stitch_width_mm,
        args.stitch_height_mm,
    )?;
    mark("wale curves", &mut times);
    let mut params = StitchParams::new(args.stitch_width_mm, args.stitch_height_mm);
    params.apex_diffusion = !args.no_diffusion;
    if args.petgraph {
        params.solver = PathSolver::Petgraph;
    }
    let build = build_stitch_mesh(&curves, &params, &NoProgress)?;
    mark("stitch mesh", &mut times);
    let (map, stitch_mesh, report) = knitting_map(&build, &CourseParams::default(), &NoProgress)?;
    mark("knitting map", &mut times);
    if args.encode || args.out.is_some() {
        let json = map.to_json_bytes().into_diagnostic()?;
        let obj = stitch_mesh.to_obj_bytes();
        mark("encode json+obj", &mut times);
        let png = knitting_map_png(&map, &RenderOptions::default())?;
        mark("encode png", &mut times);
        if let Some(dir) = &args.out {
            std::fs::create_dir_all(dir).into_diagnostic()?;
            for (name, bytes) in [
                ("knitting_map.json", &json),
                ("stitch_mesh.obj", &obj),
                ("knitting_map.png", &png),
            ] {
                crate::atomic::write_atomic(&dir.join(name), bytes).into_diagnostic()?;
            }
        }
        println!(
            "outputs: knitting_map.json {:.1} MB, stitch_mesh.obj {:.1} MB, knitting_map.png {:.1} MB",
            json.len() as f64 / 1e6,
            obj.len() as f64 / 1e6,
            png.len() as f64 / 1e6
        );
    }

    let stitches = map.stitches.len() as f64;
    println!(
        "hemisphere r = {r} mm, {} triangles, {} cut(s), s_w × s_h = {} × {} mm, source {}, diffusion {}, solver {:?}",
        mesh.triangle_count(),
        field.cuts.len(),
        args.stitch_width_mm,
        args.stitch_height_mm,
        args.source,
        if params.apex_diffusion { "on" } else { "off" },
        params.solver
    );
    println!(
        "{} stitches ({} quads, {} apexes, {} supports), {} courses × {} wales, {} yarn regions, {} wale curves",
        map.stitches.len(),
        report.quads,
        report.apexes,
        report.supports,
        report.courses,
        report.wales,
        report.yarn_regions,
        curves.len()
    );
    let b = &build.report.bridges;
    println!(
        "bridges / s_w: mean {:.3}, p95 {:.3}, max {:.3}; apex spacing mean {:.2} mm ({:.2} s_w); λ enlargements {}",
        b.mean,
        b.p95,
        b.max,
        build.report.apex_spacing.mean_mm,
        build.report.apex_spacing.mean_stitch_widths,
        build.report.lambda_enlargements.len()
    );
    let mut pipeline = 0.0;
    for (name, t) in &times {
        println!("  {name:<16} {t:>8.3} s");
        if *name != "shape" && !name.starts_with("encode") {
            pipeline += t;
        }
    }
    let core: f64 = times
        .iter()
        .filter(|(n, _)| matches!(*n, "wale curves" | "stitch mesh" | "knitting map"))
        .map(|(_, t)| t)
        .sum();
    println!(
        "field → knitting map: {pipeline:.3} s ({:.0} stitches/s)",
        stitches / pipeline
    );
    println!(
        "wale curves → knitting map: {core:.3} s ({:.0} stitches/s)",
        stitches / core
    );
    Ok(())
}
