//! Speed of the geodesic field and of `prepare_field` on hemispheres of growing size.
//! Run: `cargo run --release --example field_speed` (prints figures; not a test).

use std::time::Instant;

use knitd::field::{compute_distance, prepare_field, FieldSource};
use knitd::mesh::shapes::Hemisphere;
use nalgebra::Vector3;

fn main() -> miette::Result<()> {
    let radius = 400.0;
    for edge in [8.0, 4.0, 2.0, 1.0] {
        let t = Instant::now();
        let mesh = Hemisphere {
            radius_mm: radius,
            edge_mm: edge,
        }
        .build()?;
        let build = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let point = compute_distance(&mesh, &FieldSource::Point(Vector3::new(radius, 0.0, 0.0)))?;
        let point_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let prepared = prepare_field(
            &mesh,
            &FieldSource::Boundary,
            1.25,
            &knitd::progress::NoProgress,
        )?;
        let prepare_s = t.elapsed().as_secs_f64();
        println!(
            "{:>8} triangles: build {:.3} s, field (point source) {:.3} s ({:.2} M tri/s), \
             prepare_field (boundary, {} cut) {:.3} s, max F {:.1} mm",
            mesh.triangle_count(),
            build,
            point_s,
            mesh.triangle_count() as f64 / point_s / 1e6,
            prepared.cuts.len(),
            prepare_s,
            point.max_abs()
        );
    }
    Ok(())
}
