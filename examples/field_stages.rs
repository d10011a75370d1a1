//! Per-stage timings of the field on one large hemisphere (adjacency, fans, layouts,
//! propagation).
//! Run: `cargo run --release --example field_stages [edge_mm]` (prints figures; not a test).

use std::time::Instant;

use knitd::field::fan::Fans;
use knitd::field::geodesic::propagate;
use knitd::field::layout::Layouts;
use knitd::field::FieldSource;
use knitd::mesh::shapes::Hemisphere;
use knitd::mesh::Adjacency;
use nalgebra::Vector3;

fn main() -> miette::Result<()> {
    let edge: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1.4);
    let mesh = Hemisphere {
        radius_mm: 400.0,
        edge_mm: edge,
    }
    .build()?;
    let t = Instant::now();
    let adjacency = Adjacency::new(&mesh)?;
    let adjacency_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let fans = Fans::new(&mesh, &adjacency)?;
    let fans_s = t.elapsed().as_secs_f64();
    let source = FieldSource::Point(Vector3::new(400.0, 0.0, 0.0)).resolve(&mesh, &adjacency)?;
    let t = Instant::now();
    let layouts = Layouts::new(&mesh, &adjacency);
    let layouts_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let result = propagate(
        &mesh,
        &adjacency,
        &fans,
        &layouts,
        &source,
        &knitd::progress::NoProgress,
    );
    let propagate_s = t.elapsed().as_secs_f64();
    println!(
        "{} triangles: adjacency {adjacency_s:.3} s, fans {fans_s:.3} s, layouts {layouts_s:.3} s, \
         propagation {propagate_s:.3} s ({} windows, {} merged, {} pseudo-sources), max F {:.1} mm",
        mesh.triangle_count(),
        result.windows,
        result.merges,
        result.pseudo_sources,
        result.distance.iter().fold(0.0f64, |m, d| m.max(*d))
    );
    Ok(())
}
