//! Procedural garments and bodies with known answers, for the simulator's validation tests and
//! its benchmark: flat sheets, tubes, an inclined plane, a sphere and cylinders that bulge.
//!
//! All lengths in millimetres; meshes are oriented with outward normals (bodies) or with the
//! normal on the +normal side given (sheets).

use nalgebra::Vector3;

use crate::body::BodyTrack;
use crate::mesh::TriMesh;

/// A flat `width × height` sheet with `nu × nv` cells spanned by the unit axes `u` and `v`
/// from `origin`; diagonals alternate so the mesh has no preferred shear direction. Normals
/// point along `u × v`.
pub fn sheet(
    origin: Vector3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
    width: f64,
    height: f64,
    nu: usize,
    nv: usize,
) -> TriMesh {
    let mut positions = Vec::with_capacity((nu + 1) * (nv + 1));
    for j in 0..=nv {
        for i in 0..=nu {
            positions.push(
                origin + u * (width * i as f64 / nu as f64) + v * (height * j as f64 / nv as f64),
            );
        }
    }
    let id = |i: usize, j: usize| (j * (nu + 1) + i) as u32;
    let mut triangles = Vec::with_capacity(2 * nu * nv);
    for j in 0..nv {
        for i in 0..nu {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            if (i + j) % 2 == 0 {
                triangles.push([a, b, c]);
                triangles.push([a, c, d]);
            } else {
                triangles.push([a, b, d]);
                triangles.push([b, c, d]);
            }
        }
    }
    TriMesh::new(positions, triangles)
}

/// A tube (open cylinder) of `radius` around the z axis from `z0` to `z0 + length`, with
/// `around` vertices per ring and `along` cells along the axis; normals point outward.
pub fn tube(radius: f64, z0: f64, length: f64, around: usize, along: usize) -> TriMesh {
    tube_with_radius(z0, length, around, along, |_| radius)
}

/// A tube whose radius varies with z.
pub fn tube_with_radius(
    z0: f64,
    length: f64,
    around: usize,
    along: usize,
    radius: impl Fn(f64) -> f64,
) -> TriMesh {
    let mut positions = Vec::with_capacity(around * (along + 1));
    for j in 0..=along {
        let z = z0 + length * j as f64 / along as f64;
        let r = radius(z);
        // Stagger alternate rings by half a cell for near-equilateral triangles.
        let shift = if j % 2 == 0 { 0.0 } else { 0.5 };
        for i in 0..around {
            let phi = std::f64::consts::TAU * (i as f64 + shift) / around as f64;
            positions.push(Vector3::new(r * phi.cos(), r * phi.sin(), z));
        }
    }
    let id = |i: usize, j: usize| (j * around + i % around) as u32;
    let mut triangles = Vec::with_capacity(2 * around * along);
    for j in 0..along {
        for i in 0..around {
            if j % 2 == 0 {
                // Upper ring is shifted forward by half a cell.
                triangles.push([id(i, j), id(i + 1, j), id(i, j + 1)]);
                triangles.push([id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
            } else {
                triangles.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                triangles.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
    }
    TriMesh::new(positions, triangles)
}

/// A UV sphere of `radius` around `center` with outward normals.
pub fn sphere(center: Vector3<f64>, radius: f64, rings: usize, segments: usize) -> TriMesh {
    let mut positions = vec![center + Vector3::new(0.0, 0.0, radius)];
    for r in 1..rings {
        let theta = std::f64::consts::PI * r as f64 / rings as f64;
        for s in 0..segments {
            let phi = std::f64::consts::TAU * s as f64 / segments as f64;
            positions.push(
                center
                    + Vector3::new(
                        theta.sin() * phi.cos(),
                        theta.sin() * phi.sin(),
                        theta.cos(),
                    ) * radius,
            );
        }
    }
    positions.push(center - Vector3::new(0.0, 0.0, radius));
    let south = (positions.len() - 1) as u32;
    let ring = |r: usize, s: usize| (1 + (r - 1) * segments + s % segments) as u32;
    let mut triangles = Vec::new();
    for s in 0..segments {
        triangles.push([0, ring(1, s), ring(1, s + 1)]);
        triangles.push([south, ring(rings - 1, s + 1), ring(rings - 1, s)]);
    }
    for r in 1..rings - 1 {
        for s in 0..segments {
            triangles.push([ring(r, s), ring(r + 1, s), ring(r + 1, s + 1)]);
            triangles.push([ring(r, s), ring(r + 1, s + 1), ring(r, s + 1)]);
        }
    }
    TriMesh::new(positions, triangles)
}

/// A body that holds `mesh` still at the pose times `times`.
pub fn still_body(mesh: &TriMesh, times: Vec<f64>) -> BodyTrack {
    BodyTrack {
        triangles: mesh.triangles.clone(),
        frames: vec![mesh.positions.clone(); times.len()],
        times,
    }
}

/// A body whose surface is `shape(t)` at each pose time (one topology for all).
pub fn moving_body(times: Vec<f64>, shape: impl Fn(f64) -> TriMesh) -> BodyTrack {
    let first = shape(times.first().copied().unwrap_or(0.0));
    let frames = times.iter().map(|&t| shape(t).positions).collect();
    BodyTrack {
        triangles: first.triangles,
        frames,
        times,
    }
}

/// Per triangle, the unit direction `along(centroid)` projected into the triangle's plane (the
/// course direction a caller would get from ∇F).
pub fn directions_in_plane(
    mesh: &TriMesh,
    along: impl Fn(&Vector3<f64>) -> Vector3<f64>,
) -> Vec<Vector3<f64>> {
    (0..mesh.triangle_count())
        .map(|t| {
            let [a, b, c] = mesh.corners(t);
            let n = (b - a).cross(&(c - a)).normalize();
            let d = along(&((a + b + c) / 3.0));
            (d - n * n.dot(&d)).normalize()
        })
        .collect()
}

/// The circumferential direction around the z axis at `p` (counter-clockwise seen from +z).
pub fn around_z(p: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(-p.y, p.x, 0.0)
}
