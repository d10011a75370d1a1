//! `knitd bench field`: the speed of the geodesic field (window propagation, see
//! [`crate::field::geodesic`]) on the garments issue 10 names — hemispheres of about 20k and 280k
//! triangles (the second is the compensation stream's r = 300 mm, 2 mm case), the triple peak
//! and a saddle — from a boundary point and from the whole boundary. Prints wall-clock seconds,
//! the thread's CPU seconds (the machine is shared: wall time includes waiting for a core),
//! the time limit, windows and merges, the outside exact reference's time on the same
//! mesh (PyPI gdist, Kirsanov's MMP in C++; `--no-gdist` leaves it out) with knitd's mean and
//! max error against it (of the largest distance), and the straight-line check (vertices below
//! / checked). A benchmark, not a test.

use std::time::Instant;

use nalgebra::Vector3;

use super::gdist::exact_distances;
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
    /// Do not run the outside exact reference (PyPI gdist) beside knitd.
    #[arg(long)]
    pub no_gdist: bool,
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

/// One benchmark case: a garment, a source and the time limit for its size.
struct Case {
    name: &'static str,
    /// Built only when the case runs (`--only` leaves the 283k-triangle meshes unbuilt).
    mesh: Box<dyn Fn() -> miette::Result<TriMesh>>,
    source: FieldSource,
    /// Issue 10: a 20k-triangle garment's field in under 0.2 s, a 280k-triangle one's in 2 s.
    limit_s: f64,
}

/// Runs the field benchmark and prints its figures: knitd's time beside the limit and
/// beside the outside exact reference (gdist) on the same mesh, and knitd's error against it.
pub fn run(args: Args) -> miette::Result<()> {
    let hemisphere = |radius_mm: f64, edge_mm: f64| -> Box<dyn Fn() -> miette::Result<TriMesh>> {
        Box::new(move || Ok(Hemisphere { radius_mm, edge_mm }.build()?))
    };
    let rim = || FieldSource::Point(Vector3::new(300.0, 0.0, 0.0));
    let cases = vec![
        Case {
            name: "hemisphere-20k-point",
            mesh: hemisphere(300.0, 7.5),
            source: rim(),
            limit_s: 0.2,
        },
        Case {
            name: "hemisphere-20k-boundary",
            mesh: hemisphere(300.0, 7.5),
            source: FieldSource::Boundary,
            limit_s: 0.2,
        },
        Case {
            name: "triple-peak-20k-corner",
            mesh: Box::new(|| {
                Ok(TriplePeak {
                    edge_mm: 2.0,
                    ..TriplePeak::default()
                }
                .build()?)
            }),
            source: FieldSource::Point(Vector3::new(-100.0, -100.0, 0.0)),
            limit_s: 0.2,
        },
        Case {
            name: "saddle-20k-point",
            mesh: Box::new(|| Ok(saddle(2.0))),
            source: FieldSource::Point(Vector3::new(0.0, 37.0, 0.0)),
            limit_s: 0.2,
        },
        Case {
            name: "hemisphere-283k-point",
            mesh: hemisphere(300.0, 2.0),
            source: rim(),
            limit_s: 2.0,
        },
        Case {
            name: "hemisphere-283k-boundary",
            mesh: hemisphere(300.0, 2.0),
            source: FieldSource::Boundary,
            limit_s: 2.0,
        },
    ];
    let scratch = tempfile::tempdir()
        .map_err(|e| miette::miette!("cannot make a folder for the gdist files: {e}"))?;
    println!(
        "{:<25} {:>9} {:>8} {:>8} {:>7} {:>9} {:>9} {:>8} {:>9} {:>9} {:>11}",
        "case",
        "triangles",
        "wall s",
        "cpu s",
        "limit s",
        "windows",
        "merged",
        "gdist s",
        "mean err",
        "max err",
        "below line"
    );
    for case in cases {
        if args.only.as_deref().is_some_and(|o| !case.name.contains(o)) {
            continue;
        }
        let Case {
            name,
            mesh,
            source,
            limit_s,
        } = case;
        let mesh = mesh()?;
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
        // The outside reference on the same mesh and source (skipped with --no-gdist; a missing
        // gdist is said on the line, the bench goes on).
        let (gdist_s, mean, max) = if args.no_gdist {
            ("-".to_string(), "-".to_string(), "-".to_string())
        } else {
            match exact_distances(scratch.path(), name, &mesh, &source) {
                Ok(exact) => {
                    let scale = exact.distance.iter().fold(0.0f64, |m, d| m.max(*d));
                    let errors: Vec<f64> = field
                        .distance
                        .iter()
                        .zip(&exact.distance)
                        .map(|(f, e)| (f.abs() - e).abs() / scale.max(f64::MIN_POSITIVE))
                        .collect();
                    let mean = errors.iter().sum::<f64>() / errors.len().max(1) as f64;
                    let max = errors.iter().fold(0.0f64, |m, e| m.max(*e));
                    (
                        format!("{:.3}", exact.seconds),
                        format!("{:.4}%", 100.0 * mean),
                        format!("{:.4}%", 100.0 * max),
                    )
                }
                Err(e) => {
                    eprintln!("{name}: {e:?}");
                    ("n/a".to_string(), "n/a".to_string(), "n/a".to_string())
                }
            }
        };
        println!(
            "{:<25} {:>9} {:>8.3} {:>8} {:>7.1} {:>9} {:>9} {:>8} {:>9} {:>9} {:>11}",
            name,
            mesh.triangle_count(),
            wall,
            cpu.map_or("n/a".to_string(), |c| format!("{c:.3}")),
            limit_s,
            field.stats.windows,
            field.stats.merges,
            gdist_s,
            mean,
            max,
            format!("{}/{}", check.vertices_below, check.vertices_checked),
        );
    }
    Ok(())
}
