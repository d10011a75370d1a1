//! Per-triangle course/wale frames from a distance field.
//!
//! The course direction is the direction in which the field grows (∇F: stitches of one course
//! stack along it), the wale direction runs along the isocurves, oriented `n × ∇F` like the wale
//! curves of the stitch stage.

use nalgebra::Vector3;

use crate::mesh::TriMesh;

/// An orthonormal frame on one triangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Unit gradient of the distance field (direction of increasing F).
    pub course: Vector3<f64>,
    /// Unit `normal × course`: the direction along the isocurves.
    pub wale: Vector3<f64>,
    /// Unit triangle normal (counter-clockwise corners seen from this side).
    pub normal: Vector3<f64>,
}

/// The gradient of the piecewise-linear field `f` (one value per vertex) on triangle `t`.
///
/// For a linear function on a triangle, ∇F = Σᵢ fᵢ (n × eᵢ) / (2A), with eᵢ the edge opposite
/// corner i taken counter-clockwise. Returns zero for a zero-area triangle.
pub fn triangle_gradient(mesh: &TriMesh, f: &[f64], t: usize) -> Vector3<f64> {
    let [i, j, k] = mesh.triangles[t];
    let [a, b, c] = mesh.corners(t);
    let scaled_normal = (b - a).cross(&(c - a)); // |·| = 2A
    let double_area_sq = scaled_normal.norm_squared();
    if double_area_sq == 0.0 {
        return Vector3::zeros();
    }
    let (fa, fb, fc) = (f[i as usize], f[j as usize], f[k as usize]);
    // n × e / (2A) with n = N/|N| and 2A = |N| equals N × e / |N|².
    (scaled_normal.cross(&(c - b)) * fa
        + scaled_normal.cross(&(a - c)) * fb
        + scaled_normal.cross(&(b - a)) * fc)
        / double_area_sq
}

/// The course/wale frame of every triangle for the field `distance` (one value per vertex).
///
/// Where the field is constant on a triangle (no gradient) the course direction falls back to
/// the triangle's first edge, so every frame is orthonormal; a zero-area triangle gets the z
/// axis as normal. Panics if `distance` has fewer entries than the mesh has vertices.
pub fn triangle_frames(mesh: &TriMesh, distance: &[f64]) -> Vec<Frame> {
    assert!(
        distance.len() >= mesh.vertex_count(),
        "one distance per vertex"
    );
    (0..mesh.triangle_count())
        .map(|t| {
            let [a, b, c] = mesh.corners(t);
            let normal = (b - a)
                .cross(&(c - a))
                .try_normalize(0.0)
                .unwrap_or_else(Vector3::z);
            let gradient = triangle_gradient(mesh, distance, t);
            // Project onto the triangle plane to remove rounding drift before normalising.
            let in_plane = gradient - normal * normal.dot(&gradient);
            let course = in_plane
                .try_normalize(1e-300)
                .or_else(|| {
                    let e = b - a;
                    (e - normal * normal.dot(&e)).try_normalize(0.0)
                })
                .unwrap_or_else(|| any_perpendicular(&normal));
            let wale = normal.cross(&course);
            Frame {
                course,
                wale,
                normal,
            }
        })
        .collect()
}

/// A unit vector perpendicular to the unit vector `n`.
fn any_perpendicular(n: &Vector3<f64>) -> Vector3<f64> {
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    // `helper` is not parallel to `n`, so the cross product is non-zero.
    n.cross(&helper).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_of_linear_field_is_exact() {
        let mesh = TriMesh::new(
            vec![
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(2.0, 0.0, 0.0),
                Vector3::new(0.5, 1.5, 0.0),
            ],
            vec![[0, 1, 2]],
        );
        // F = 3x - 2y + 1
        let f: Vec<f64> = mesh
            .positions
            .iter()
            .map(|p| 3.0 * p.x - 2.0 * p.y + 1.0)
            .collect();
        let g = triangle_gradient(&mesh, &f, 0);
        assert!((g - Vector3::new(3.0, -2.0, 0.0)).norm() < 1e-12);
        let frame = triangle_frames(&mesh, &f)[0];
        assert!((frame.course - Vector3::new(3.0, -2.0, 0.0).normalize()).norm() < 1e-12);
        assert!((frame.normal - Vector3::z()).norm() < 1e-12);
        assert!((frame.wale - Vector3::z().cross(&frame.course)).norm() < 1e-12);
    }

    #[test]
    fn frames_are_orthonormal_even_for_flat_fields() {
        let mesh = TriMesh::new(
            vec![
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(0.0, 1.0, 0.0),
                Vector3::new(0.0, 0.0, 1.0),
            ],
            vec![[0, 1, 2]],
        );
        let frame = triangle_frames(&mesh, &[5.0, 5.0, 5.0])[0];
        for v in [frame.course, frame.wale, frame.normal] {
            assert!((v.norm() - 1.0).abs() < 1e-12);
        }
        assert!(frame.course.dot(&frame.wale).abs() < 1e-12);
        assert!(frame.course.dot(&frame.normal).abs() < 1e-12);
        assert!((frame.normal - Vector3::x()).norm() < 1e-12);
    }
}
