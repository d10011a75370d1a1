//! The body surface at one instant: closest points with a sign, accelerated by a bounding-volume
//! hierarchy over the body triangles.
//!
//! The hierarchy's tree is built once from the first pose (the topology never changes) and its
//! boxes are refitted for every time step. A query is warm-started from the triangle found for
//! the same garment vertex before, whose distance bounds the search, so the traversal only opens
//! boxes that can hold a closer point.
//!
//! The sign (inside/outside) uses angle-weighted pseudo-normals (Bærentzen & Aanæs 2005): the
//! closest feature's pseudo-normal points outside, which is exact for a closed, consistently
//! oriented mesh and right for an open body mesh away from its rim.

use nalgebra::Vector3;

/// A closest point on the body surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestPoint {
    pub triangle: u32,
    /// Barycentric coordinates of the point in `triangle`.
    pub barycentric: [f64; 3],
    pub point: Vector3<f64>,
    /// Signed distance: positive outside the body, m.
    pub distance: f64,
    /// Unit outward contact normal: along (query − point), or the face normal on the surface.
    pub normal: Vector3<f64>,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    /// For a leaf: the first index into `order`; otherwise the index of the left child (the
    /// right child is `left + 1`).
    start: u32,
    /// Number of triangles of a leaf, 0 for an inner node.
    count: u32,
}

/// Topology-only data of the body (built once).
#[derive(Debug, Clone)]
pub struct SurfaceTopology {
    pub triangles: Vec<[u32; 3]>,
    /// For each triangle and each of its edges (opposite corner 0, 1, 2): the neighbouring
    /// triangle across it, or `u32::MAX` on a rim.
    neighbours: Vec<[u32; 3]>,
    nodes: Vec<Node>,
    order: Vec<u32>,
}

const LEAF_SIZE: usize = 4;

impl SurfaceTopology {
    /// Build the hierarchy from `positions` (any pose of the body).
    pub fn new(triangles: Vec<[u32; 3]>, positions: &[Vector3<f64>]) -> SurfaceTopology {
        let neighbours = triangle_neighbours(&triangles);
        let centroids: Vec<Vector3<f64>> = triangles
            .iter()
            .map(|t| {
                (positions[t[0] as usize] + positions[t[1] as usize] + positions[t[2] as usize])
                    / 3.0
            })
            .collect();
        let mut order: Vec<u32> = (0..triangles.len() as u32).collect();
        let mut nodes = vec![Node { start: 0, count: 0 }];
        // Iterative median split along the longest axis of the centroid box.
        let mut stack = vec![(0usize, 0usize, order.len())];
        while let Some((node, lo, hi)) = stack.pop() {
            if hi - lo <= LEAF_SIZE {
                nodes[node].start = lo as u32;
                nodes[node].count = (hi - lo) as u32;
                continue;
            }
            let mut cmin = Vector3::repeat(f64::INFINITY);
            let mut cmax = Vector3::repeat(f64::NEG_INFINITY);
            for &t in &order[lo..hi] {
                cmin = cmin.inf(&centroids[t as usize]);
                cmax = cmax.sup(&centroids[t as usize]);
            }
            let axis = (cmax - cmin).imax();
            let mid = lo + (hi - lo) / 2;
            order[lo..hi].select_nth_unstable_by(mid - lo, |&a, &b| {
                centroids[a as usize][axis]
                    .total_cmp(&centroids[b as usize][axis])
                    .then(a.cmp(&b))
            });
            let left = nodes.len();
            nodes.push(nodes[node]);
            nodes.push(nodes[node]);
            nodes[node].start = left as u32;
            nodes[node].count = 0;
            stack.push((left, lo, mid));
            stack.push((left + 1, mid, hi));
        }
        SurfaceTopology {
            triangles,
            neighbours,
            nodes,
            order,
        }
    }
}

/// Across-edge neighbours by sorting the directed edges.
fn triangle_neighbours(triangles: &[[u32; 3]]) -> Vec<[u32; 3]> {
    let mut edges: Vec<(u32, u32, u32, u8)> = Vec::with_capacity(triangles.len() * 3);
    for (t, tri) in triangles.iter().enumerate() {
        for k in 0..3 {
            let a = tri[(k + 1) % 3];
            let b = tri[(k + 2) % 3];
            edges.push((a.min(b), a.max(b), t as u32, k as u8));
        }
    }
    edges.sort_unstable();
    let mut out = vec![[u32::MAX; 3]; triangles.len()];
    for w in edges.windows(2) {
        if w[0].0 == w[1].0 && w[0].1 == w[1].1 {
            out[w[0].2 as usize][w[0].3 as usize] = w[1].2;
            out[w[1].2 as usize][w[1].3 as usize] = w[0].2;
        }
    }
    out
}

/// The body at one instant: positions, face normals, pseudo-normals and refitted boxes.
#[derive(Debug, Clone)]
pub struct Surface {
    pub positions: Vec<Vector3<f64>>,
    /// Unit face normals (zero for a degenerate face).
    pub face_normals: Vec<Vector3<f64>>,
    vertex_normals: Vec<Vector3<f64>>,
    boxes: Vec<(Vector3<f64>, Vector3<f64>)>,
}

impl Surface {
    pub fn new(topology: &SurfaceTopology, positions: Vec<Vector3<f64>>) -> Surface {
        let mut s = Surface {
            positions,
            face_normals: Vec::new(),
            vertex_normals: Vec::new(),
            boxes: Vec::new(),
        };
        s.refresh(topology);
        s
    }

    /// Replace the positions (same topology) and recompute normals and boxes.
    pub fn set_positions(&mut self, topology: &SurfaceTopology, positions: &[Vector3<f64>]) {
        self.positions.clear();
        self.positions.extend_from_slice(positions);
        self.refresh(topology);
    }

    fn refresh(&mut self, topology: &SurfaceTopology) {
        let p = &self.positions;
        self.face_normals.clear();
        self.vertex_normals.clear();
        self.vertex_normals.resize(p.len(), Vector3::zeros());
        for t in &topology.triangles {
            let [a, b, c] = t.map(|i| p[i as usize]);
            let n = (b - a)
                .cross(&(c - a))
                .try_normalize(0.0)
                .unwrap_or_else(Vector3::zeros);
            self.face_normals.push(n);
            for k in 0..3 {
                let o = [a, b, c][k];
                let u = [a, b, c][(k + 1) % 3] - o;
                let v = [a, b, c][(k + 2) % 3] - o;
                let angle = u.angle(&v);
                if angle.is_finite() {
                    self.vertex_normals[t[k] as usize] += n * angle;
                }
            }
        }
        self.boxes.clear();
        self.boxes.resize(
            topology.nodes.len(),
            (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(f64::NEG_INFINITY),
            ),
        );
        // Children have larger indices than their parent: refit from the back.
        for n in (0..topology.nodes.len()).rev() {
            let node = topology.nodes[n];
            let mut lo = Vector3::repeat(f64::INFINITY);
            let mut hi = Vector3::repeat(f64::NEG_INFINITY);
            if node.count > 0 {
                for &t in &topology.order[node.start as usize..(node.start + node.count) as usize] {
                    for &v in &topology.triangles[t as usize] {
                        lo = lo.inf(&p[v as usize]);
                        hi = hi.sup(&p[v as usize]);
                    }
                }
            } else {
                let (l, r) = (node.start as usize, node.start as usize + 1);
                lo = self.boxes[l].0.inf(&self.boxes[r].0);
                hi = self.boxes[l].1.sup(&self.boxes[r].1);
            }
            self.boxes[n] = (lo, hi);
        }
    }

    /// The point of triangle `t` with barycentric coordinates `b`.
    pub fn point(&self, topology: &SurfaceTopology, t: u32, b: [f64; 3]) -> Vector3<f64> {
        let tri = topology.triangles[t as usize];
        self.positions[tri[0] as usize] * b[0]
            + self.positions[tri[1] as usize] * b[1]
            + self.positions[tri[2] as usize] * b[2]
    }

    /// The closest body point to `q`, searching first near triangle `hint` (any valid triangle
    /// index, e.g. the last answer for the same query point).
    pub fn closest(&self, topology: &SurfaceTopology, q: &Vector3<f64>, hint: u32) -> ClosestPoint {
        let hint = if (hint as usize) < topology.triangles.len() {
            hint
        } else {
            0
        };
        let first = self.closest_on_triangle(topology, hint, q);
        let d2 = (first.0 - q).norm_squared();
        let (t, best) = self.search(topology, q, (hint, first), d2, |_| true);
        self.answer(topology, q, t, best)
    }

    /// The closest point to `q` within `reach` among the triangles whose face normal makes an
    /// angle of more than arccos(`cos_limit`) with `normal`: the other side of a crease (the
    /// back of a bent knee), whose wall the first closest point does not see.
    pub fn closest_facing(
        &self,
        topology: &SurfaceTopology,
        q: &Vector3<f64>,
        normal: &Vector3<f64>,
        cos_limit: f64,
        reach: f64,
    ) -> Option<ClosestPoint> {
        let none = (Vector3::zeros(), [0.0; 3], Feature::Face);
        let (t, best) = self.search(topology, q, (u32::MAX, none), reach * reach, |t| {
            self.face_normals[t as usize].dot(normal) < cos_limit
        });
        if t == u32::MAX {
            return None;
        }
        // A wall faces `q` only from the front of its face (the pseudo-normal of an edge or
        // corner would mix in the neighbours the filter left out).
        let (point, barycentric, _) = best;
        let offset = q - point;
        let dist = offset.norm();
        let face = self.face_normals[t as usize];
        (offset.dot(&face) > 0.0 && dist > 1e-12).then(|| ClosestPoint {
            triangle: t,
            barycentric,
            point,
            distance: dist,
            normal: offset / dist,
        })
    }

    /// Branch-and-bound over the BVH for the closest point of an accepted triangle nearer than
    /// `best_d2`, starting from the candidate `start`.
    fn search(
        &self,
        topology: &SurfaceTopology,
        q: &Vector3<f64>,
        start: (u32, (Vector3<f64>, [f64; 3], Feature)),
        mut best_d2: f64,
        accept: impl Fn(u32) -> bool,
    ) -> (u32, (Vector3<f64>, [f64; 3], Feature)) {
        let (mut best_t, mut best) = start;
        let mut stack: Vec<u32> = Vec::with_capacity(64);
        stack.push(0);
        while let Some(n) = stack.pop() {
            let (lo, hi) = self.boxes[n as usize];
            if box_distance_squared(&lo, &hi, q) >= best_d2 {
                continue;
            }
            let node = topology.nodes[n as usize];
            if node.count > 0 {
                for &t in &topology.order[node.start as usize..(node.start + node.count) as usize] {
                    if !accept(t) {
                        continue;
                    }
                    let c = self.closest_on_triangle(topology, t, q);
                    let d2 = (c.0 - q).norm_squared();
                    if d2 < best_d2 || (d2 == best_d2 && t < best_t) {
                        best_d2 = d2;
                        best_t = t;
                        best = c;
                    }
                }
            } else {
                // Visit the nearer child first (pushed last).
                let (l, r) = (node.start, node.start + 1);
                let dl =
                    box_distance_squared(&self.boxes[l as usize].0, &self.boxes[l as usize].1, q);
                let dr =
                    box_distance_squared(&self.boxes[r as usize].0, &self.boxes[r as usize].1, q);
                if dl <= dr {
                    stack.push(r);
                    stack.push(l);
                } else {
                    stack.push(l);
                    stack.push(r);
                }
            }
        }
        (best_t, best)
    }

    /// The signed distance and contact normal of the closest point `best` on triangle `best_t`.
    fn answer(
        &self,
        topology: &SurfaceTopology,
        q: &Vector3<f64>,
        best_t: u32,
        best: (Vector3<f64>, [f64; 3], Feature),
    ) -> ClosestPoint {
        let (point, bary, feature) = best;
        let pseudo = self.pseudo_normal(topology, best_t, feature);
        let offset = q - point;
        let dist = offset.norm();
        let sign = if offset.dot(&pseudo) < 0.0 { -1.0 } else { 1.0 };
        let normal = if dist > 1e-12 {
            offset * (sign / dist)
        } else {
            self.face_normals[best_t as usize]
        };
        ClosestPoint {
            triangle: best_t,
            barycentric: bary,
            point,
            distance: sign * dist,
            normal,
        }
    }

    /// The angle-weighted pseudo-normal of a feature of triangle `t`.
    fn pseudo_normal(&self, topology: &SurfaceTopology, t: u32, feature: Feature) -> Vector3<f64> {
        let tri = topology.triangles[t as usize];
        match feature {
            Feature::Face => self.face_normals[t as usize],
            Feature::Vertex(k) => self.vertex_normals[tri[k as usize] as usize],
            Feature::Edge(k) => {
                // Edge opposite corner k.
                let other = topology.neighbours[t as usize][k as usize];
                let mut n = self.face_normals[t as usize];
                if other != u32::MAX {
                    n += self.face_normals[other as usize];
                }
                n
            }
        }
    }

    fn closest_on_triangle(
        &self,
        topology: &SurfaceTopology,
        t: u32,
        q: &Vector3<f64>,
    ) -> (Vector3<f64>, [f64; 3], Feature) {
        let tri = topology.triangles[t as usize];
        closest_point_on_triangle(
            q,
            &self.positions[tri[0] as usize],
            &self.positions[tri[1] as usize],
            &self.positions[tri[2] as usize],
        )
    }
}

/// Which feature of a triangle a closest point lies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feature {
    Face,
    /// Corner k.
    Vertex(u8),
    /// The edge opposite corner k.
    Edge(u8),
}

fn box_distance_squared(lo: &Vector3<f64>, hi: &Vector3<f64>, q: &Vector3<f64>) -> f64 {
    let mut d2 = 0.0;
    for i in 0..3 {
        let v = if q[i] < lo[i] {
            lo[i] - q[i]
        } else if q[i] > hi[i] {
            q[i] - hi[i]
        } else {
            0.0
        };
        d2 += v * v;
    }
    d2
}

/// Closest point of triangle (a, b, c) to p, its barycentric coordinates and feature
/// (Ericson, Real-Time Collision Detection, §5.1.5).
pub fn closest_point_on_triangle(
    p: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> (Vector3<f64>, [f64; 3], Feature) {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (*a, [1.0, 0.0, 0.0], Feature::Vertex(0));
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (*b, [0.0, 1.0, 0.0], Feature::Vertex(1));
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (a + ab * v, [1.0 - v, v, 0.0], Feature::Edge(2));
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (*c, [0.0, 0.0, 1.0], Feature::Vertex(2));
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + ac * w, [1.0 - w, 0.0, w], Feature::Edge(1));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, [0.0, 1.0 - w, w], Feature::Edge(0));
    }
    let denom = va + vb + vc;
    if denom <= 0.0 || !denom.is_finite() {
        // Degenerate triangle: fall back to its first corner.
        return (*a, [1.0, 0.0, 0.0], Feature::Vertex(0));
    }
    let v = vb / denom;
    let w = vc / denom;
    (a + ab * v + ac * w, [1.0 - v - w, v, w], Feature::Face)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed octahedron-like sphere: an icosphere would do; a subdivided cube is simpler.
    fn box_mesh() -> (Vec<[u32; 3]>, Vec<Vector3<f64>>) {
        // Unit cube with outward-facing triangles.
        let p = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(1.0, 1.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 0.0, 1.0),
            Vector3::new(1.0, 1.0, 1.0),
            Vector3::new(0.0, 1.0, 1.0),
        ];
        let t = vec![
            [0, 2, 1],
            [0, 3, 2], // bottom (−z)
            [4, 5, 6],
            [4, 6, 7], // top
            [0, 1, 5],
            [0, 5, 4], // −y
            [2, 3, 7],
            [2, 7, 6], // +y
            [1, 2, 6],
            [1, 6, 5], // +x
            [0, 4, 7],
            [0, 7, 3], // −x
        ];
        (t, p)
    }

    #[test]
    fn closest_points_and_signs_match_brute_force() {
        let (t, p) = box_mesh();
        let topo = SurfaceTopology::new(t.clone(), &p);
        let surf = Surface::new(&topo, p.clone());
        let queries = [
            Vector3::new(0.5, 0.5, 1.3),
            Vector3::new(0.5, 0.5, 0.8),
            Vector3::new(1.4, 1.3, 1.2),
            Vector3::new(0.2, 0.9, 0.5),
            Vector3::new(-0.3, 0.5, 1.5),
            Vector3::new(0.51, 0.49, 0.52),
        ];
        for q in queries {
            let c = surf.closest(&topo, &q, 7);
            let brute = t
                .iter()
                .map(|tri| {
                    let (pt, _, _) = closest_point_on_triangle(
                        &q,
                        &p[tri[0] as usize],
                        &p[tri[1] as usize],
                        &p[tri[2] as usize],
                    );
                    (pt - q).norm()
                })
                .fold(f64::INFINITY, f64::min);
            assert!((c.distance.abs() - brute).abs() < 1e-12, "{q:?}");
            let inside = (0.0..=1.0).contains(&q.x)
                && (0.0..=1.0).contains(&q.y)
                && (0.0..=1.0).contains(&q.z);
            assert_eq!(c.distance < 0.0, inside, "sign at {q:?}");
            assert!((c.normal.norm() - 1.0).abs() < 1e-12);
            let back = surf.point(&topo, c.triangle, c.barycentric);
            assert!((back - c.point).norm() < 1e-12);
        }
    }
}
