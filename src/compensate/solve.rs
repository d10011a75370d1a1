//! The local/global solve of the inverse geometry M̃ (paper §5.1, after Bouaziz et al. 2012),
//! accelerated by Anderson extrapolation with an energy safeguard (Peng et al. 2018), its
//! per-triangle and per-vertex work spread over the cores.
//!
//! Energy: E(x) = Σ_t A_t min_R Σ_corners |(x_k − x̄_t) − R (q_k − q̄_t)|², R a 3×2 matrix with
//! orthonormal columns, q the triangle's scaled flat target. One iteration x → G(x) is a local
//! step (each triangle's best R, the polar factor of its 3×2 covariance, in closed form) and a
//! global step (the positions minimising E for those R: one sparse SPD solve whose matrix never
//! changes, factorised once). G never increases E; an Anderson proposal is kept only if it
//! lowers E below the current iterate's, otherwise the plain step is taken and the history
//! dropped.
//!
//! Convergence: the residual is |G(x) − x|∞, the most any vertex would still move in one more
//! iteration, in mm; the solve stops when it is at most `tolerance` × the bounding-box
//! diagonal. The result is G(x) of the last iterate.

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::Llt;
use faer::sparse::{SparseColMat, Triplet};
use faer::Side;
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Matrix3x2, Vector2, Vector3};

use super::anderson::Anderson;
use super::parallel::{self, for_each_chunk, run_jobs};
use super::{CompensateError, CompensateOptions, CourseDirection, InverseGeometry};
use crate::mesh::TriMesh;
use crate::progress::Progress;

/// Iterates Anderson acceleration extrapolates from (Peng et al. use 5–6).
const ANDERSON_WINDOW: usize = 5;

/// The local target of one triangle.
struct Target {
    /// Area on M (0 for a degenerate triangle, which takes no part).
    weight: f64,
    /// Centred flat target corners (columns), scaled by the pattern.
    q: Matrix2x3<f64>,
    /// The triangle's own course/wale frame: the rotation used when the local fit is singular.
    frame: Matrix3x2<f64>,
}

pub(super) fn check_inputs<F: CourseDirection>(
    mesh: &TriMesh,
    frames: &[F],
    scales: &[(f64, f64)],
) -> Result<(), CompensateError> {
    let n = mesh.triangle_count();
    if frames.len() != n {
        return Err(CompensateError::CountMismatch {
            what: "course frames",
            expected: n,
            found: frames.len(),
        });
    }
    if scales.len() != n {
        return Err(CompensateError::CountMismatch {
            what: "scales",
            expected: n,
            found: scales.len(),
        });
    }
    for (t, tri) in mesh.triangles.iter().enumerate() {
        if let Some(&v) = tri.iter().find(|&&v| v as usize >= mesh.vertex_count()) {
            return Err(CompensateError::VertexOutOfRange {
                triangle: t,
                vertex: v,
                vertices: mesh.vertex_count(),
            });
        }
        let (c, w) = scales[t];
        if !(c.is_finite() && w.is_finite() && c > 0.0 && w > 0.0) {
            return Err(CompensateError::BadScale {
                triangle: t,
                course: c,
                wale: w,
            });
        }
    }
    Ok(())
}

fn targets<F: CourseDirection>(
    mesh: &TriMesh,
    frames: &[F],
    scales: &[(f64, f64)],
) -> (Vec<Target>, usize) {
    let mut fallback = 0;
    let targets = (0..mesh.triangle_count())
        .map(|t| {
            let [a, b, c] = mesh.corners(t);
            let cross = (b - a).cross(&(c - a));
            let area = 0.5 * cross.norm();
            if area <= 1e-14 || !area.is_finite() {
                return Target {
                    weight: 0.0,
                    q: Matrix2x3::zeros(),
                    frame: Matrix3x2::zeros(),
                };
            }
            let n = cross / (2.0 * area);
            let d = frames[t].course_direction();
            let mut course = d - n * d.dot(&n);
            let tangent = course.norm();
            // NaN-safe: a NaN length fails `is_finite` and takes the fallback too.
            if !tangent.is_finite() || tangent <= 1e-9 * d.norm().max(1e-300) {
                fallback += 1;
                course = b - a;
            }
            let course = course.normalize();
            let wale = n.cross(&course);
            let (sc, sw) = scales[t];
            let flat =
                |p: Vector3<f64>| Vector2::new(sc * (p - a).dot(&course), sw * (p - a).dot(&wale));
            let qs = [flat(a), flat(b), flat(c)];
            let mean = (qs[0] + qs[1] + qs[2]) / 3.0;
            let q = Matrix2x3::from_columns(&[qs[0] - mean, qs[1] - mean, qs[2] - mean]);
            Target {
                weight: area,
                q,
                frame: Matrix3x2::from_columns(&[course, wale]),
            }
        })
        .collect();
    (targets, fallback)
}

/// Connected components of the non-degenerate triangles; the lowest vertex of each is pinned.
/// Vertices in no such triangle are pinned too (they stay where they are).
fn pinned_vertices(mesh: &TriMesh, targets: &[Target]) -> Vec<bool> {
    let n = mesh.vertex_count();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut v: u32) -> u32 {
        while parent[v as usize] != v {
            parent[v as usize] = parent[parent[v as usize] as usize];
            v = parent[v as usize];
        }
        v
    }
    let mut used = vec![false; n];
    for (tri, target) in mesh.triangles.iter().zip(targets) {
        if target.weight == 0.0 {
            continue;
        }
        for &v in tri {
            used[v as usize] = true;
        }
        for k in 1..3 {
            let (a, b) = (find(&mut parent, tri[0]), find(&mut parent, tri[k]));
            if a != b {
                parent[a.max(b) as usize] = a.min(b);
            }
        }
    }
    let mut pinned = vec![false; n];
    let mut root_done = vec![false; n];
    for v in 0..n {
        if !used[v] {
            pinned[v] = true;
            continue;
        }
        let r = find(&mut parent, v as u32) as usize;
        if !root_done[r] {
            root_done[r] = true;
            pinned[v] = true;
        }
    }
    pinned
}

/// The 3×2 matrix with orthonormal columns nearest to `c` (its polar factor), in closed form:
/// c (cᵀc)^(−1/2), with √S = (S + √det S · I) / √(tr S + 2√det S) for a 2×2 SPD S. `None` when
/// c is (nearly) of rank < 2.
fn polar(c: &Matrix3x2<f64>) -> Option<Matrix3x2<f64>> {
    let s = c.transpose() * c;
    let det = s[(0, 0)] * s[(1, 1)] - s[(0, 1)] * s[(1, 0)];
    let tr = s[(0, 0)] + s[(1, 1)];
    // det / tr² ≈ (σ₂/σ₁)² for σ₂ ≪ σ₁: below 1e-20 the closed form loses its digits.
    let well_conditioned = det > 1e-20 * tr * tr && tr.is_finite();
    if !well_conditioned {
        return None;
    }
    let root_det = det.sqrt();
    let t = (tr + 2.0 * root_det).sqrt();
    // (√S)⁻¹ = adj(S + √det I) / (√det · t), since det √S = √det S.
    let inv = Matrix2::new(
        s[(1, 1)] + root_det,
        -s[(0, 1)],
        -s[(1, 0)],
        s[(0, 0)] + root_det,
    ) / (root_det * t);
    Some(c * inv)
}

/// The best rotation for a triangle whose covariance `cov` is singular: the SVD's polar factor,
/// or the triangle's own frame if even that fails.
fn polar_fallback(cov: &Matrix3x2<f64>, frame: &Matrix3x2<f64>) -> Matrix3x2<f64> {
    let svd = cov.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => {
            let r = u * vt;
            if r.iter().all(|v| v.is_finite()) {
                r
            } else {
                *frame
            }
        }
        _ => *frame,
    }
}

/// What the solve needs besides the iterate: the targets, the incidence of vertices in
/// triangles, and the factorised system.
struct System<'m> {
    mesh: &'m TriMesh,
    targets: Vec<Target>,
    /// `corners[corner_start[v]..corner_start[v + 1]]` are the (triangle, corner) pairs at v,
    /// as `3 t + corner`, in increasing order.
    corner_start: Vec<u32>,
    corners: Vec<u32>,
    pinned: Vec<bool>,
    pin_weight: f64,
    llt: Llt<usize, f64>,
    threads: usize,
}

impl<'m> System<'m> {
    fn new(mesh: &'m TriMesh, targets: Vec<Target>) -> Result<System<'m>, CompensateError> {
        let n = mesh.vertex_count();
        let pinned = pinned_vertices(mesh, &targets);
        let total_area: f64 = targets.iter().map(|t| t.weight).sum();
        let pin_weight = total_area.max(1.0);

        // System matrix: Σ_t A_t (I − 11ᵀ/3) on each triangle's vertices, plus the pins.
        let mut triplets = Vec::with_capacity(6 * targets.len() + n);
        for (tri, target) in mesh.triangles.iter().zip(&targets) {
            if target.weight == 0.0 {
                continue;
            }
            for (i, &vi) in tri.iter().enumerate() {
                for (j, &vj) in tri.iter().enumerate() {
                    if vj <= vi {
                        // Lower triangle (row ≥ col) only: faer reads the side we name.
                        let centring = if i == j { 2.0 / 3.0 } else { -1.0 / 3.0 };
                        triplets.push(Triplet::new(
                            vi as usize,
                            vj as usize,
                            target.weight * centring,
                        ));
                    }
                }
            }
        }
        for (v, &p) in pinned.iter().enumerate() {
            if p {
                triplets.push(Triplet::new(v, v, pin_weight));
            }
        }
        let matrix =
            SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets).map_err(|e| {
                CompensateError::Factorisation {
                    message: format!("{e:?}"),
                }
            })?;
        let llt = matrix
            .sp_cholesky(Side::Lower)
            .map_err(|e| CompensateError::Factorisation {
                message: e.to_string(),
            })?;

        let mut corner_start = vec![0u32; n + 1];
        for tri in &mesh.triangles {
            for &v in tri {
                corner_start[v as usize + 1] += 1;
            }
        }
        for v in 0..n {
            corner_start[v + 1] += corner_start[v];
        }
        let mut fill = corner_start.clone();
        let mut corners = vec![0u32; 3 * mesh.triangle_count()];
        for (t, tri) in mesh.triangles.iter().enumerate() {
            for (k, &v) in tri.iter().enumerate() {
                corners[fill[v as usize] as usize] = (3 * t + k) as u32;
                fill[v as usize] += 1;
            }
        }
        Ok(System {
            mesh,
            targets,
            corner_start,
            corners,
            pinned,
            pin_weight,
            llt,
            threads: parallel::threads(),
        })
    }

    /// Local step at `x` (flat, 3 per vertex): writes A_t R_t q_t of every triangle to `rq`
    /// (corner after corner) and returns E(x).
    fn local(&self, x: &[f64], rq: &mut [[f64; 9]]) -> f64 {
        let at = |v: u32| {
            let i = 3 * v as usize;
            Vector3::new(x[i], x[i + 1], x[i + 2])
        };
        let partial = for_each_chunk(rq, self.threads, |first, out| {
            let mut energy = 0.0;
            for (i, slot) in out.iter_mut().enumerate() {
                let t = first + i;
                let target = &self.targets[t];
                if target.weight == 0.0 {
                    slot.fill(0.0);
                    continue;
                }
                let tri = self.mesh.triangles[t];
                let ps = tri.map(at);
                let mean = (ps[0] + ps[1] + ps[2]) / 3.0;
                let xs = Matrix3::from_columns(&[ps[0] - mean, ps[1] - mean, ps[2] - mean]);
                let cov: Matrix3x2<f64> = xs * target.q.transpose();
                let r = polar(&cov).unwrap_or_else(|| polar_fallback(&cov, &target.frame));
                let fitted = r * target.q;
                energy += target.weight * (xs - fitted).norm_squared();
                for k in 0..3 {
                    for a in 0..3 {
                        slot[3 * k + a] = target.weight * fitted[(a, k)];
                    }
                }
            }
            energy
        });
        partial.iter().sum()
    }

    /// Global step: the positions minimising E for the rotations behind `rq`, into `out`.
    fn global(&self, rq: &[[f64; 9]], out: &mut [f64]) {
        let n = self.mesh.vertex_count();
        let mut columns = vec![vec![0.0f64; n]; 3];
        {
            let [cx, cy, cz] = &mut columns[..] else {
                return;
            };
            // Gather per vertex (a fixed order per vertex: the result does not depend on
            // the threads); write into a vertex-major buffer, then split into columns.
            let mut rhs = vec![[0.0f64; 3]; n];
            for_each_chunk(&mut rhs, self.threads, |first, chunk| {
                for (i, b) in chunk.iter_mut().enumerate() {
                    let v = first + i;
                    let (lo, hi) = (
                        self.corner_start[v] as usize,
                        self.corner_start[v + 1] as usize,
                    );
                    let mut sum = [0.0f64; 3];
                    for &c in &self.corners[lo..hi] {
                        let (t, k) = (c as usize / 3, 3 * (c as usize % 3));
                        for a in 0..3 {
                            sum[a] += rq[t][k + a];
                        }
                    }
                    if self.pinned[v] {
                        let p = self.mesh.positions[v];
                        for a in 0..3 {
                            sum[a] += self.pin_weight * p[a];
                        }
                    }
                    *b = sum;
                }
            });
            for (v, b) in rhs.iter().enumerate() {
                cx[v] = b[0];
                cy[v] = b[1];
                cz[v] = b[2];
            }
        }
        // One column per job: the same arithmetic whichever thread solves it.
        let jobs: Vec<&mut Vec<f64>> = columns.iter_mut().collect();
        run_jobs(jobs, self.threads, |column| {
            let mat = faer::MatMut::from_column_major_slice_mut(column.as_mut_slice(), n, 1);
            self.llt.solve_in_place(mat);
        });
        for v in 0..n {
            for a in 0..3 {
                out[3 * v + a] = columns[a][v];
            }
        }
    }
}

/// Largest |a_v − b_v| over the vertices (flat, 3 per vertex).
fn max_move(a: &[f64], b: &[f64]) -> f64 {
    a.chunks_exact(3)
        .zip(b.chunks_exact(3))
        .map(|(p, q)| {
            let d = Vector3::new(p[0] - q[0], p[1] - q[1], p[2] - q[2]);
            d.norm()
        })
        .fold(0.0, f64::max)
}

fn bounding_diagonal(mesh: &TriMesh) -> f64 {
    if mesh.positions.is_empty() {
        return 1.0;
    }
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in &mesh.positions {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (hi - lo).norm().max(1e-12)
}

/// Computes M̃ for the given per-triangle course directions and scales; see the module docs.
pub fn solve_inverse_geometry<F: CourseDirection>(
    mesh: &TriMesh,
    frames: &[F],
    per_triangle_scale: &[(f64, f64)],
    options: &CompensateOptions,
    progress: &dyn Progress,
) -> Result<InverseGeometry, CompensateError> {
    check_inputs(mesh, frames, per_triangle_scale)?;
    options.validate().map_err(|e| CompensateError::BadOption {
        key: e.key,
        problem: e.problem,
    })?;
    let (targets, fallback_frames) = targets(mesh, frames, per_triangle_scale);
    let system = System::new(mesh, targets)?;

    let tolerance_mm = options.tolerance * bounding_diagonal(mesh);
    let dim = 3 * mesh.vertex_count();
    let mut x: Vec<f64> = mesh
        .positions
        .iter()
        .flat_map(|p| [p.x, p.y, p.z])
        .collect();
    let mut g = vec![0.0; dim];
    let mut candidate = vec![0.0; dim];
    let mut rq = vec![[0.0; 9]; mesh.triangle_count()];
    let mut rq_candidate = vec![[0.0; 9]; mesh.triangle_count()];
    let mut anderson = Anderson::new(dim, ANDERSON_WINDOW);

    let mut energy = system.local(&x, &mut rq);
    let initial_energy = energy;
    let mut iterations = 0;
    let mut residual = f64::INFINITY;
    let mut rejected = 0;
    // The bar runs to `max_iterations`; a solve that converges earlier ends the stage there.
    progress.stage("compensation", options.max_iterations as u64);
    while iterations < options.max_iterations {
        iterations += 1;
        progress.advance(iterations as u64);
        system.global(&rq, &mut g);
        residual = max_move(&g, &x);
        if residual <= tolerance_mm || iterations == options.max_iterations {
            x.copy_from_slice(&g);
            break;
        }
        anderson.propose(&x, &g, &mut candidate);
        let candidate_energy = system.local(&candidate, &mut rq_candidate);
        if candidate_energy < energy {
            std::mem::swap(&mut x, &mut candidate);
            std::mem::swap(&mut rq, &mut rq_candidate);
            energy = candidate_energy;
        } else {
            // G(x) itself never raises E: take it and start the history afresh.
            rejected += 1;
            anderson.reset();
            x.copy_from_slice(&g);
            energy = system.local(&x, &mut rq);
        }
    }
    let mut out = mesh.clone();
    out.positions = x
        .chunks_exact(3)
        .map(|p| Vector3::new(p[0], p[1], p[2]))
        .collect();
    Ok(InverseGeometry {
        mesh: out,
        iterations,
        residual_mm: if iterations == 0 { 0.0 } else { residual },
        tolerance_mm,
        converged: iterations > 0 && residual <= tolerance_mm,
        initial_energy,
        energy,
        rejected_extrapolations: rejected,
        fallback_frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_polar_matches_the_svd() {
        let cases = [
            Matrix3x2::new(1.0, 0.0, 0.0, 1.0, 0.0, 0.0),
            Matrix3x2::new(2.0, 0.3, -0.1, 0.7, 0.5, -1.2),
            Matrix3x2::new(1e-3, 2e-3, 5.0, -4.0, 0.2, 0.1),
            Matrix3x2::new(-1.0, 0.0, 0.0, -3.0, 0.0, 0.0),
        ];
        for c in cases {
            let closed = polar(&c).expect("full rank");
            let svd = polar_fallback(&c, &Matrix3x2::zeros());
            assert!((closed - svd).norm() < 1e-10, "{c}: {closed} vs {svd}");
            assert!((closed.transpose() * closed - Matrix2::identity()).norm() < 1e-12);
        }
        let rank_one = Matrix3x2::new(1.0, 2.0, 2.0, 4.0, 0.0, 0.0);
        assert!(polar(&rank_one).is_none());
        assert!(polar(&Matrix3x2::zeros()).is_none());
    }
}
