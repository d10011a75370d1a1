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

/// Propagation state of one vertex, kept together for cache locality.
#[derive(Debug, Clone, Copy)]
struct Vertex {
    dist: f64,
    sigma: f64,
    rho: f64,
    phi: f64,
    done: bool,
}

/// Per-vertex propagation state and the queue.
struct State {
    v: Vec<Vertex>,
    heap: BinaryHeap<Reverse<(Key, u32)>>,
}

impl State {
    /// Offers a path of length `sigma + rho` to `v`; keeps it if shorter.
    fn offer(&mut self, v: u32, sigma: f64, rho: f64, phi: f64) {
        if self.improves(v, sigma + rho) {
            let (i, d) = (v as usize, sigma + rho);
            self.v[i] = Vertex {
                dist: d,
                sigma,
                rho,
                phi,
                done: false,
            };
            self.heap.push(Reverse((Key(d), v)));
        }
    }

    /// Whether a path of length `d` would improve unsettled vertex `v`. The margin keeps
    /// rounding noise from re-queueing a vertex for nothing.
    fn improves(&self, v: u32, d: f64) -> bool {
        let i = v as usize;
        !self.v[i].done && d < self.v[i].dist - 1e-12 * d.abs().max(1.0)
    }
}

/// Local index of vertex `v` in triangle `tri` (the caller guarantees it is there).
fn local(tri: &[u32; 3], v: u32) -> usize {
    tri.iter().position(|&x| x == v).unwrap_or(0)
}

/// Fan angle at corner (f, k) of the spoke towards `towards` (one of the corner's two spokes).
fn spoke_angle(mesh: &TriMesh, fans: &Fans, f: usize, k: usize, towards: u32) -> f64 {
    if mesh.triangles[f][(k + 1) % 3] == towards {
        fans.corners[f][k].start
    } else {
        fans.corners[f][k].start + fans.corners[f][k].angle
    }
}

/// Fan angle at corner (f, k) of the direction to a point `q` inside (or on) the face, where
/// `q` is given relative to the corner's position.
fn direction_angle(mesh: &TriMesh, fans: &Fans, f: usize, k: usize, q: &Vector3<f64>) -> f64 {
    let tri = mesh.triangles[f];
    let p = mesh.positions[tri[k] as usize];
    let first = mesh.positions[tri[(k + 1) % 3] as usize] - p;
    let beta = first.cross(q).norm().atan2(first.dot(q));
    fans.corners[f][k].start + beta.clamp(0.0, fans.corners[f][k].angle)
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
        v: vec![
            Vertex {
                dist: f64::INFINITY,
                sigma: 0.0,
                rho: 0.0,
                phi: 0.0,
                done: false,
            };
            n
        ],
        heap: BinaryHeap::new(),
    };
    seed(mesh, adjacency, fans, source, &mut s);

    while let Some(Reverse((Key(d), a))) = s.heap.pop() {
        let ai = a as usize;
        if s.v[ai].done || d > s.v[ai].dist {
            continue; // stale heap entry
        }
        s.v[ai].done = true;
        for &f in adjacency.vertex_faces(a) {
            let f = f as usize;
            let tri = mesh.triangles[f];
            let ka = local(&tri, a);
            for step in 1..3 {
                let kx = (ka + step) % 3;
                let (x, y) = (tri[kx], tri[(ka + 3 - step) % 3]);
                if s.v[x as usize].done {
                    continue;
                }
                relax_through_face(mesh, fans, &mut s, f, ka, kx, a, x, y);
            }
        }
    }
    s.v.iter().map(|v| v.dist).collect()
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
    let from = s.v[ai];
    s.offer(x, from.dist, ax, phi_x_to_a);

    let rho = from.rho;
    if rho <= 0.0 {
        return; // a is itself the source point: the bent path above is the straight one
    }
    // |S − x| ≥ |ρ − |ax|| (triangle inequality): skip the unfolding when even that loses.
    if !s.improves(x, from.sigma + (rho - ax).abs()) {
        return;
    }
    // Unfold a's source into this face: its angle δ from spoke a→y, turning away from x.
    let phi_ay = spoke_angle(mesh, fans, f, ka, y);
    let away_is_clockwise = mesh.triangles[f][(ka + 1) % 3] == y;
    let mut delta = if away_is_clockwise {
        phi_ay - from.phi
    } else {
        from.phi - phi_ay
    };
    if !fans.vertices[ai].boundary {
        delta = delta.rem_euclid(fans.vertices[ai].total);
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
    if !s.improves(x, from.sigma + rho_x) {
        return; // most candidates lose: skip the direction's atan2
    }
    // Direction from x to the source within x's corner, measured from spoke x→a.
    let to_a = -x2;
    let beta = (to_a.x * to_src.y - to_a.y * to_src.x)
        .abs()
        .atan2(to_a.dot(&to_src))
        .clamp(0.0, fans.corners[f][kx].angle);
    let phi_x = if mesh.triangles[f][(kx + 1) % 3] == a {
        fans.corners[f][kx].start + beta
    } else {
        fans.corners[f][kx].start + fans.corners[f][kx].angle - beta
    };
    s.offer(x, from.sigma, rho_x, phi_x);
}

/// Puts the source into the queue: source vertices at zero, and for every face touching a
/// source edge, edge point or in-face segment, its corners at their exact in-face distance.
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
    for &(f, [b0, b1]) in &source.face_segments {
        let tri = mesh.triangles[f as usize];
        let at = |b: [f64; 3]| {
            tri.iter().zip(b).fold(Vector3::zeros(), |acc, (&v, w)| {
                acc + mesh.positions[v as usize] * w
            })
        };
        segment_in_face(f as usize, at(b0), at(b1), s);
    }
}

#[cfg(test)]
mod tests {
    use super::super::FieldError;
    use super::super::{compute_distance, FieldSource};
    use crate::mesh::shapes::{Hemisphere, Sheet, Sleeve};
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

    #[test]
    fn exact_on_an_unrolled_cylinder() {
        let mesh = Sleeve {
            length_mm: 120.0,
            radius_start_mm: 50.0,
            radius_end_mm: 50.0,
            edge_mm: 4.0,
        }
        .build()
        .expect("valid");
        // The boundary point at angle π on the z = 0 rim; the seam (angle 0 = 2π) is cut, so
        // the surface unrolls to a rectangle and distances are straight lines in it.
        let field = compute_distance(&mesh, &FieldSource::Point(Vector3::new(-50.0, 0.0, 0.0)))
            .expect("field");
        let nu = mesh.positions.iter().take_while(|p| p.z == 0.0).count() - 1;
        // Unroll the ring polygon: column c sits (c − nu/2) chords from the source.
        let chord = 2.0 * 50.0 * (std::f64::consts::PI / nu as f64).sin();
        for (v, p) in mesh.positions.iter().enumerate() {
            let u = ((v % (nu + 1)) as f64 - 0.5 * nu as f64) * chord;
            let exact = (u * u + p.z * p.z).sqrt();
            assert!(
                (field.distance[v] - exact).abs() < 1e-7,
                "vertex {v}: {} vs {exact}",
                field.distance[v]
            );
        }
    }

    #[test]
    fn vertex_chain_on_the_boundary() {
        let mesh = Sheet {
            width_mm: 30.0,
            height_mm: 20.0,
            edge_mm: 2.0,
        }
        .build()
        .expect("valid");
        // The bottom edge y = 0: vertices 0..=15.
        let chain: Vec<u32> = (0..=15).collect();
        let field = compute_distance(&mesh, &FieldSource::Vertices(chain)).expect("field");
        let (_, max) = errors(&mesh, &field.distance, |x| x.y);
        assert!(max < 1e-9, "max {max}");
        assert!(matches!(
            compute_distance(&mesh, &FieldSource::Vertices(vec![0, 2])),
            Err(FieldError::SourceChainBroken { a: 0, b: 2, .. })
        ));
        assert!(matches!(
            compute_distance(&mesh, &FieldSource::Vertices(vec![0, 9999])),
            Err(FieldError::SourceVertexOutOfRange {
                index: 9999,
                position: 1,
                ..
            })
        ));
    }

    #[test]
    fn unreachable_parts_and_missing_sources_are_errors() {
        let sheet = Sheet {
            width_mm: 10.0,
            height_mm: 10.0,
            edge_mm: 5.0,
        }
        .build()
        .expect("valid");
        let mut two = sheet.clone();
        let offset = two.vertex_count() as u32;
        two.positions.extend(
            sheet
                .positions
                .iter()
                .map(|p| p + Vector3::new(100.0, 0.0, 0.0)),
        );
        two.triangles
            .extend(sheet.triangles.iter().map(|t| t.map(|v| v + offset)));
        assert!(matches!(
            compute_distance(&two, &FieldSource::Vertices(vec![0])),
            Err(FieldError::Unreachable { count: 9, first: 9 })
        ));
        let away = FieldSource::Plane {
            point: Vector3::new(0.0, 0.0, 5.0),
            normal: Vector3::z(),
        };
        assert!(matches!(
            compute_distance(&sheet, &away),
            Err(FieldError::SourceNotOnSurface { .. })
        ));
    }

    #[test]
    fn plane_crossing_follows_a_deformed_copy() {
        let mesh = Sheet {
            width_mm: 100.0,
            height_mm: 60.0,
            edge_mm: 3.0,
        }
        .build()
        .expect("valid");
        let source = FieldSource::Plane {
            point: Vector3::new(41.0, 0.0, 0.0),
            normal: Vector3::x(),
        };
        let resolved = compute_distance(&mesh, &source).expect("field").source;
        // Stretch x by 2: the source curve is carried along (x = 82), not re-cut at x = 41.
        let mut stretched = mesh.clone();
        for p in &mut stretched.positions {
            p.x *= 2.0;
        }
        let adjacency = crate::mesh::Adjacency::new(&stretched).expect("manifold");
        let field =
            super::super::distance_from(&stretched, &adjacency, resolved, false).expect("field");
        let (_, max) = errors(&stretched, &field.distance, |x| (x.x - 82.0).abs());
        assert!(max < 1e-9, "max {max}");
    }
}
