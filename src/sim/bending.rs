//! Weak dihedral bending on each interior edge (Grinspun et al. 2003, as in ARCSim).
//!
//! E = k (θ − θ̄)² with k = (B/2)·|ē|²/(Ā₁ + Ā₂), θ the signed dihedral angle, θ̄ its rest
//! value and B the bending rigidity (N·m): when the edge carries the whole bend of the two
//! triangles beside it (a strip bent across the edge) this is exactly ½·B·κ² per area; on a
//! general mesh the bend spreads over several edge directions and the constant is approximate. The bending only keeps the solve stable; it does not carry the stress
//! metric. The Hessian used is the Gauss–Newton part 2k ∇θ ∇θᵀ (positive semi-definite, exact
//! at θ = θ̄).

use nalgebra::{Matrix3, Vector3};

/// One interior edge: `vertices = [x0, x1, x2, x3]` with (x0, x1) the edge, x2 the third corner
/// of the triangle (x0, x1, x2) and x3 that of the neighbour (x1, x0, x3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BendingElement {
    pub vertices: [u32; 4],
    pub rest_angle: f64,
    /// k in J.
    pub stiffness: f64,
}

/// Gradient and Gauss–Newton Hessian of one edge.
pub struct BendingEval {
    pub gradient: [Vector3<f64>; 4],
    pub hessian: [[Matrix3<f64>; 4]; 4],
}

/// The signed dihedral angle and its gradient, or `None` when a triangle is degenerate.
pub fn dihedral_angle(x: &[Vector3<f64>; 4]) -> Option<(f64, [Vector3<f64>; 4])> {
    let e = x[1] - x[0];
    let e_len = e.norm();
    if e_len == 0.0 {
        return None;
    }
    let e_hat = e / e_len;
    let n1_raw = e.cross(&(x[2] - x[0]));
    let n2_raw = (x[0] - x[1]).cross(&(x[3] - x[1]));
    let (a1, a2) = (n1_raw.norm(), n2_raw.norm()); // twice the areas
    if a1 == 0.0 || a2 == 0.0 {
        return None;
    }
    let n1 = n1_raw / a1;
    let n2 = n2_raw / a2;
    let angle = n1.cross(&n2).dot(&e_hat).atan2(n1.dot(&n2));
    // Heights of the wings over the edge: h = 2A/|e|; ∇_{x2}θ = −n1/h1, ∇_{x3}θ = −n2/h2.
    let g2 = -n1 * (e_len / a1);
    let g3 = -n2 * (e_len / a2);
    let s1 = (x[2] - x[0]).dot(&e) / (e_len * e_len);
    let s2 = (x[3] - x[0]).dot(&e) / (e_len * e_len);
    let g0 = -(1.0 - s1) * g2 - (1.0 - s2) * g3;
    let g1 = -s1 * g2 - s2 * g3;
    Some((angle, [g0, g1, g2, g3]))
}

impl BendingElement {
    /// The element for rest corners `rest` (m) and rigidity `rigidity` (N·m); `None` when a
    /// triangle is degenerate.
    pub fn new(vertices: [u32; 4], rest: &[Vector3<f64>; 4], rigidity: f64) -> Option<Self> {
        let (angle, _) = dihedral_angle(rest)?;
        let e2 = (rest[1] - rest[0]).norm_squared();
        let a1 = 0.5 * (rest[1] - rest[0]).cross(&(rest[2] - rest[0])).norm();
        let a2 = 0.5 * (rest[0] - rest[1]).cross(&(rest[3] - rest[1])).norm();
        Some(BendingElement {
            vertices,
            rest_angle: angle,
            stiffness: 0.5 * rigidity * e2 / (a1 + a2),
        })
    }

    /// θ − θ̄ wrapped into (−π, π].
    fn angle_change(&self, angle: f64) -> f64 {
        let mut d = angle - self.rest_angle;
        if d > std::f64::consts::PI {
            d -= 2.0 * std::f64::consts::PI;
        } else if d <= -std::f64::consts::PI {
            d += 2.0 * std::f64::consts::PI;
        }
        d
    }

    pub fn energy(&self, x: &[Vector3<f64>; 4]) -> f64 {
        match dihedral_angle(x) {
            Some((angle, _)) => {
                let d = self.angle_change(angle);
                self.stiffness * d * d
            }
            None => 0.0,
        }
    }

    pub fn evaluate(&self, x: &[Vector3<f64>; 4]) -> BendingEval {
        let Some((angle, grad)) = dihedral_angle(x) else {
            return BendingEval {
                gradient: [Vector3::zeros(); 4],
                hessian: [[Matrix3::zeros(); 4]; 4],
            };
        };
        let d = self.angle_change(angle);
        let mut hessian = [[Matrix3::zeros(); 4]; 4];
        for a in 0..4 {
            for b in 0..4 {
                hessian[a][b] = grad[a] * grad[b].transpose() * (2.0 * self.stiffness);
            }
        }
        BendingEval {
            gradient: grad.map(|g| g * (2.0 * self.stiffness * d)),
            hessian,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wing_pair(fold: f64) -> [Vector3<f64>; 4] {
        [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.01, 0.001, 0.0),
            Vector3::new(0.004, 0.007, 0.002),
            Vector3::new(0.006, -0.008, fold),
        ]
    }

    #[test]
    fn angle_gradient_matches_finite_differences() {
        let x = wing_pair(0.003);
        let (_, grad) = dihedral_angle(&x).expect("non-degenerate");
        let h = 1e-9;
        for k in 0..4 {
            for i in 0..3 {
                let mut xp = x;
                let mut xm = x;
                xp[k][i] += h;
                xm[k][i] -= h;
                let fd = (dihedral_angle(&xp).expect("ok").0 - dihedral_angle(&xm).expect("ok").0)
                    / (2.0 * h);
                assert!(
                    (fd - grad[k][i]).abs() < 1e-5 * grad[k][i].abs().max(1.0),
                    "dθ/dx[{k}][{i}]: finite differences {fd}, analytic {}",
                    grad[k][i]
                );
            }
        }
    }

    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let rest = wing_pair(0.003);
        let el = BendingElement::new([0, 1, 2, 3], &rest, 1e-6).expect("non-degenerate");
        // Gradient away from rest.
        let x = wing_pair(-0.002);
        let eval = el.evaluate(&x);
        let h = 1e-9;
        for k in 0..4 {
            for i in 0..3 {
                let mut xp = x;
                let mut xm = x;
                xp[k][i] += h;
                xm[k][i] -= h;
                let fd = (el.energy(&xp) - el.energy(&xm)) / (2.0 * h);
                let an = eval.gradient[k][i];
                assert!((fd - an).abs() < 1e-6 * an.abs().max(1e-6), "{fd} vs {an}");
            }
        }
        // At rest the Gauss–Newton Hessian is the exact Hessian.
        let eval = el.evaluate(&rest);
        for k in 0..4 {
            for i in 0..3 {
                let mut xp = rest;
                let mut xm = rest;
                xp[k][i] += h;
                xm[k][i] -= h;
                let gp = el.evaluate(&xp).gradient;
                let gm = el.evaluate(&xm).gradient;
                for l in 0..4 {
                    for j in 0..3 {
                        let fd = (gp[l][j] - gm[l][j]) / (2.0 * h);
                        let an = eval.hessian[l][k][(j, i)];
                        assert!(
                            (fd - an).abs() < 1e-5 * an.abs().max(1e-4),
                            "H[{l}][{j}][{k}][{i}]: {fd} vs {an}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn cylinder_bend_approximates_half_b_kappa_squared() {
        // A strip of rectangles (split by diagonals) wrapped onto a cylinder of radius R: the
        // edges along the axis carry the bend. Energy ≈ ½·B·A/R².
        let (radius, rigidity) = (0.05, 1e-6);
        let (n_around, width, dphi) = (20usize, 0.02, 0.02);
        let flat =
            |i: usize, j: usize| Vector3::new(i as f64 * radius * dphi, j as f64 * width, 0.0);
        let bent = |i: usize, j: usize| {
            let phi = i as f64 * dphi;
            Vector3::new(
                radius * phi.sin(),
                j as f64 * width,
                radius * (1.0 - phi.cos()),
            )
        };
        let mut energy = 0.0;
        // Interior vertical edges (i, 0)–(i, 1) between quads i−1 and i; triangles of quad i:
        // (i,0),(i+1,0),(i+1,1) and (i,0),(i+1,1),(i,1). Count only the axis-parallel edges.
        for i in 1..n_around {
            let ids = [(i, 1), (i, 0), (i + 1, 1), (i - 1, 0)];
            let rest = ids.map(|(a, b)| flat(a, b));
            let x = ids.map(|(a, b)| bent(a, b));
            if let Some(el) = BendingElement::new([0, 1, 2, 3], &rest, rigidity) {
                energy += el.energy(&x);
            }
        }
        let area = (n_around - 1) as f64 * radius * dphi * width;
        let expected = 0.5 * rigidity * area / (radius * radius);
        assert!(
            (energy - expected).abs() < 1e-6 * expected,
            "discrete {energy}, continuum {expected}"
        );
    }
}
