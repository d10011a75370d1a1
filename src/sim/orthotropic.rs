//! The orthotropic St. Venant–Kirchhoff membrane of one triangle (paper §3.1: "an orthotropic
//! fabric model" with the material frame along the course ∇F and the wale n × ∇F).
//!
//! Convention (docs/simulation.md): in the rest frame (e_c, e_w) of the triangle the deformation
//! gradient is F = Ds·Dm⁻¹ (3×2), the Green strain G = ½(FᵀF − I) (2×2), and with the
//! engineering strain vector e = (G₀₀, G₁₁, 2G₀₁) the energy per rest area is
//!
//!   W = ½ eᵀ Q e,  Q = [[C₁₁, C₁₂, 0], [C₁₂, C₂₂, 0], [0, 0, G₁₂]],
//!
//! C₁₁ = E₁/D, C₂₂ = E₂/D, C₁₂ = ν₁₂E₂/D, ν₂₁ = ν₁₂E₂/E₁, D = 1 − ν₁₂ν₂₁ (plane stress from the
//! engineering constants; E and G are membrane moduli in N/m). The second Piola–Kirchhoff stress
//! S = ∂W/∂G is (S₀₀, S₁₁, S₀₁) = Q e; the Cauchy membrane stress is σ = F S Fᵀ / J.
//!
//! Units inside the simulator are SI: positions in m, moduli in N/m, energy in J.

use nalgebra::{Matrix2, Matrix3, Matrix3x2, Matrix6, SymmetricEigen, Vector2, Vector3, Vector6};

use crate::material::Membrane;

/// The plane-stress stiffness of one material, N/m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stiffness {
    pub c11: f64,
    pub c12: f64,
    pub c22: f64,
    pub g12: f64,
}

impl Stiffness {
    /// From the pattern library's engineering constants (course = direction 1, wale = 2).
    /// The caller has checked that the constants are positive and ν₁₂ν₂₁ < 1.
    pub fn from_membrane(m: &Membrane) -> Stiffness {
        let e1 = m.course_modulus_n_per_m;
        let e2 = m.wale_modulus_n_per_m;
        let nu12 = m.poisson_ratio;
        let nu21 = nu12 * e2 / e1;
        let d = 1.0 - nu12 * nu21;
        Stiffness {
            c11: e1 / d,
            c12: nu12 * e2 / d,
            c22: e2 / d,
            g12: m.shear_modulus_n_per_m,
        }
    }

    /// S = Q e for the engineering strain e = (G₀₀, G₁₁, 2G₀₁), as a symmetric 2×2 tensor.
    pub fn stress(&self, g: &Matrix2<f64>) -> Matrix2<f64> {
        let s00 = self.c11 * g[(0, 0)] + self.c12 * g[(1, 1)];
        let s11 = self.c12 * g[(0, 0)] + self.c22 * g[(1, 1)];
        let s01 = self.g12 * 2.0 * g[(0, 1)];
        Matrix2::new(s00, s01, s01, s11)
    }

    /// W(G) per rest area, J/m².
    pub fn energy_density(&self, g: &Matrix2<f64>) -> f64 {
        let (g00, g11, g01) = (g[(0, 0)], g[(1, 1)], g[(0, 1)]);
        0.5 * (self.c11 * g00 * g00 + 2.0 * self.c12 * g00 * g11 + self.c22 * g11 * g11)
            + 2.0 * self.g12 * g01 * g01
    }
}

/// One membrane triangle, precomputed from the rest shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MembraneElement {
    pub vertices: [u32; 3],
    /// Gradients of the three barycentric coordinates in the rest (course, wale) frame, 1/m:
    /// F = Σₖ xₖ ⊗ gₖ.
    pub shape_gradients: [Vector2<f64>; 3],
    /// Rest area, m².
    pub area: f64,
    pub stiffness: Stiffness,
    /// Fabric thickness, m (turns N/m into Pa).
    pub thickness: f64,
}

/// Gradient and PSD-projected Hessian of one element.
pub struct ElementEval {
    pub gradient: [Vector3<f64>; 3],
    /// Blocks `hessian[a][b]` = ∂²E/∂x_a∂x_b, projected to be positive semi-definite.
    pub hessian: [[Matrix3<f64>; 3]; 3],
}

impl MembraneElement {
    /// Build from the rest corner positions (m) and the unit course direction in the plane.
    /// Returns `None` for a degenerate triangle.
    pub fn new(
        vertices: [u32; 3],
        rest: [Vector3<f64>; 3],
        course: Vector3<f64>,
        stiffness: Stiffness,
        thickness: f64,
    ) -> Option<MembraneElement> {
        let n = (rest[1] - rest[0]).cross(&(rest[2] - rest[0]));
        let area = 0.5 * n.norm();
        let normal = n.try_normalize(0.0)?;
        let e_c = (course - normal * normal.dot(&course)).try_normalize(1e-12)?;
        let e_w = normal.cross(&e_c);
        let d1 = rest[1] - rest[0];
        let d2 = rest[2] - rest[0];
        let dm = Matrix2::new(d1.dot(&e_c), d2.dot(&e_c), d1.dot(&e_w), d2.dot(&e_w));
        let inv = dm.try_inverse()?;
        // F = Ds Dm⁻¹ = (x1 − x0) ⊗ row0(Dm⁻¹) + (x2 − x0) ⊗ row1(Dm⁻¹).
        let g1 = Vector2::new(inv[(0, 0)], inv[(0, 1)]);
        let g2 = Vector2::new(inv[(1, 0)], inv[(1, 1)]);
        Some(MembraneElement {
            vertices,
            shape_gradients: [-g1 - g2, g1, g2],
            area,
            stiffness,
            thickness,
        })
    }

    /// The deformation gradient for corner positions `x` (m).
    pub fn deformation_gradient(&self, x: &[Vector3<f64>; 3]) -> Matrix3x2<f64> {
        let mut f = Matrix3x2::zeros();
        for (xk, gk) in x.iter().zip(&self.shape_gradients) {
            f += xk * gk.transpose();
        }
        f
    }

    /// Energy in J.
    pub fn energy(&self, x: &[Vector3<f64>; 3]) -> f64 {
        let f = self.deformation_gradient(x);
        self.area * self.stiffness.energy_density(&green_strain(&f))
    }

    /// Gradient and PSD-projected Hessian.
    ///
    /// The Hessian with respect to F splits into the Gauss–Newton part LᵀQL (positive
    /// semi-definite, Q is positive definite) and the geometric part S ⊗ I₃, whose eigenvalues
    /// are those of S. In tension S is positive semi-definite and the Hessian is exact; when S
    /// has a negative eigenvalue the 6×6 Hessian in F is projected by clamping its eigenvalues
    /// at zero (as in Teran et al. 2005), which keeps the 9×9 element Hessian PSD.
    pub fn evaluate(&self, x: &[Vector3<f64>; 3]) -> ElementEval {
        let f = self.deformation_gradient(x);
        let g = green_strain(&f);
        let s = self.stiffness.stress(&g);
        let p = f * s; // first Piola–Kirchhoff, 3×2
        let gradient = self.shape_gradients.map(|gk| self.area * (p * gk));

        // Hessian with respect to vec(F) = (F₀; F₁) (columns stacked).
        let f0 = f.column(0).into_owned();
        let f1 = f.column(1).into_owned();
        // de = L dF: rows (F₀ᵀ, 0), (0, F₁ᵀ), (F₁ᵀ, F₀ᵀ).
        let mut l = nalgebra::Matrix3x6::zeros();
        for i in 0..3 {
            l[(0, i)] = f0[i];
            l[(1, 3 + i)] = f1[i];
            l[(2, i)] = f1[i];
            l[(2, 3 + i)] = f0[i];
        }
        let st = &self.stiffness;
        let q = Matrix3::new(st.c11, st.c12, 0.0, st.c12, st.c22, 0.0, 0.0, 0.0, st.g12);
        let mut h: Matrix6<f64> = l.transpose() * q * l;
        for a in 0..2 {
            for b in 0..2 {
                for i in 0..3 {
                    h[(3 * a + i, 3 * b + i)] += s[(a, b)];
                }
            }
        }
        let s_min = smallest_eigenvalue_sym2(&s);
        if s_min < 0.0 {
            h = project_psd6(h);
        }
        let mut hessian = [[Matrix3::zeros(); 3]; 3];
        for (ka, ga) in self.shape_gradients.iter().enumerate() {
            for (kb, gb) in self.shape_gradients.iter().enumerate() {
                let mut block = Matrix3::zeros();
                for a in 0..2 {
                    for b in 0..2 {
                        let w = ga[a] * gb[b];
                        if w != 0.0 {
                            block += h.fixed_view::<3, 3>(3 * a, 3 * b) * w;
                        }
                    }
                }
                hessian[ka][kb] = block * self.area;
            }
        }
        ElementEval { gradient, hessian }
    }

    /// The largest principal Cauchy membrane stress, in Pa through the thickness.
    ///
    /// σ = F S Fᵀ / J has the eigenvalues of S·FᵀF / J in the tangent plane (and 0 along the
    /// normal); this is the larger of the two in-plane ones.
    pub fn max_principal_stress_pa(&self, x: &[Vector3<f64>; 3]) -> f64 {
        let f = self.deformation_gradient(x);
        let c = f.transpose() * f;
        let j = c.determinant().max(0.0).sqrt();
        if j <= 0.0 {
            return 0.0;
        }
        let s = self.stiffness.stress(&(0.5 * (c - Matrix2::identity())));
        let m = s * c;
        let half_trace = 0.5 * m.trace();
        let disc = (half_trace * half_trace - m.determinant()).max(0.0);
        (half_trace + disc.sqrt()) / j / self.thickness
    }
}

/// G = ½(FᵀF − I).
pub fn green_strain(f: &Matrix3x2<f64>) -> Matrix2<f64> {
    0.5 * (f.transpose() * f - Matrix2::identity())
}

fn smallest_eigenvalue_sym2(s: &Matrix2<f64>) -> f64 {
    let half_trace = 0.5 * (s[(0, 0)] + s[(1, 1)]);
    let half_diff = 0.5 * (s[(0, 0)] - s[(1, 1)]);
    half_trace - (half_diff * half_diff + s[(0, 1)] * s[(0, 1)]).sqrt()
}

/// Clamp the eigenvalues of a symmetric 6×6 matrix at zero.
fn project_psd6(h: Matrix6<f64>) -> Matrix6<f64> {
    let eig = SymmetricEigen::new(h);
    let clamped = Vector6::from_iterator(eig.eigenvalues.iter().map(|&l| l.max(0.0)));
    eig.eigenvectors * Matrix6::from_diagonal(&clamped) * eig.eigenvectors.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_membrane() -> Membrane {
        Membrane {
            course_modulus_n_per_m: 320.0,
            wale_modulus_n_per_m: 640.0,
            poisson_ratio: 0.3,
            shear_modulus_n_per_m: 40.0,
            thickness_mm: 1.0,
            density_kg_per_m3: 260.0,
        }
    }

    fn element() -> MembraneElement {
        let rest = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(0.01, 0.001, 0.0),
            Vector3::new(0.002, 0.008, 0.001),
        ];
        let course = Vector3::new(1.0, 0.3, -0.2);
        MembraneElement::new(
            [0, 1, 2],
            rest,
            course,
            Stiffness::from_membrane(&sample_membrane()),
            1e-3,
        )
        .expect("non-degenerate")
    }

    fn deformed(stretch: f64) -> [Vector3<f64>; 3] {
        [
            Vector3::new(0.0001, -0.0002, 0.0003),
            Vector3::new(0.0105 * stretch, 0.0013, -0.0004),
            Vector3::new(0.0019, 0.0084 * stretch, 0.0016),
        ]
    }

    #[test]
    fn stress_is_the_derivative_of_the_energy_density() {
        let st = Stiffness::from_membrane(&sample_membrane());
        let g = Matrix2::new(0.03, -0.011, -0.011, 0.02);
        let s = st.stress(&g);
        let h = 1e-7;
        // Perturb G symmetrically: dW = S00 dG00 + 2 S01 dG01 + S11 dG11.
        let dw = |dg: Matrix2<f64>| {
            (st.energy_density(&(g + dg * h)) - st.energy_density(&(g - dg * h))) / (2.0 * h)
        };
        assert!((dw(Matrix2::new(1.0, 0.0, 0.0, 0.0)) - s[(0, 0)]).abs() < 1e-6);
        assert!((dw(Matrix2::new(0.0, 0.0, 0.0, 1.0)) - s[(1, 1)]).abs() < 1e-6);
        assert!((dw(Matrix2::new(0.0, 1.0, 1.0, 0.0)) - 2.0 * s[(0, 1)]).abs() < 1e-6);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let e = element();
        let x = deformed(1.04);
        let eval = e.evaluate(&x);
        let h = 1e-8;
        for k in 0..3 {
            for i in 0..3 {
                let mut xp = x;
                let mut xm = x;
                xp[k][i] += h;
                xm[k][i] -= h;
                let fd = (e.energy(&xp) - e.energy(&xm)) / (2.0 * h);
                let an = eval.gradient[k][i];
                assert!(
                    (fd - an).abs() <= 1e-6 * an.abs().max(1e-3),
                    "dE/dx[{k}][{i}]: finite differences {fd}, analytic {an}"
                );
            }
        }
    }

    #[test]
    fn hessian_matches_finite_differences_in_tension() {
        let e = element();
        let x = deformed(1.05);
        let eval = e.evaluate(&x);
        let h = 1e-8;
        for k in 0..3 {
            for i in 0..3 {
                let mut xp = x;
                let mut xm = x;
                xp[k][i] += h;
                xm[k][i] -= h;
                let gp = e.evaluate(&xp).gradient;
                let gm = e.evaluate(&xm).gradient;
                for l in 0..3 {
                    for j in 0..3 {
                        let fd = (gp[l][j] - gm[l][j]) / (2.0 * h);
                        let an = eval.hessian[l][k][(j, i)];
                        assert!(
                            (fd - an).abs() <= 1e-5 * an.abs().max(1.0),
                            "d²E/dx[{l}][{j}]dx[{k}][{i}]: finite differences {fd}, analytic {an}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn projected_hessian_is_psd_in_compression() {
        let e = element();
        let x = deformed(0.9);
        let eval = e.evaluate(&x);
        let mut h = nalgebra::SMatrix::<f64, 9, 9>::zeros();
        for a in 0..3 {
            for b in 0..3 {
                h.fixed_view_mut::<3, 3>(3 * a, 3 * b)
                    .copy_from(&eval.hessian[a][b]);
            }
        }
        let min = SymmetricEigen::new(h).eigenvalues.min();
        assert!(min > -1e-9 * h.norm(), "smallest eigenvalue {min}");
    }

    #[test]
    fn uniaxial_stress_of_a_pure_course_stretch() {
        // A unit square strip in the course/wale frame, stretched by ε along the course with
        // the lateral contraction −ν₁₂ε that makes S₁₁ vanish to first order.
        let st = Stiffness::from_membrane(&sample_membrane());
        let eps = 1e-6;
        let g = Matrix2::new(eps, 0.0, 0.0, -0.3 * eps);
        let s = st.stress(&g);
        assert!((s[(0, 0)] / eps - 320.0).abs() < 1e-6);
        assert!(s[(1, 1)].abs() < 1e-9);
    }
}
