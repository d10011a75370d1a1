//! Contact with the body and Coulomb friction, per garment vertex.
//!
//! Contact is a penalty on the signed distance d to the body's tangent plane at the closest
//! point: E = ½ κ (d̂ − d)² when d < d̂ (ARCSim's repulsion thickness d̂), κ = contact
//! stiffness (Pa/m) × the vertex's lumped area, so the contact pressure is independent of the
//! mesh resolution. The closest point is re-queried wherever the energy is evaluated (Newton
//! iterates and line-search trials alike), so the penalty is a function of the positions and
//! the line search descends one energy; its Hessian is the Gauss–Newton κ n nᵀ.
//!
//! Friction is the smooth, lagged Coulomb potential of IPC (Li et al. 2020): with λ the normal
//! force and T the tangent basis of the contact (both taken at the start of the time step and
//! held through it), and u = Tᵀ[(x − xₙ) − (bₙ₊₁ − bₙ)] the tangential displacement of the vertex
//! relative to the body point it touches over the time step,
//!
//!   D(x) = μ λ f₀(|u|),  f₀(y) = y²/ε − y³/(3ε²) + ε/3 (y < ε), y (y ≥ ε),  ε = ε_v h.
//!
//! Its force μλ f₁(|u|) û has the Coulomb magnitude μλ when sliding faster than ε_v and is
//! below it (sticking, up to the stick limit) otherwise. Friction is relative to the previous
//! step, so the sliding depends on the path of the motion.

use nalgebra::{Matrix2, Matrix3, Matrix3x2, Vector2, Vector3};

/// One garment vertex's penalty contact at a Newton iterate: the body's tangent plane at the
/// point closest to the vertex. The plane is re-queried wherever the energy is evaluated (every
/// iterate and every line-search trial), so the penalty energy is a function of the positions
/// alone: ½ κ (d̂ − d(x))² with d the signed distance to the body surface at the end of the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Penalty {
    pub vertex: u32,
    /// The closest body point (at the end of the step) and the outward unit normal there.
    pub plane_point: Vector3<f64>,
    pub normal: Vector3<f64>,
    /// Penalty stiffness κ, N/m.
    pub stiffness: f64,
}

/// One garment vertex's friction over a time step, lagged as in IPC: the normal force, the
/// tangent basis and the body-attached reference point are taken at the start of the step and
/// held for the whole step, so each step minimises one fixed energy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction {
    pub vertex: u32,
    /// Lagged normal force λ, N (positive).
    pub normal_force: f64,
    /// Tangent basis (two orthonormal columns perpendicular to the contact normal).
    pub tangent: Matrix3x2<f64>,
    /// Reference position of the vertex: xₙ + (bₙ₊₁ − bₙ), where it would be if it stuck to
    /// the body point it touched at the start of the step.
    pub origin: Vector3<f64>,
}

/// Parameters shared by all contacts of a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactParams {
    /// d̂, m.
    pub thickness: f64,
    /// μ.
    pub friction: f64,
    /// ε = ε_v h, m.
    pub epsilon: f64,
}

/// Two orthonormal vectors perpendicular to the unit vector `n`.
pub fn tangent_basis(n: &Vector3<f64>) -> Matrix3x2<f64> {
    let helper = if n.x.abs() < 0.6 {
        Vector3::x()
    } else if n.y.abs() < 0.6 {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let t1 = n.cross(&helper).normalize();
    let t2 = n.cross(&t1);
    Matrix3x2::from_columns(&[t1, t2])
}

fn f0(y: f64, eps: f64) -> f64 {
    if y < eps {
        y * y / eps - y * y * y / (3.0 * eps * eps) + eps / 3.0
    } else {
        y
    }
}

/// f₁(y)/y (finite at 0).
fn f1_over_y(y: f64, eps: f64) -> f64 {
    if y < eps {
        2.0 / eps - y / (eps * eps)
    } else {
        1.0 / y
    }
}

impl Penalty {
    /// Signed distance of `x` to the contact plane.
    pub fn distance(&self, x: &Vector3<f64>) -> f64 {
        self.normal.dot(&(x - self.plane_point))
    }

    /// The penetration into the contact thickness at `x` (0 outside it), m.
    pub fn gap(&self, x: &Vector3<f64>, p: &ContactParams) -> f64 {
        (p.thickness - self.distance(x)).max(0.0)
    }

    /// Penalty energy at `x`.
    pub fn energy(&self, x: &Vector3<f64>, p: &ContactParams) -> f64 {
        let gap = self.gap(x, p);
        0.5 * self.stiffness * gap * gap
    }

    /// Gradient and (Gauss–Newton, positive semi-definite) Hessian at `x`.
    pub fn gradient_hessian(
        &self,
        x: &Vector3<f64>,
        p: &ContactParams,
    ) -> (Vector3<f64>, Matrix3<f64>) {
        let gap = self.gap(x, p);
        if gap > 0.0 {
            (
                -self.normal * (self.stiffness * gap),
                self.normal * self.normal.transpose() * self.stiffness,
            )
        } else {
            (Vector3::zeros(), Matrix3::zeros())
        }
    }
}

impl Friction {
    /// Friction energy D(x) = μ λ f₀(|u|) at `x`.
    pub fn energy(&self, x: &Vector3<f64>, p: &ContactParams) -> f64 {
        let u: Vector2<f64> = self.tangent.transpose() * (x - self.origin);
        p.friction * self.normal_force * f0(u.norm(), p.epsilon)
    }

    /// Gradient and positive semi-definite Hessian at `x`.
    pub fn gradient_hessian(
        &self,
        x: &Vector3<f64>,
        p: &ContactParams,
    ) -> (Vector3<f64>, Matrix3<f64>) {
        let scale = p.friction * self.normal_force;
        let u: Vector2<f64> = self.tangent.transpose() * (x - self.origin);
        let y = u.norm();
        let eps = p.epsilon;
        let g = self.tangent * u * (scale * f1_over_y(y, eps));
        // ∇²_u f₀ = (f₁'(y) y − f₁(y))/y³ · u uᵀ + f₁(y)/y · I, positive semi-definite for
        // this f₁ (the eigenvalue along u is f₁'(y) ≥ 0, across it f₁(y)/y > 0).
        let hu = if y < eps {
            if y > 0.0 {
                Matrix2::identity() * (2.0 / eps - y / (eps * eps))
                    - u * u.transpose() / (eps * eps * y)
            } else {
                Matrix2::identity() * (2.0 / eps)
            }
        } else {
            (Matrix2::identity() - u * u.transpose() / (y * y)) / y
        };
        (g, self.tangent * hu * self.tangent.transpose() * scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn contact() -> (Penalty, Friction) {
        let normal = Vector3::new(0.2, -0.3, 1.0).normalize();
        (
            Penalty {
                vertex: 0,
                plane_point: Vector3::new(0.0, 0.0, 0.0),
                normal,
                stiffness: 300.0,
            },
            Friction {
                vertex: 0,
                normal_force: 0.02,
                tangent: tangent_basis(&normal),
                origin: Vector3::new(0.0001, 0.0002, 0.0005),
            },
        )
    }

    #[test]
    fn tangent_basis_is_orthonormal() {
        for n in [
            Vector3::x(),
            Vector3::y(),
            Vector3::z(),
            Vector3::new(1.0, 1.0, 1.0).normalize(),
        ] {
            let t = tangent_basis(&n);
            assert!((t.transpose() * t - Matrix2::identity()).norm() < 1e-12);
            assert!((t.transpose() * n).norm() < 1e-12);
        }
    }

    #[test]
    fn gradient_and_hessian_match_finite_differences() {
        let c = contact();
        let p = ContactParams {
            thickness: 0.001,
            friction: 0.3,
            epsilon: 1e-5,
        };
        // Sliding (|u| > ε), sticking (|u| < ε) and out of the thickness.
        for x in [
            Vector3::new(0.0004, -0.0003, 0.0006),
            Vector3::new(0.000_102, 0.000_203, 0.0005),
            Vector3::new(0.0004, -0.0003, 0.004),
        ] {
            let (penalty, friction) = c;
            let energy = |x: &Vector3<f64>| penalty.energy(x, &p) + friction.energy(x, &p);
            let gradient_hessian = |x: &Vector3<f64>| {
                let (g1, h1) = penalty.gradient_hessian(x, &p);
                let (g2, h2) = friction.gradient_hessian(x, &p);
                (g1 + g2, h1 + h2)
            };
            let (g, h) = gradient_hessian(&x);
            let step = 1e-10;
            for i in 0..3 {
                let mut xp = x;
                let mut xm = x;
                xp[i] += step;
                xm[i] -= step;
                let fd = (energy(&xp) - energy(&xm)) / (2.0 * step);
                assert!(
                    (fd - g[i]).abs() < 1e-6 * g[i].abs().max(1e-4),
                    "grad {fd} vs {}",
                    g[i]
                );
                let (gp, _) = gradient_hessian(&xp);
                let (gm, _) = gradient_hessian(&xm);
                for j in 0..3 {
                    let fd = (gp[j] - gm[j]) / (2.0 * step);
                    assert!(
                        (fd - h[(j, i)]).abs() < 1e-4 * h[(j, i)].abs().max(1.0),
                        "hess {fd} vs {}",
                        h[(j, i)]
                    );
                }
            }
            assert!(nalgebra::SymmetricEigen::new(h).eigenvalues.min() > -1e-9);
        }
    }
}
