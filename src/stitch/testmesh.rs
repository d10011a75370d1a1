//! Small analytic meshes for unit tests (the procedural garment shapes live in `mesh::shapes`).

use nalgebra::Vector3;

use crate::mesh::TriMesh;

/// A `w × h` mm sheet in the z = 0 plane, `nx × ny` cells, two triangles each, normal +z.
pub fn sheet(w: f64, h: f64, nx: usize, ny: usize) -> TriMesh {
    let mut positions = Vec::new();
    for j in 0..=ny {
        for i in 0..=nx {
            positions.push(Vector3::new(
                w * i as f64 / nx as f64,
                h * j as f64 / ny as f64,
                0.0,
            ));
        }
    }
    let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    let mut triangles = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            triangles.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            triangles.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    TriMesh::new(positions, triangles)
}

/// Upper hemisphere of radius `r` (pole at +z, boundary on the equator), `rings` latitude
/// rings and `segments` longitude segments, outward normals.
pub fn hemisphere(r: f64, rings: usize, segments: usize) -> TriMesh {
    let mut positions = vec![Vector3::new(0.0, 0.0, r)];
    for i in 1..=rings {
        let theta = std::f64::consts::FRAC_PI_2 * i as f64 / rings as f64;
        for j in 0..segments {
            let phi = std::f64::consts::TAU * j as f64 / segments as f64;
            positions.push(Vector3::new(
                r * theta.sin() * phi.cos(),
                r * theta.sin() * phi.sin(),
                r * theta.cos(),
            ));
        }
    }
    let ring = |i: usize, j: usize| (1 + (i - 1) * segments + j % segments) as u32;
    let mut triangles = Vec::new();
    for j in 0..segments {
        triangles.push([0, ring(1, j), ring(1, j + 1)]);
    }
    for i in 1..rings {
        for j in 0..segments {
            let (a, b, c, d) = (
                ring(i, j),
                ring(i + 1, j),
                ring(i + 1, j + 1),
                ring(i, j + 1),
            );
            triangles.push([a, b, c]);
            triangles.push([a, c, d]);
        }
    }
    TriMesh::new(positions, triangles)
}

/// Exact geodesic distance on a sphere of radius `r` centred at the origin from the point `p`.
pub fn sphere_distance(mesh: &TriMesh, p: Vector3<f64>, r: f64) -> Vec<f64> {
    let pn = p.normalize();
    mesh.positions
        .iter()
        .map(|x| r * pn.dot(&x.normalize()).clamp(-1.0, 1.0).acos())
        .collect()
}
