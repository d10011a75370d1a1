//! `knitd bench field`: the speed of the geodesic field (window propagation, see
//! [`crate::field::geodesic`]) on the garments issue 10 names — hemispheres of about 20k and 280k
//! triangles (the second is the compensation stream's r = 300 mm, 2 mm case), the triple peak
//! and a saddle — from a boundary point and from the whole boundary. Prints wall-clock seconds,
//! the thread's CPU seconds (the machine is shared: wall time includes waiting for a core),
//! windows, merges, repairs and the straight-line check. A benchmark, not a test.

use std::time::Instant;

use nalgebra::Vector3;

use crate::field::{compute_distance, straight_line_check, FieldSource};
use crate::mesh::shapes::{Hemisphere, TriplePeak};
use crate::mesh::TriMesh;

/// Options of `knitd bench field`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Repeat each case this many times and print the fastest run.
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Only the cases whose name contains this text.
    #[arg(long)]
    pub only: Option<String>,
}

/// CPU time of the calling thread in seconds (Linux; `None` elsewhere).
fn thread_cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let nanos: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(nanos * 1e-9)
}

/// A saddle z = (x² − y²)/150 over 200 × 200 mm on a grid of `edge` mm.
fn saddle(edge: f64) -> TriMesh {
    let n = (200.0 / edge).round().max(1.0) as usize;
    let mut positions = Vec::with_capacity((n + 1) * (n + 1));
    for j in 0..=n {
        for i in 0..=n {
            let (x, y) = (200.0 * i as f64 / n as f64, 200.0 * j as f64 / n as f64);
            positions.push(Vector3::new(
                x,
                y,
                ((x - 100.0).powi(2) - (y - 100.0).powi(2)) / 150.0,
            ));
        }
    }
    let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut triangles = Vec::with_capacity(2 * n * n);
    for j in 0..n {
        for i in 0..n {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i, j + 1), id(i + 1, j + 1));
            triangles.push([a, b, d]);
            triangles.push([a, d, c]);
        }
    }
    TriMesh::new(positions, triangles)
}

/// Runs the field benchmark and prints its figures.
pub fn run(args: Args) -> miette::Result<()> {
    let hemisphere = |radius_mm: f64, edge_mm: f64| Hemisphere { radius_mm, edge_mm }.build();
    let cases: Vec<(&str, TriMesh, FieldSource)> = vec![
        (
            "hemisphere-20k-point",
            hemisphere(300.0, 7.5)?,
            FieldSource::Point(Vector3::new(300.0, 0.0, 0.0)),
        ),
        (
            "hemisphere-20k-boundary",
            hemisphere(300.0, 7.5)?,
            FieldSource::Boundary,
        ),
        (
            "triple-peak-20k-corner",
            TriplePeak {
                edge_mm: 2.0,
                ..TriplePeak::default()
            }
            .build()?,
            FieldSource::Point(Vector3::new(-100.0, -100.0, 0.0)),
        ),
        (
            "saddle-20k-point",
            saddle(2.0),
            FieldSource::Point(Vector3::new(0.0, 37.0, 0.0)),
        ),
        (
            "hemisphere-283k-point",
            hemisphere(300.0, 2.0)?,
            FieldSource::Point(Vector3::new(300.0, 0.0, 0.0)),
        ),
        (
            "hemisphere-283k-boundary",
            hemisphere(300.0, 2.0)?,
            FieldSource::Boundary,
        ),
    ];
    println!(
        "{:<26} {:>9} {:>9} {:>9} {:>10} {:>8} {:>8} {:>12}",
        "case", "triangles", "wall s", "cpu s", "windows", "merged", "repaired", "below line"
    );
    for (name, mesh, source) in cases {
        if args.only.as_deref().is_some_and(|o| !name.contains(o)) {
            continue;
        }
        let mut best: Option<(f64, Option<f64>)> = None;
        let mut field = None;
        for _ in 0..args.repeat.max(1) {
            let cpu = thread_cpu_seconds();
            let start = Instant::now();
            let f = compute_distance(&mesh, &source)?;
            let wall = start.elapsed().as_secs_f64();
            let cpu = cpu.zip(thread_cpu_seconds()).map(|(a, b)| b - a);
            if best.is_none_or(|(w, _)| wall < w) {
                best = Some((wall, cpu));
            }
            field = Some(f);
        }
        let (Some((wall, cpu)), Some(field)) = (best, field) else {
            continue;
        };
        let check = straight_line_check(&mesh, &field.source, &field.distance);
        println!(
            "{:<26} {:>9} {:>9.3} {:>9} {:>10} {:>8} {:>8} {:>5}/{:<6}",
            name,
            mesh.triangle_count(),
            wall,
            cpu.map_or("n/a".to_string(), |c| format!("{c:.3}")),
            field.stats.windows,
            field.stats.merges,
            field.stats.repaired,
            check.vertices_below,
            check.vertices_checked,
        );
    }
    Ok(())
}
