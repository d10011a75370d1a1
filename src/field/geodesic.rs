//! Geodesic distance by Dijkstra-ordered virtual-source propagation.
//!
//! Each vertex keeps, besides its distance d, the *virtual source* its shortest path comes
//! from, unfolded flat along the path: a point at distance ρ in direction φ (a fan angle, see
//! [`super::fan`]) from the vertex, plus the length σ of the path up to that point (σ > 0 when
//! the path bends around a saddle or boundary vertex, which then acts as a pseudo-source), so
//! that d = σ + ρ. When a vertex is settled its source is unfolded into each of its faces and
//! the straight segment from it to the face's other corners is taken if it crosses the edge
//! opposite — the exact planar distance; otherwise the path bends at the vertex (d + |edge|).
//! On a developable surface this is exact; on curved ones the error is that of unfolding
//! across a few triangles (Trettner, Bommes & Kobbelt 2021, "Geodesic distance computation via
//! virtual source propagation", use the same idea). Cost: O(n log n), a few dozen flops per
//! corner.

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;
use std::f64::consts::PI;

use nalgebra::{Vector2, Vector3};

use super::fan::Fans;
use super::source::ResolvedSource;
use crate::mesh::{Adjacency, TriMesh, NO_FACE};

/// A distance ordered by `total_cmp`, for the heap.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Key(f64);
impl Eq for Key {}
impl PartialOrd for Key {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Key {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// Per-vertex propagation state.
struct State {
    dist: Vec<f64>,
    sigma: Vec<f64>,
    rho: Vec<f64>,
    phi: Vec<f64>,
    done: Vec<bool>,
    heap: BinaryHeap<Reverse<(Key, u32)>>,
}

impl State {
    /// Offers a path of length `sigma + rho` to `v`; keeps it if shorter.
    fn offer(&mut self, v: u32, sigma: f64, rho: f64, phi: f64) {
        let i = v as usize;
        let d = sigma + rho;
        // The margin keeps rounding noise from re-queueing a vertex for nothing.
        if !self.done[i] && d < self.dist[i] - 1e-12 * d.abs().max(1.0) {
            self.dist[i] = d;
            self.sigma[i] = sigma;
            self.rho[i] = rho;
            self.phi[i] = phi;
            self.heap.push(Reverse((Key(d), v)));
        }
    }
}

/// Local index of vertex `v` in triangle `tri` (the caller guarantees it is there).
fn local(tri: &[u32; 3], v: u32) -> usize {
    tri.iter().position(|&x| x == v).unwrap_or(0)
}

/// Fan angle at corner (f, k) of the spoke towards `towards` (one of the corner's two spokes).
fn spoke_angle(mesh: &TriMesh, fans: &Fans, f: usize, k: usize, towards: u32) -> f64 {
    if mesh.triangles[f][(k + 1) % 3] == towards {
        fans.start[f][k]
    } else {
        fans.start[f][k] + fans.angle[f][k]
    }
}

/// Fan angle at corner (f, k) of the direction to a point `q` inside (or on) the face, where
/// `q` is given relative to the corner's position.
fn direction_angle(mesh: &TriMesh, fans: &Fans, f: usize, k: usize, q: &Vector3<f64>) -> f64 {
    let tri = mesh.triangles[f];
    let p = mesh.positions[tri[k] as usize];
    let first = mesh.positions[tri[(k + 1) % 3] as usize] - p;
    let beta = first.cross(q).norm().atan2(first.dot(q));
    fans.start[f][k] + beta.clamp(0.0, fans.angle[f][k])
}

/// Distance from `p` to segment `a`–`b` and the nearest point.
fn nearest_on_segment(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> (f64, Vector3<f64>) {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = a + ab * t;
    ((p - q).norm(), q)
}

/// Unsigned geodesic distance from `source` to every vertex (∞ where unreachable).
pub fn propagate(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    fans: &Fans,
    source: &ResolvedSource,
) -> Vec<f64> {
    let n = mesh.vertex_count();
    let mut s = State {
        dist: vec![f64::INFINITY; n],
        sigma: vec![0.0; n],
        rho: vec![0.0; n],
        phi: vec![0.0; n],
        done: vec![false; n],
        heap: BinaryHeap::new(),
    };
    seed(mesh, adjacency, fans, source, &mut s);

    while let Some(Reverse((Key(d), a))) = s.heap.pop() {
        let ai = a as usize;
        if s.done[ai] || d > s.dist[ai] {
            continue; // stale heap entry
        }
        s.done[ai] = true;
        for &f in adjacency.vertex_faces(a) {
            let f = f as usize;
            let tri = mesh.triangles[f];
            let ka = local(&tri, a);
            for step in 1..3 {
                let kx = (ka + step) % 3;
                let (x, y) = (tri[kx], tri[(ka + 3 - step) % 3]);
                if s.done[x as usize] {
                    continue;
                }
                relax_through_face(mesh, fans, &mut s, f, ka, kx, a, x, y);
            }
        }
    }
    s.dist
}

/// Offers settled vertex `a`'s paths to vertex `x` of face `f`: straight from `a`'s virtual
/// source across edge a–y when that segment crosses the edge, and bent at `a` in any case.
#[allow(clippy::too_many_arguments)] // one face's corners, kept apart to avoid recomputing them
fn relax_through_face(
    mesh: &TriMesh,
    fans: &Fans,
    s: &mut State,
    f: usize,
    ka: usize,
    kx: usize,
    a: u32,
    x: u32,
    y: u32,
) {
    let (ai, xi) = (a as usize, x as usize);
    let pa = mesh.positions[ai];
    let px = mesh.positions[xi];
    let py = mesh.positions[y as usize];
    let ax = (px - pa).norm();
    let phi_x_to_a = spoke_angle(mesh, fans, f, kx, a);

    // Bent at a: a is a pseudo-source for x.
    s.offer(x, s.dist[ai], ax, phi_x_to_a);

    let rho = s.rho[ai];
    if rho <= 0.0 {
        return; // a is itself the source point: the bent path above is the straight one
    }
    // Unfold a's source into this face: its angle δ from spoke a→y, turning away from x.
    let phi_ay = spoke_angle(mesh, fans, f, ka, y);
    let away_is_clockwise = mesh.triangles[f][(ka + 1) % 3] == y;
    let mut delta = if away_is_clockwise {
        phi_ay - s.phi[ai]
    } else {
        s.phi[ai] - phi_ay
    };
    if !fans.boundary[ai] {
        delta = delta.rem_euclid(fans.total[ai]);
    }
    if !(-1e-9..=PI).contains(&delta) {
        return;
    }
    let delta = delta.max(0.0);
    // 2D layout: a at the origin, y on +x, x above the axis, the source below (or on) it.
    let ay = py - pa;
    let len = ay.norm();
    let along = (px - pa).dot(&ay) / len;
    let up = (ax * ax - along * along).max(0.0).sqrt();
    let x2 = Vector2::new(along, up);
    let src = Vector2::new(rho * delta.cos(), -rho * delta.sin());
    let crossing = if src.y >= 0.0 {
        src.x
    } else {
        let t = -src.y / (x2.y - src.y);
        src.x + t * (x2.x - src.x)
    };
    let tol = 1e-9 * len;
    if crossing < -tol || crossing > len + tol {
        return; // the straight segment misses the edge: the path must bend (offered above)
    }
    let to_src = src - x2;
    let rho_x = to_src.norm();
    // Direction from x to the source within x's corner, measured from spoke x→a.
    let to_a = -x2;
    let beta = (to_a.x * to_src.y - to_a.y * to_src.x)
        .abs()
        .atan2(to_a.dot(&to_src))
        .clamp(0.0, fans.angle[f][kx]);
    let phi_x = if mesh.triangles[f][(kx + 1) % 3] == a {
        fans.start[f][kx] + beta
    } else {
        fans.start[f][kx] + fans.angle[f][kx] - beta
    };
    s.offer(x, s.sigma[ai], rho_x, phi_x);
}

/// Puts the source into the queue: source vertices at zero, and for every face touching a
/// source edge, edge point or plane crossing, its corners at their exact in-face distance.
fn seed(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    fans: &Fans,
    source: &ResolvedSource,
    s: &mut State,
) {
    for &v in &source.vertices {
        s.offer(v, 0.0, 0.0, 0.0);
    }
    // Offers the corners of face f their distance to segment q0–q1 lying in the face.
    let segment_in_face = |f: usize, q0: Vector3<f64>, q1: Vector3<f64>, s: &mut State| {
        let tri = mesh.triangles[f];
        for (k, &v) in tri.iter().enumerate() {
            let p = mesh.positions[v as usize];
            let (d, q) = nearest_on_segment(&p, &q0, &q1);
            if d <= 0.0 {
                s.offer(v, 0.0, 0.0, 0.0);
            } else {
                s.offer(v, 0.0, d, direction_angle(mesh, fans, f, k, &(q - p)));
            }
        }
    };
    let edge_faces = |a: u32, b: u32| {
        adjacency
            .edge_index(a, b)
            .map(|e| adjacency.edge_faces[e as usize])
            .unwrap_or([NO_FACE, NO_FACE])
    };
    for &[a, b] in &source.edges {
        for f in edge_faces(a, b) {
            if f != NO_FACE {
                let (pa, pb) = (mesh.positions[a as usize], mesh.positions[b as usize]);
                segment_in_face(f as usize, pa, pb, s);
            }
        }
    }
    for &([a, b], t) in &source.edge_points {
        let (pa, pb) = (mesh.positions[a as usize], mesh.positions[b as usize]);
        let q = pa + (pb - pa) * t;
        for f in edge_faces(a, b) {
            if f != NO_FACE {
                segment_in_face(f as usize, q, q, s);
            }
        }
    }
    if source.plane.is_some() {
        for f in 0..mesh.triangle_count() {
            let tri = mesh.triangles[f];
            let p = tri.map(|v| mesh.positions[v as usize]);
            let side = p.map(|q| source.side(&q));
            // Points of the face on the plane: zero corners and sign-changing edges.
            let mut on_plane: Vec<Vector3<f64>> = Vec::with_capacity(3);
            for k in 0..3 {
                let (s0, s1) = (side[k], side[(k + 1) % 3]);
                if s0 == 0.0 {
                    on_plane.push(p[k]);
                } else if s1 != 0.0 && (s0 < 0.0) != (s1 < 0.0) {
                    let t = s0 / (s0 - s1);
                    on_plane.push(p[k] + (p[(k + 1) % 3] - p[k]) * t);
                }
            }
            match on_plane.len() {
                0 => {}
                1 => segment_in_face(f, on_plane[0], on_plane[0], s),
                _ => segment_in_face(f, on_plane[0], on_plane[1], s),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{compute_distance, FieldSource};
    use crate::mesh::shapes::{Hemisphere, Sheet};
    use crate::mesh::TriMesh;
    use nalgebra::Vector3;

    /// (mean, max) of |computed − exact| relative to the largest exact value.
    fn errors(
        mesh: &TriMesh,
        computed: &[f64],
        exact: impl Fn(&Vector3<f64>) -> f64,
    ) -> (f64, f64) {
        let exact: Vec<f64> = mesh.positions.iter().map(exact).collect();
        let scale = exact.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        let errs: Vec<f64> = computed
            .iter()
            .zip(&exact)
            .map(|(c, e)| (c - e).abs() / scale)
            .collect();
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        (mean, errs.iter().fold(0.0, |m: f64, e| m.max(*e)))
    }

    fn fine_hemisphere() -> TriMesh {
        let mesh = Hemisphere {
            radius_mm: 100.0,
            edge_mm: 2.5,
        }
        .build()
        .expect("valid");
        assert!(mesh.triangle_count() >= 20_000, "{}", mesh.triangle_count());
        mesh
    }

    #[test]
    fn hemisphere_from_a_boundary_point_is_accurate() {
        let mesh = fine_hemisphere();
        let p = Vector3::new(100.0, 0.0, 0.0);
        let field = compute_distance(&mesh, &FieldSource::Point(p)).expect("field");
        let (mean, max) = errors(&mesh, &field.distance, |x| {
            100.0 * (x.normalize().dot(&p.normalize())).clamp(-1.0, 1.0).acos()
        });
        eprintln!(
            "boundary point, {} triangles: mean {:.4} %, max {:.4} %",
            mesh.triangle_count(),
            mean * 100.0,
            max * 100.0
        );
        assert!(mean < 0.005 && max < 0.015, "mean {mean}, max {max}");
    }

    #[test]
    fn hemisphere_from_its_boundary_is_accurate() {
        let mesh = fine_hemisphere();
        let field = compute_distance(&mesh, &FieldSource::Boundary).expect("field");
        let (mean, max) = errors(&mesh, &field.distance, |x| {
            100.0 * (x.z / 100.0).clamp(-1.0, 1.0).asin()
        });
        eprintln!(
            "whole boundary, {} triangles: mean {:.4} %, max {:.4} %",
            mesh.triangle_count(),
            mean * 100.0,
            max * 100.0
        );
        assert!(mean < 0.005 && max < 0.015, "mean {mean}, max {max}");
    }

    #[test]
    fn exact_on_a_flat_sheet() {
        let mesh = Sheet {
            width_mm: 100.0,
            height_mm: 60.0,
            edge_mm: 3.0,
        }
        .build()
        .expect("valid");
        let p = Vector3::new(37.3, 0.0, 0.0);
        let field = compute_distance(&mesh, &FieldSource::Point(p)).expect("field");
        let (_, max) = errors(&mesh, &field.distance, |x| (x - p).norm());
        assert!(max < 1e-9, "max {max}");
    }

    #[test]
    fn plane_source_is_signed() {
        let mesh = Sheet {
            width_mm: 100.0,
            height_mm: 60.0,
            edge_mm: 3.0,
        }
        .build()
        .expect("valid");
        let source = FieldSource::Plane {
            point: Vector3::new(41.0, 0.0, 0.0),
            normal: Vector3::new(2.0, 0.0, 0.0),
        };
        let field = compute_distance(&mesh, &source).expect("field");
        assert!(field.signed);
        let (_, max) = errors(&mesh, &field.distance, |x| x.x - 41.0);
        assert!(max < 1e-9, "max {max}");
    }
}
