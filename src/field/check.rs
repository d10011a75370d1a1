//! The field's own accuracy check: no path on the surface is shorter than the straight line, so
//! every vertex's distance must be at least its straight 3D distance to the source. A field
//! that unfolds paths across faces they do not cross fails it (the fault issue 10 found), the
//! exact propagation of [`super::geodesic`] passes it by construction.

use nalgebra::Vector3;
use serde::Serialize;

use super::ResolvedSource;
use crate::mesh::TriMesh;

/// At most this many (vertex, source piece) distance evaluations: beyond it, an evenly spaced
/// sample of the vertices is checked (the report says how many).
pub const CHECK_BUDGET: usize = 4_000_000;

/// The result of [`straight_line_check`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StraightLineCheck {
    /// Vertices compared with their straight-line distance to the source.
    pub vertices_checked: usize,
    /// How many of them have |F| below it (0 for a correct field).
    pub vertices_below: usize,
    /// The largest amount |F| falls below it (mm; 0 for a correct field).
    pub max_below_mm: f64,
}

/// The source's points and segments in space (on `mesh`).
fn source_segments(mesh: &TriMesh, source: &ResolvedSource) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let p = |v: u32| mesh.positions[v as usize];
    let mut out: Vec<(Vector3<f64>, Vector3<f64>)> = Vec::new();
    out.extend(source.vertices.iter().map(|&v| (p(v), p(v))));
    out.extend(source.edges.iter().map(|&[a, b]| (p(a), p(b))));
    out.extend(source.edge_points.iter().map(|&([a, b], t)| {
        let q = p(a) + (p(b) - p(a)) * t;
        (q, q)
    }));
    for &(f, [b0, b1]) in &source.face_segments {
        let Some(tri) = mesh.triangles.get(f as usize) else {
            continue;
        };
        let at = |b: [f64; 3]| (0..3).fold(Vector3::zeros(), |acc, i| acc + p(tri[i]) * b[i]);
        out.push((at(b0), at(b1)));
    }
    out
}

/// Distance from `x` to the segment `a`–`b`.
fn to_segment(x: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((x - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (x - (a + ab * t)).norm()
}

/// Compares |F| with the straight 3D distance to the source at every vertex (or an evenly
/// spaced sample when that would exceed [`CHECK_BUDGET`]). Vertices used by no face are skipped.
pub fn straight_line_check(
    mesh: &TriMesh,
    source: &ResolvedSource,
    distance: &[f64],
) -> StraightLineCheck {
    let segments = source_segments(mesh, source);
    let n = mesh.vertex_count().min(distance.len());
    if segments.is_empty() || n == 0 {
        return StraightLineCheck::default();
    }
    let mut used = vec![false; n];
    for tri in &mesh.triangles {
        for &v in tri {
            if let Some(u) = used.get_mut(v as usize) {
                *u = true;
            }
        }
    }
    let stride = (n * segments.len()).div_ceil(CHECK_BUDGET).max(1);
    let mut check = StraightLineCheck::default();
    for v in (0..n).step_by(stride).filter(|&v| used[v]) {
        let x = mesh.positions[v];
        let straight = segments
            .iter()
            .fold(f64::INFINITY, |m, (a, b)| m.min(to_segment(&x, a, b)));
        check.vertices_checked += 1;
        let below = straight - distance[v].abs();
        // Rounding of the two computations: a relative hair.
        if below > 1e-9 * straight.max(1.0) {
            check.vertices_below += 1;
            check.max_below_mm = check.max_below_mm.max(below);
        }
    }
    check
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{compute_distance, FieldSource};
    use crate::mesh::shapes::Sheet;

    #[test]
    fn flags_a_field_below_the_straight_line() {
        let mesh = Sheet {
            width_mm: 40.0,
            height_mm: 30.0,
            edge_mm: 5.0,
        }
        .build()
        .expect("valid");
        let source = FieldSource::Point(Vector3::new(12.0, 0.0, 0.0));
        let field = compute_distance(&mesh, &source).expect("field");
        let good = straight_line_check(&mesh, &field.source, &field.distance);
        assert_eq!(good.vertices_checked, mesh.vertex_count());
        assert_eq!(good.vertices_below, 0);
        let mut short = field.distance.clone();
        let far = short.len() - 1;
        short[far] *= 0.9;
        let bad = straight_line_check(&mesh, &field.source, &short);
        assert_eq!(bad.vertices_below, 1);
        assert!((bad.max_below_mm - 0.1 * field.distance[far]).abs() < 1e-9);
    }
}
