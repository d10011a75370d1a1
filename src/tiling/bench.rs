//! `knitd bench tiling`: times tiling (and float analysis) on a synthetic knitting map at the
//! paper's long-sleeve scale (~800k stitches) and prints the figures.

use std::time::Instant;

use super::synthetic::{dome_heights, triple_peak_heights, SyntheticSheet};
use super::{floats, tile, PatternLibrary, SeamMode, TilingOptions};

/// Options of `knitd bench tiling`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Approximate number of stitches of the synthetic map.
    #[arg(long, default_value_t = 817_792)]
    pub stitches: usize,
    /// Short-row layout of the synthetic map.
    #[arg(long, value_enum, default_value_t = Layout::Dome)]
    pub layout: Layout,
    /// Longest float allowed (the paper's Shima: 11).
    #[arg(long, default_value_t = 11)]
    pub max_float: u32,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Layout {
    Dome,
    TriplePeak,
}

/// Runs the benchmark and prints one line per figure.
pub fn run(args: Args) -> miette::Result<()> {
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
    let t = Instant::now();
    let sheet = SyntheticSheet::new(&heights_for(wales.max(2)), s_w, s_h);
    let build = t.elapsed().as_secs_f64();
    let n = sheet.map.stitches.len();
    // Three bands of material levels across the wales, so there are regions and region seams.
    let levels: Vec<u8> = sheet
        .map
        .stitches
        .iter()
        .map(|s| (3 * s.wale as usize / wales.max(1)).min(2) as u8)
        .collect();
    let lib = PatternLibrary::bundled()?;
    lib.validate(args.max_float)?;
    println!(
        "tiling benchmark: {n} stitches, {wales} wales, layout {:?}",
        args.layout
    );
    println!("  synthetic map built in {build:.3} s");
    for mode in [SeamMode::Mst, SeamMode::Bfs] {
        let mut map = sheet.map.clone();
        let t = Instant::now();
        let report = tile(
            &mut map,
            &sheet.mesh,
            &levels,
            &lib,
            &TilingOptions {
                seams: mode,
                collect_seam_edges: false,
            },
        )?;
        let secs = t.elapsed().as_secs_f64();
        println!(
            "  tile ({mode:?}): {secs:.3} s ({:.0} stitches/s); seam MST {} edges / {:.1} mm, BFS {} edges / {:.1} mm; {} regions",
            n as f64 / secs,
            report.seam_mst.edges,
            report.seam_mst.mm,
            report.seam_bfs.edges,
            report.seam_bfs.mm,
            report.regions.len()
        );
        if mode == SeamMode::Mst {
            let t = Instant::now();
            let floats = floats::analyse(&map, args.max_float);
            println!(
                "  floats: {:.3} s; longest in-course firm {} soft {}, over limit {}",
                t.elapsed().as_secs_f64(),
                floats.longest_in_course_firm,
                floats.longest_in_course_soft,
                floats.over_limit.len()
            );
        }
    }
    println!("  (paper, Python on an i7-9700: 34.47 s for 817,792 stitches)");
    Ok(())
}
