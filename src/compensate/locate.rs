//! Nearest triangle of a mesh to a point, with a uniform grid over the triangles' bounding
//! boxes (the stitch centroids of a garment number in the hundreds of thousands, its triangles
//! in the tens of thousands).

use nalgebra::Vector3;

use crate::mesh::TriMesh;

/// Closest point to `p` on triangle `abc` (Ericson, Real-Time Collision Detection §5.1.5).
pub fn closest_point_on_triangle(
    p: Vector3<f64>,
    a: Vector3<f64>,
    b: Vector3<f64>,
    c: Vector3<f64>,
) -> Vector3<f64> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return a + ab * v;
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return a + ac * w;
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return b + (c - b) * w;
    }
    let denom = va + vb + vc;
    if denom.abs() < f64::MIN_POSITIVE {
        // Degenerate (zero-area) triangle: the nearest of its corners.
        return [a, b, c]
            .into_iter()
            .min_by(|x, y| (p - x).norm_squared().total_cmp(&(p - y).norm_squared()))
            .unwrap_or(a);
    }
    let v = vb / denom;
    let w = vc / denom;
    a + ab * v + ac * w
}

/// A uniform grid of triangle bounding boxes.
pub struct TriangleLocator<'m> {
    mesh: &'m TriMesh,
    origin: Vector3<f64>,
    cell: f64,
    dims: [usize; 3],
    cell_start: Vec<u32>,
    cell_triangles: Vec<u32>,
}

impl<'m> TriangleLocator<'m> {
    /// Builds the grid; cells are about one mean edge long. `mesh` must have a triangle.
    pub fn new(mesh: &'m TriMesh) -> TriangleLocator<'m> {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        let mut edge_sum = 0.0;
        for t in 0..mesh.triangle_count() {
            let [a, b, c] = mesh.corners(t);
            for p in [a, b, c] {
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
            edge_sum += (b - a).norm() + (c - b).norm() + (a - c).norm();
        }
        let tris = mesh.triangle_count().max(1);
        let extent = (hi - lo).max().max(1e-9);
        let mean_edge = edge_sum / (3.0 * tris as f64);
        // At least ~extent/256 per cell so a sliver mesh cannot ask for billions of cells.
        let cell = mean_edge.max(extent / 256.0).max(1e-9);
        let dims = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / cell).floor() as usize + 1).max(1));
        let n_cells = dims[0] * dims[1] * dims[2];
        let cell_of =
            |x: f64, a: usize| (((x - lo[a]) / cell).floor().max(0.0) as usize).min(dims[a] - 1);
        let mut ranges = Vec::with_capacity(mesh.triangle_count());
        let mut count = vec![0u32; n_cells + 1];
        for t in 0..mesh.triangle_count() {
            let [a, b, c] = mesh.corners(t);
            let tlo = a.inf(&b).inf(&c);
            let thi = a.sup(&b).sup(&c);
            let r = [0, 1, 2].map(|k| (cell_of(tlo[k], k), cell_of(thi[k], k)));
            for x in r[0].0..=r[0].1 {
                for y in r[1].0..=r[1].1 {
                    for z in r[2].0..=r[2].1 {
                        count[(x * dims[1] + y) * dims[2] + z + 1] += 1;
                    }
                }
            }
            ranges.push(r);
        }
        for i in 0..n_cells {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut cell_triangles = vec![0u32; count[n_cells] as usize];
        for (t, r) in ranges.iter().enumerate() {
            for x in r[0].0..=r[0].1 {
                for y in r[1].0..=r[1].1 {
                    for z in r[2].0..=r[2].1 {
                        let c = (x * dims[1] + y) * dims[2] + z;
                        cell_triangles[fill[c] as usize] = t as u32;
                        fill[c] += 1;
                    }
                }
            }
        }
        TriangleLocator {
            mesh,
            origin: lo,
            cell,
            dims,
            cell_start: count,
            cell_triangles,
        }
    }

    /// The triangle nearest to `p` (ties: lowest index) and its distance; `None` for a mesh
    /// without triangles.
    pub fn nearest(&self, p: Vector3<f64>) -> Option<(usize, f64)> {
        if self.mesh.triangle_count() == 0 {
            return None;
        }
        let home = [0, 1, 2].map(|a| {
            let c = ((p[a] - self.origin[a]) / self.cell).floor();
            c.clamp(-1.0, self.dims[a] as f64) as i64
        });
        let mut best: Option<(usize, f64)> = None;
        let max_ring = self.dims.iter().copied().max().unwrap_or(1) as i64 + 2;
        for ring in 0..=max_ring {
            // Every point outside the searched cube is at least (ring) cells away from p's
            // cell boundary, i.e. more than (ring - 1)·cell from p... stop when the best beats it.
            if let Some((_, d)) = best {
                if d <= (ring as f64 - 1.0).max(0.0) * self.cell {
                    break;
                }
            }
            for x in home[0] - ring..=home[0] + ring {
                for y in home[1] - ring..=home[1] + ring {
                    for z in home[2] - ring..=home[2] + ring {
                        let on_shell = (x - home[0]).abs() == ring
                            || (y - home[1]).abs() == ring
                            || (z - home[2]).abs() == ring;
                        if !on_shell {
                            continue;
                        }
                        if x < 0
                            || y < 0
                            || z < 0
                            || x >= self.dims[0] as i64
                            || y >= self.dims[1] as i64
                            || z >= self.dims[2] as i64
                        {
                            continue;
                        }
                        let c =
                            (x as usize * self.dims[1] + y as usize) * self.dims[2] + z as usize;
                        let cell = &self.cell_triangles
                            [self.cell_start[c] as usize..self.cell_start[c + 1] as usize];
                        for &t in cell {
                            let [a, b, cc] = self.mesh.corners(t as usize);
                            let d = (closest_point_on_triangle(p, a, b, cc) - p).norm();
                            let better = match best {
                                None => true,
                                Some((bt, bd)) => d < bd || (d == bd && (t as usize) < bt),
                            };
                            if better {
                                best = Some((t as usize, d));
                            }
                        }
                    }
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(mesh: &TriMesh, p: Vector3<f64>) -> (usize, f64) {
        (0..mesh.triangle_count())
            .map(|t| {
                let [a, b, c] = mesh.corners(t);
                (t, (closest_point_on_triangle(p, a, b, c) - p).norm())
            })
            .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)))
            .unwrap()
    }

    #[test]
    fn grid_search_matches_brute_force() {
        // A bumpy 12 × 12 grid.
        let n = 12;
        let mut pos = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                let (x, y) = (i as f64 * 3.0, j as f64 * 2.0);
                pos.push(Vector3::new(x, y, (x * 0.3).sin() * 2.0));
            }
        }
        let mut tris = Vec::new();
        let id = |i: u32, j: u32| j * (n + 1) + i;
        for j in 0..n {
            for i in 0..n {
                tris.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                tris.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        let mesh = TriMesh::new(pos, tris);
        let loc = TriangleLocator::new(&mesh);
        for k in 0..200 {
            let f = k as f64;
            let p = Vector3::new(
                (f * 7.3) % 45.0 - 4.0,
                (f * 3.1) % 30.0 - 3.0,
                (f * 1.7) % 9.0 - 4.5,
            );
            let (t, d) = loc.nearest(p).unwrap();
            let (bt, bd) = brute(&mesh, p);
            assert!((d - bd).abs() < 1e-9, "point {p:?}: {t} {d} vs {bt} {bd}");
        }
    }
}
