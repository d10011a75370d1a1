//! `knitd bench tiling`: times stitch-size compensation on a garment-sized mesh and tiling
//! (with float analysis) on a knitting map at the paper's long-sleeve scale (~800k stitches),
//! and prints the figures. Wall-clock and CPU seconds are both printed: the machine is shared,
//! and CPU time is the figure that does not depend on the neighbours.

use std::time::Instant;

use crate::compensate::{scales_from_levels, solve_inverse_geometry, CompensateOptions};
use crate::field::{compute_distance, triangle_frames, FieldSource};
use crate::knitmap::{KnittingMap, StitchMesh};
use crate::mesh::shapes::Hemisphere;

use crate::material::PatternLibrary;
use crate::progress::NoProgress;
use crate::tiling::synthetic::{dome_heights, triple_peak_heights, SyntheticSheet};
use crate::tiling::{floats, tile, SeamMode, TilingOptions};

/// Options of `knitd bench tiling`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Approximate number of stitches of the synthetic knitting map.
    #[arg(long, default_value_t = 817_792)]
    pub stitches: usize,
    /// Short-row layout of the synthetic map.
    #[arg(long, value_enum, default_value_t = Layout::Dome)]
    pub layout: Layout,
    /// Longest float allowed (the paper's Shima: 11).
    #[arg(long, default_value_t = 11)]
    pub max_float: u32,
    /// Approximate triangle count of the hemisphere used to time the compensation (the paper's
    /// long sleeve has 23,465).
    #[arg(long, default_value_t = 23_465)]
    pub triangles: usize,
    /// Also tile a real knitting map: a hemisphere of this radius through the whole pipeline
    /// (stitch mesh 3 × 2 mm; slow for large radii).
    #[arg(long)]
    pub real_hemisphere_mm: Option<f64>,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Layout {
    Dome,
    TriplePeak,
}

/// CPU seconds this process has run (Linux `/proc/self/schedstat`, nanoseconds); `None`
/// elsewhere.
fn cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// Wall and CPU seconds of `f`.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64, Option<f64>) {
    let cpu0 = cpu_seconds();
    let t = Instant::now();
    let out = f();
    let wall = t.elapsed().as_secs_f64();
    let cpu = cpu0.and_then(|c0| cpu_seconds().map(|c1| c1 - c0));
    (out, wall, cpu)
}

fn cpu_text(cpu: Option<f64>) -> String {
    cpu.map_or_else(|| "n/a".to_string(), |c| format!("{c:.3} s"))
}

/// Runs the benchmark and prints one line per figure.
pub fn run(args: Args) -> miette::Result<()> {
    let lib = PatternLibrary::bundled()?;
    lib.validate(args.max_float)?;
    bench_compensation(&args, &lib)?;
    let (s_w, s_h) = (1.25, 1.0);
    let heights_for = |wales: usize| {
        let peak = wales as f64 * 0.8;
        match args.layout {
            Layout::Dome => dome_heights(wales, peak, s_h),
            Layout::TriplePeak => triple_peak_heights(wales, peak, s_h),
        }
    };
    // Stitch count grows with wales²: size the sheet from a small probe.
    let probe = 200usize;
    let probe_count = SyntheticSheet::new(&heights_for(probe), s_w, s_h)
        .map
        .stitches
        .len();
    let wales =
        ((args.stitches as f64 / probe_count as f64).sqrt() * probe as f64).round() as usize;
    let wales = wales.max(2);
    let (sheet, wall, _) = timed(|| SyntheticSheet::new(&heights_for(wales), s_w, s_h));
    println!(
        "tiling: synthetic {:?} map, {} stitches, {wales} wales (built in {wall:.2} s)",
        args.layout,
        sheet.map.stitches.len()
    );
    // Three bands of material levels across the wales: regions and region boundaries.
    let levels: Vec<u8> = sheet
        .map
        .stitches
        .iter()
        .map(|s| (3 * s.wale as usize / wales).min(2) as u8)
        .collect();
    bench_tiling(&sheet.map, &sheet.mesh, &levels, &lib, args.max_float)?;

    if let Some(radius) = args.real_hemisphere_mm {
        let mesh = Hemisphere {
            radius_mm: radius,
            edge_mm: (radius / 15.0).max(2.0),
        }
        .build()?;
        let levels = crate::design::material::MaterialSpec::uniform(0)
            .levels(&mesh)
            .map_err(miette::Report::new)?;
        let params = crate::pipeline::SurfaceParams::new(3.0, 2.0, args.max_float);
        let (plan, wall, cpu) = timed(|| {
            crate::pipeline::plan_surface(
                &mesh,
                &FieldSource::Boundary,
                &levels,
                &lib,
                &params,
                &crate::progress::NoProgress,
            )
        });
        let plan = plan?;
        println!(
            "real hemisphere r = {radius} mm: whole SJJ plan {wall:.2} s (cpu {}), {} stitches",
            cpu_text(cpu),
            plan.map.stitches.len()
        );
        let stitch_levels = plan.stitch_levels.clone();
        bench_tiling(
            &plan.map,
            &plan.stitch_mesh,
            &stitch_levels,
            &lib,
            args.max_float,
        )?;
    }
    println!("(paper, Python on an i7-9700: tiling 34.47 s for 817,792 stitches)");
    Ok(())
}

fn bench_compensation(args: &Args, lib: &PatternLibrary) -> miette::Result<()> {
    // A hemisphere's triangle count is about 4.05 r²/h²·… — size it from a probe, as above.
    let probe = Hemisphere {
        radius_mm: 100.0,
        edge_mm: 10.0,
    }
    .build()?;
    let scale = (probe.triangle_count() as f64 / args.triangles.max(1) as f64).sqrt();
    let mesh = Hemisphere {
        radius_mm: 100.0,
        edge_mm: 10.0 * scale,
    }
    .build()?;
    let field = compute_distance(&mesh, &FieldSource::Boundary)?;
    let frames = triangle_frames(&mesh, &field.distance);
    // Soft crown, medium band, firm rim.
    let levels: Vec<u8> = (0..mesh.triangle_count())
        .map(|t| {
            let [a, b, c] = mesh.corners(t);
            let z = (a.z + b.z + c.z) / 3.0;
            if z > 70.0 {
                2
            } else if z > 35.0 {
                1
            } else {
                0
            }
        })
        .collect();
    let scales = scales_from_levels(&levels, lib)?;
    let (solved, wall, cpu) = timed(|| {
        solve_inverse_geometry(
            &mesh,
            &frames,
            &scales,
            &CompensateOptions::default(),
            &NoProgress,
        )
    });
    let solved = solved?;
    println!(
        "compensation: {} triangles, {} vertices: {wall:.3} s (cpu {}), {} iterations, residual {:.2e} mm",
        mesh.triangle_count(),
        mesh.vertex_count(),
        cpu_text(cpu),
        solved.iterations,
        solved.residual_mm
    );
    Ok(())
}

fn bench_tiling(
    map: &KnittingMap,
    mesh: &StitchMesh,
    levels: &[u8],
    lib: &PatternLibrary,
    max_float: u32,
) -> miette::Result<()> {
    let n = map.stitches.len();
    for mode in [SeamMode::Mst, SeamMode::Bfs] {
        let mut map = map.clone();
        let options = TilingOptions {
            seams: mode,
            collect_seam_edges: false,
        };
        let (report, wall, cpu) =
            timed(|| tile(&mut map, mesh, levels, lib, &options, &NoProgress));
        let report = report?;
        println!(
            "  tile ({mode:?}): {wall:.3} s (cpu {}), {:.0} stitches/s; seam MST {} edges / {:.0} mm, BFS {} edges / {:.0} mm; {} regions",
            cpu_text(cpu),
            n as f64 / wall,
            report.seam_mst.edges,
            report.seam_mst.mm,
            report.seam_bfs.edges,
            report.seam_bfs.mm,
            report.regions.len()
        );
        if mode == SeamMode::Mst {
            let (f, wall, cpu) = timed(|| floats::analyse(&map, max_float));
            println!(
                "  floats: {wall:.3} s (cpu {}); longest in-course firm {} soft {}, between courses firm {} soft {}, {} over the limit",
                cpu_text(cpu),
                f.longest_in_course_firm,
                f.longest_in_course_soft,
                f.longest_between_courses_firm,
                f.longest_between_courses_soft,
                f.over_limit.len()
            );
        }
    }
    Ok(())
}
