//! Implicit Euler time stepping by projected Newton on the incremental potential.
//!
//! One step from time tₙ to tₙ₊₁ = tₙ + h minimises
//!
//!   E(x) = Σᵢ mᵢ/(2h²) |xᵢ − x̂ᵢ|² − Σᵢ mᵢ g·xᵢ + Σ membrane + Σ bending + Σ contact + Σ friction
//!
//! with x̂ = xₙ + h vₙ (Martin et al. 2011; IPC's formulation). Its minimiser is the
//! backward-Euler update; then vₙ₊₁ = (xₙ₊₁ − xₙ)/h. Each Newton iteration re-queries the
//! contacts at the current iterate, assembles the gradient and the PSD-projected Hessian into
//! the fixed sparse pattern, solves with the reused symbolic Cholesky and backtracks on E
//! (Armijo). It stops when the Newton step moves no vertex by more than the tolerance.
//!
//! Everything here is in SI units (m, kg, s, N, J).

use nalgebra::{Matrix3, Vector3};

use super::bending::BendingElement;
use super::contact::{tangent_basis, ContactParams, VertexContact};
use super::linear::{BlockId, NewtonSystem, NO_BLOCK};
use super::orthotropic::MembraneElement;
use super::surface::{Surface, SurfaceTopology};

/// Contacts are frozen once a Newton step moves no vertex by more than this (m)…
const FREEZE_STEP: f64 = 1e-4;
/// …or after this many iterations of a step.
const FREEZE_ITERATIONS: u32 = 30;
/// A frozen solve is accepted when re-queried contacts change no vertex's penetration into the
/// contact thickness by more than this (m): with the default contact stiffness, 10 Pa of
/// contact pressure.
const DRIFT_TOLERANCE: f64 = 1e-6;

/// Where friction acts, a step has converged only when its Newton step is also below this
/// fraction of the stick zone ε = ε_v h: the stick zone is that small, so a looser tolerance
/// would stop Newton while a sliding vertex is still held as if stuck.
const STICK_TOLERANCE: f64 = 0.1;

/// The garment as a discrete mechanical system.
pub struct Model {
    pub vertex_count: usize,
    pub membrane: Vec<MembraneElement>,
    membrane_blocks: Vec<[BlockId; 9]>,
    pub bending: Vec<BendingElement>,
    bending_blocks: Vec<[BlockId; 16]>,
    /// Lumped vertex masses, kg.
    pub mass: Vec<f64>,
    /// Lumped vertex areas (a third of the adjacent rest areas), m².
    pub vertex_area: Vec<f64>,
    diagonal_blocks: Vec<BlockId>,
    /// Coordinates (3 per vertex, vertex-major) whose values are prescribed (Dirichlet), e.g.
    /// the clamps of a test strip. Empty when nothing is fixed.
    pub fixed: Vec<bool>,
    system: NewtonSystem,
}

/// Scalar parameters of a step.
#[derive(Debug, Clone, Copy)]
pub struct StepParams {
    pub h: f64,
    pub gravity: Vector3<f64>,
    /// Contact pressure per penetration, Pa/m.
    pub contact_stiffness: f64,
    pub contact: ContactParams,
    /// Body contacts are looked for up to this distance beyond the thickness, m.
    pub contact_margin: f64,
    /// Newton tolerance on the largest vertex move of a Newton step, m.
    pub tolerance: f64,
    pub max_iterations: u32,
}

/// The moving state of the garment.
#[derive(Debug, Clone)]
pub struct State {
    pub x: Vec<Vector3<f64>>,
    pub v: Vec<Vector3<f64>>,
    /// Per vertex, the body triangle closest last time (warm start of the contact query).
    pub hint: Vec<u32>,
}

/// What one step did.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepReport {
    pub iterations: u32,
    pub linear_solves: u32,
    /// The last Newton step's largest vertex move, m.
    pub final_step: f64,
    pub converged: bool,
    /// Deepest penetration of a garment vertex below the body surface at the end of the step, m.
    pub max_penetration: f64,
}

/// The body at the start and the end of a step.
pub struct BodyStep<'a> {
    pub topology: &'a SurfaceTopology,
    pub start: &'a Surface,
    pub end: &'a Surface,
}

/// A failure of the linear algebra.
#[derive(Debug)]
pub struct LinearFailure(pub String);

impl Model {
    pub fn new(
        vertex_count: usize,
        membrane: Vec<MembraneElement>,
        bending: Vec<BendingElement>,
        mass: Vec<f64>,
        vertex_area: Vec<f64>,
        fixed: Vec<bool>,
    ) -> Result<Model, LinearFailure> {
        let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(membrane.len() * 3 + bending.len() * 6);
        for el in &membrane {
            let v = el.vertices;
            pairs.extend([(v[0], v[1]), (v[1], v[2]), (v[0], v[2])]);
        }
        for el in &bending {
            let v = el.vertices;
            for a in 0..4 {
                for b in a + 1..4 {
                    pairs.push((v[a], v[b]));
                }
            }
        }
        let system = NewtonSystem::new(vertex_count, &pairs).map_err(LinearFailure)?;
        let membrane_blocks = membrane
            .iter()
            .map(|el| {
                let mut ids = [NO_BLOCK; 9];
                for a in 0..3 {
                    for b in 0..3 {
                        ids[3 * a + b] = system.block(el.vertices[a], el.vertices[b]);
                    }
                }
                ids
            })
            .collect();
        let bending_blocks = bending
            .iter()
            .map(|el| {
                let mut ids = [NO_BLOCK; 16];
                for a in 0..4 {
                    for b in 0..4 {
                        ids[4 * a + b] = system.block(el.vertices[a], el.vertices[b]);
                    }
                }
                ids
            })
            .collect();
        let diagonal_blocks = (0..vertex_count as u32)
            .map(|v| system.block(v, v))
            .collect();
        Ok(Model {
            vertex_count,
            membrane,
            membrane_blocks,
            bending,
            bending_blocks,
            mass,
            vertex_area,
            diagonal_blocks,
            fixed,
            system,
        })
    }

    /// The elastic (membrane + bending) gradient added into `g`.
    #[cfg(test)]
    fn elastic_gradient(&self, x: &[Vector3<f64>], g: &mut [Vector3<f64>]) {
        for el in &self.membrane {
            let c = el.vertices.map(|v| x[v as usize]);
            let eval = el.evaluate(&c);
            for (k, &v) in el.vertices.iter().enumerate() {
                g[v as usize] += eval.gradient[k];
            }
        }
        for el in &self.bending {
            let c = el.vertices.map(|v| x[v as usize]);
            let eval = el.evaluate(&c);
            for (k, &v) in el.vertices.iter().enumerate() {
                g[v as usize] += eval.gradient[k];
            }
        }
    }

    /// Total elastic energy at `x`.
    pub fn elastic_energy(&self, x: &[Vector3<f64>]) -> f64 {
        let mut e = 0.0;
        for el in &self.membrane {
            e += el.energy(&el.vertices.map(|v| x[v as usize]));
        }
        for el in &self.bending {
            e += el.energy(&el.vertices.map(|v| x[v as usize]));
        }
        e
    }

    /// The internal elastic forces' negative, −f = ∂E_elastic/∂x, per vertex (N): at a clamp
    /// this is the force the clamp must exert.
    #[cfg(test)]
    pub fn elastic_forces(&self, x: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        let mut g = vec![Vector3::zeros(); self.vertex_count];
        self.elastic_gradient(x, &mut g);
        g
    }

    /// The incremental potential at `x` for the step from `xn` (predicted position `xhat`).
    fn total_energy(
        &self,
        x: &[Vector3<f64>],
        xn: &[Vector3<f64>],
        xhat: &[Vector3<f64>],
        contacts: &[VertexContact],
        p: &StepParams,
    ) -> f64 {
        let inv_h2 = 1.0 / (p.h * p.h);
        let mut e = 0.0;
        for i in 0..self.vertex_count {
            let m = self.mass[i];
            e += 0.5 * m * inv_h2 * (x[i] - xhat[i]).norm_squared()
                - m * p.gravity.dot(&(x[i] - xn[i]));
        }
        e += self.elastic_energy(x);
        for c in contacts {
            e += c.energy(&x[c.vertex as usize], &p.contact);
        }
        e
    }

    /// Assemble gradient (into `g`) and Hessian (into the system) at `x`.
    fn assemble(
        &mut self,
        x: &[Vector3<f64>],
        xhat: &[Vector3<f64>],
        contacts: &[VertexContact],
        p: &StepParams,
        g: &mut [Vector3<f64>],
    ) {
        let inv_h2 = 1.0 / (p.h * p.h);
        self.system.clear();
        for i in 0..self.vertex_count {
            let m = self.mass[i];
            g[i] = (x[i] - xhat[i]) * (m * inv_h2) - p.gravity * m;
            self.system.add_block(
                self.diagonal_blocks[i],
                &(Matrix3::identity() * (m * inv_h2)),
            );
        }
        for (el, ids) in self.membrane.iter().zip(&self.membrane_blocks) {
            let c = el.vertices.map(|v| x[v as usize]);
            let eval = el.evaluate(&c);
            for (k, &v) in el.vertices.iter().enumerate() {
                g[v as usize] += eval.gradient[k];
            }
            for a in 0..3 {
                for b in 0..3 {
                    let id = ids[3 * a + b];
                    if id != NO_BLOCK {
                        self.system.add_block(id, &eval.hessian[a][b]);
                    }
                }
            }
        }
        for (el, ids) in self.bending.iter().zip(&self.bending_blocks) {
            let c = el.vertices.map(|v| x[v as usize]);
            let eval = el.evaluate(&c);
            for (k, &v) in el.vertices.iter().enumerate() {
                g[v as usize] += eval.gradient[k];
            }
            for a in 0..4 {
                for b in 0..4 {
                    let id = ids[4 * a + b];
                    if id != NO_BLOCK {
                        self.system.add_block(id, &eval.hessian[a][b]);
                    }
                }
            }
        }
        for c in contacts {
            let i = c.vertex as usize;
            let (cg, ch) = c.gradient_hessian(&x[i], &p.contact);
            g[i] += cg;
            self.system.add_block(self.diagonal_blocks[i], &ch);
        }
        if !self.fixed.is_empty() {
            // Eliminate the prescribed coordinates: their rows and columns become the
            // identity and their gradient zero, so their Newton step is zero.
            self.system.fix_dofs(&self.fixed);
            for (i, gi) in g.iter_mut().enumerate() {
                for k in 0..3 {
                    if self.fixed[3 * i + k] {
                        gi[k] = 0.0;
                    }
                }
            }
        }
    }

    /// The contacts of every garment vertex near the body at the iterate `x`.
    fn find_contacts(
        &self,
        x: &[Vector3<f64>],
        xn: &[Vector3<f64>],
        body: Option<&BodyStep<'_>>,
        p: &StepParams,
        hint: &mut [u32],
        out: &mut Vec<VertexContact>,
    ) {
        out.clear();
        let Some(body) = body else {
            return;
        };
        let reach = p.contact.thickness + p.contact_margin;
        for i in 0..self.vertex_count {
            let cp = body.end.closest(body.topology, &x[i], hint[i]);
            hint[i] = cp.triangle;
            if cp.distance >= reach {
                continue;
            }
            let stiffness = p.contact_stiffness * self.vertex_area[i];
            let normal_force = stiffness * (p.contact.thickness - cp.distance).max(0.0);
            let b_start = body.start.point(body.topology, cp.triangle, cp.barycentric);
            out.push(VertexContact {
                vertex: i as u32,
                plane_point: cp.point,
                normal: cp.normal,
                stiffness,
                normal_force,
                tangent: tangent_basis(&cp.normal),
                friction_origin: xn[i] + (cp.point - b_start),
            });
        }
    }

    /// How far the frozen contacts are from the ones re-queried at `x`: the largest change,
    /// over all vertices, of the penetration into the contact thickness (which sets both the
    /// penalty force and the friction's normal force), in m.
    fn contact_drift(
        &self,
        x: &[Vector3<f64>],
        body: Option<&BodyStep<'_>>,
        p: &StepParams,
        hint: &mut [u32],
        frozen: &[VertexContact],
    ) -> f64 {
        let Some(body) = body else {
            return 0.0;
        };
        let d_hat = p.contact.thickness;
        let mut next = frozen.iter().peekable();
        let mut drift = 0.0f64;
        for (i, xi) in x.iter().enumerate() {
            let cp = body.end.closest(body.topology, xi, hint[i]);
            hint[i] = cp.triangle;
            let now = (d_hat - cp.distance).max(0.0);
            let (plane, lagged) = match next.peek() {
                Some(c) if c.vertex as usize == i => next.next().map_or((0.0, 0.0), |c| {
                    let lagged = if c.stiffness > 0.0 {
                        c.normal_force / c.stiffness
                    } else {
                        0.0
                    };
                    ((d_hat - c.distance(xi)).max(0.0), lagged)
                }),
                _ => (0.0, 0.0),
            };
            drift = drift.max((now - plane).abs()).max((now - lagged).abs());
        }
        drift
    }

    /// Advance `state` by one implicit Euler step against the body moving from `body.start` to
    /// `body.end` (no contact without a body). `targets` holds the end-of-step values of the
    /// fixed coordinates (the others are ignored).
    pub fn step(
        &mut self,
        state: &mut State,
        body: Option<&BodyStep<'_>>,
        targets: Option<&[Vector3<f64>]>,
        p: &StepParams,
        contacts: &mut Vec<VertexContact>,
    ) -> Result<StepReport, LinearFailure> {
        let n = self.vertex_count;
        let xn = state.x.clone();
        let xhat: Vec<Vector3<f64>> = (0..n).map(|i| xn[i] + state.v[i] * p.h).collect();
        let mut x = xhat.clone();
        if let Some(t) = targets {
            for i in 0..n {
                for k in 0..3 {
                    if self.fixed.get(3 * i + k).copied().unwrap_or(false) {
                        x[i][k] = t[i][k];
                    }
                }
            }
        }
        let mut g = vec![Vector3::zeros(); n];
        let mut rhs = vec![0.0; 3 * n];
        let mut trial = x.clone();
        let mut report = StepReport::default();
        let mut stalled = 0u32;
        // Contacts (planes, normal forces, tangent bases) are re-queried at every iteration
        // until the iterate is close, then frozen so that Newton converges on one energy; a
        // converged frozen solve is accepted only if the contacts re-queried there agree with
        // the frozen ones, otherwise they are refreshed and the iteration goes on.
        let mut frozen = false;
        while report.iterations < p.max_iterations {
            report.iterations += 1;
            if !frozen {
                self.find_contacts(&x, &xn, body, p, &mut state.hint, contacts);
            }
            self.assemble(&x, &xhat, contacts, p, &mut g);
            for i in 0..n {
                for k in 0..3 {
                    rhs[3 * i + k] = -g[i][k];
                }
            }
            self.system
                .factor_and_solve(&mut rhs)
                .map_err(LinearFailure)?;
            report.linear_solves += 1;
            let mut step_max = 0.0f64;
            let mut slope = 0.0;
            for i in 0..n {
                for k in 0..3 {
                    let d = rhs[3 * i + k];
                    if !d.is_finite() {
                        return Err(LinearFailure("the Newton step is not finite".into()));
                    }
                    step_max = step_max.max(d.abs());
                    slope += d * g[i][k];
                }
            }
            report.final_step = step_max;
            tracing::trace!(
                iteration = report.iterations,
                step_m = step_max,
                frozen,
                contacts = contacts.len(),
                "newton iteration"
            );
            // Inside the stick zone of friction (|u| < ε) a step of the tolerance's size can
            // still be the whole sliding of a step: measure convergence against ε as well.
            let sticking =
                p.contact.friction > 0.0 && contacts.iter().any(|c| c.normal_force > 0.0);
            let tolerance = if sticking {
                p.tolerance.min(STICK_TOLERANCE * p.contact.epsilon)
            } else {
                p.tolerance
            };
            if step_max <= tolerance {
                for i in 0..n {
                    x[i] += Vector3::new(rhs[3 * i], rhs[3 * i + 1], rhs[3 * i + 2]);
                }
                let drift = if frozen {
                    self.contact_drift(&x, body, p, &mut state.hint, contacts)
                } else {
                    0.0
                };
                tracing::trace!(
                    drift_m = drift,
                    "contacts re-queried at the converged iterate"
                );
                if drift <= DRIFT_TOLERANCE.min(p.tolerance) {
                    report.converged = true;
                    break;
                }
                frozen = false;
                continue;
            }
            if step_max <= FREEZE_STEP || report.iterations >= FREEZE_ITERATIONS {
                frozen = true;
            }
            // Backtracking line search on the incremental potential (contacts held fixed).
            let e0 = self.total_energy(&x, &xn, &xhat, contacts, p);
            let mut alpha = 1.0;
            let mut accepted = false;
            for _ in 0..30 {
                for i in 0..n {
                    trial[i] =
                        x[i] + Vector3::new(rhs[3 * i], rhs[3 * i + 1], rhs[3 * i + 2]) * alpha;
                }
                let e = self.total_energy(&trial, &xn, &xhat, contacts, p);
                if e <= e0 + 1e-4 * alpha * slope {
                    accepted = true;
                    break;
                }
                alpha *= 0.5;
            }
            tracing::trace!(alpha, accepted, "line search");
            if accepted {
                std::mem::swap(&mut x, &mut trial);
                stalled = 0;
            } else {
                // No decrease even for tiny steps: the energy is flat to rounding here. Take
                // the small step (it cannot hurt) and give up after a few in a row.
                std::mem::swap(&mut x, &mut trial);
                stalled += 1;
                if stalled >= 3 {
                    break;
                }
            }
        }
        // Deepest penetration at the end of the step.
        self.find_contacts(&x, &xn, body, p, &mut state.hint, contacts);
        report.max_penetration = contacts
            .iter()
            .map(|c| {
                (c.plane_point - x[c.vertex as usize])
                    .dot(&c.normal)
                    .max(0.0)
            })
            .fold(0.0, f64::max);
        for i in 0..n {
            state.v[i] = (x[i] - xn[i]) / p.h;
        }
        state.x = x;
        Ok(report)
    }
}
