//! Implicit Euler time stepping by projected Newton on the incremental potential.
//!
//! One step from time tₙ to tₙ₊₁ = tₙ + h minimises
//!
//!   E(x) = Σᵢ mᵢ/(2h²) |xᵢ − x̂ᵢ|² − Σᵢ mᵢ g·xᵢ + Σ membrane + Σ bending + Σ contact + Σ friction
//!
//! with x̂ = xₙ + h vₙ (Martin et al. 2011; IPC's formulation). Its minimiser is the
//! backward-Euler update; then vₙ₊₁ = (xₙ₊₁ − xₙ)/h. Friction is lagged over the step (its
//! normal forces, tangent bases and reference points are taken at xₙ), and the penalty contact
//! is evaluated on the body's true distance at every trial position, so E is one fixed function
//! of x for the whole step: each Newton iteration assembles the gradient and the PSD-projected
//! Hessian into the fixed sparse pattern, solves with the reused symbolic Cholesky and
//! backtracks on E (Armijo), and the iteration converges on that one energy. It stops when the
//! Newton step moves no vertex by more than the tolerance.
//!
//! Everything here is in SI units (m, kg, s, N, J).

use nalgebra::{Matrix3, Vector3};

use super::bending::BendingElement;
use super::contact::{tangent_basis, ContactParams, Friction, Penalty};
use super::linear::{BlockId, NewtonSystem, NO_BLOCK};
use super::orthotropic::MembraneElement;
use super::surface::{Surface, SurfaceTopology};

/// Where friction acts, a step has converged only when its Newton step is also below this
/// fraction of the stick zone ε = ε_v h: the stick zone is that small, so a looser tolerance
/// would stop Newton while a sliding vertex is still held as if stuck.
const STICK_TOLERANCE: f64 = 0.1;

/// Body triangles whose normal turns more than 25° from a vertex's contact normal are the other
/// wall of a crease (see `find_penalties`).
const CREASE_COS: f64 = 0.9;

/// Friction is lagged again at most this many times per step…
const MAX_LAGGING_ROUNDS: u32 = 8;
/// …until no vertex's lagged normal force changes by more than this fraction of the largest
/// one.
const LAG_TOLERANCE: f64 = 1e-2;

/// Work arrays of the Newton iteration.
struct NewtonScratch<'a> {
    g: &'a mut [Vector3<f64>],
    rhs: &'a mut [f64],
    trial: &'a mut Vec<Vector3<f64>>,
    penalties: &'a mut Vec<Penalty>,
    trial_penalties: &'a mut Vec<Penalty>,
}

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
    /// The penalty contacts are queried at `x` (into `penalties`).
    #[allow(clippy::too_many_arguments)]
    fn total_energy(
        &self,
        x: &[Vector3<f64>],
        xn: &[Vector3<f64>],
        xhat: &[Vector3<f64>],
        body: Option<&BodyStep<'_>>,
        friction: &[Friction],
        p: &StepParams,
        hint: &mut [u32],
        penalties: &mut Vec<Penalty>,
    ) -> f64 {
        let inv_h2 = 1.0 / (p.h * p.h);
        let mut e = 0.0;
        for i in 0..self.vertex_count {
            let m = self.mass[i];
            e += 0.5 * m * inv_h2 * (x[i] - xhat[i]).norm_squared()
                - m * p.gravity.dot(&(x[i] - xn[i]));
        }
        e += self.elastic_energy(x);
        self.find_penalties(x, body, p, hint, penalties);
        for c in penalties.iter() {
            e += c.energy(&x[c.vertex as usize], &p.contact);
        }
        for c in friction {
            e += c.energy(&x[c.vertex as usize], &p.contact);
        }
        e
    }

    /// Assemble gradient (into `g`) and Hessian (into the system) at `x`.
    fn assemble(
        &mut self,
        x: &[Vector3<f64>],
        xhat: &[Vector3<f64>],
        penalties: &[Penalty],
        friction: &[Friction],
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
        for c in penalties {
            let i = c.vertex as usize;
            let (cg, ch) = c.gradient_hessian(&x[i], &p.contact);
            g[i] += cg;
            self.system.add_block(self.diagonal_blocks[i], &ch);
        }
        for c in friction {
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

    /// The penalty contacts at `x`: every garment vertex closer to the body (at the end of the
    /// step) than the contact thickness, with the tangent plane at its closest body point.
    fn find_penalties(
        &self,
        x: &[Vector3<f64>],
        body: Option<&BodyStep<'_>>,
        p: &StepParams,
        hint: &mut [u32],
        out: &mut Vec<Penalty>,
    ) {
        out.clear();
        let Some(body) = body else {
            return;
        };
        for (i, xi) in x.iter().enumerate() {
            let cp = body.end.closest(body.topology, xi, hint[i]);
            hint[i] = cp.triangle;
            if cp.distance >= p.contact.thickness {
                continue;
            }
            let stiffness = p.contact_stiffness * self.vertex_area[i];
            out.push(Penalty {
                vertex: i as u32,
                plane_point: cp.point,
                normal: cp.normal,
                stiffness,
            });
            // In a crease of the body (the back of a bent knee) the vertex also touches the
            // opposite wall; with the closest point alone the contact energy would have a kink
            // along the crease's bisector, and Newton would stall on it.
            if let Some(other) = body.end.closest_facing(
                body.topology,
                xi,
                &cp.normal,
                CREASE_COS,
                p.contact.thickness,
            ) {
                if other.distance < p.contact.thickness {
                    out.push(Penalty {
                        vertex: i as u32,
                        plane_point: other.point,
                        normal: other.normal,
                        stiffness,
                    });
                }
            }
        }
    }

    /// The friction of the step, lagged at `lag`: every vertex inside the contact thickness
    /// there, with its normal force and tangent basis there. At the first lagging round `lag`
    /// is the start of the step `xn` on the body's start surface; afterwards the converged
    /// end of the step on the end surface. The reference point is always the one that moves
    /// with the body point the vertex touched at `xn`.
    #[allow(clippy::too_many_arguments)]
    fn lag_friction(
        &self,
        xn: &[Vector3<f64>],
        lag: &[Vector3<f64>],
        at_start: bool,
        body: Option<&BodyStep<'_>>,
        p: &StepParams,
        hint: &mut [u32],
        out: &mut Vec<Friction>,
    ) {
        out.clear();
        let Some(body) = body else {
            return;
        };
        if p.contact.friction <= 0.0 {
            return;
        }
        for (i, xi) in lag.iter().enumerate() {
            let surface = if at_start { body.start } else { body.end };
            let cp = surface.closest(body.topology, xi, hint[i]);
            hint[i] = cp.triangle;
            let gap = p.contact.thickness - cp.distance;
            if gap <= 0.0 {
                continue;
            }
            let touched = if at_start {
                cp
            } else {
                body.start.closest(body.topology, &xn[i], cp.triangle)
            };
            let b_end = body
                .end
                .point(body.topology, touched.triangle, touched.barycentric);
            out.push(Friction {
                vertex: i as u32,
                normal_force: p.contact_stiffness * self.vertex_area[i] * gap,
                tangent: tangent_basis(&cp.normal),
                origin: xn[i] + (b_end - touched.point),
            });
        }
    }

    /// The largest change of the lagged normal forces between two laggings, and the largest
    /// lagged normal force after them, each as a penetration into the contact thickness (m):
    /// a vertex's normal force over its penalty stiffness.
    fn lag_change(&self, before: &[Friction], after: &[Friction], p: &StepParams) -> (f64, f64) {
        let depth = |c: &Friction| {
            c.normal_force / (p.contact_stiffness * self.vertex_area[c.vertex as usize])
        };
        let (mut a, mut b) = (before.iter().peekable(), after.iter().peekable());
        let mut change = 0.0f64;
        let largest = after.iter().map(depth).fold(0.0, f64::max);
        loop {
            match (a.peek(), b.peek()) {
                (None, None) => return (change, largest),
                (Some(x), Some(y)) if x.vertex == y.vertex => {
                    change = change.max((depth(x) - depth(y)).abs());
                    a.next();
                    b.next();
                }
                (Some(x), Some(y)) if x.vertex < y.vertex => {
                    change = change.max(depth(x));
                    a.next();
                }
                (Some(x), None) => {
                    change = change.max(depth(x));
                    a.next();
                }
                (_, Some(y)) => {
                    change = change.max(depth(y));
                    b.next();
                }
            }
        }
    }

    /// Newton iterations on the step's energy (friction lagged as given) from `x` until the
    /// Newton step is below `tolerance`. Counts into `report`; whether it converged.
    #[allow(clippy::too_many_arguments)]
    fn newton(
        &mut self,
        x: &mut Vec<Vector3<f64>>,
        xn: &[Vector3<f64>],
        xhat: &[Vector3<f64>],
        body: Option<&BodyStep<'_>>,
        friction: &[Friction],
        p: &StepParams,
        tolerance: f64,
        hint: &mut [u32],
        s: &mut NewtonScratch<'_>,
        report: &mut StepReport,
    ) -> Result<bool, LinearFailure> {
        let n = self.vertex_count;
        let mut converged = false;
        let mut stalled = 0u32;
        let mut e0 = self.total_energy(x, xn, xhat, body, friction, p, hint, s.penalties);
        while report.iterations < p.max_iterations {
            report.iterations += 1;
            self.assemble(x, xhat, s.penalties, friction, p, s.g);
            for i in 0..n {
                for k in 0..3 {
                    s.rhs[3 * i + k] = -s.g[i][k];
                }
            }
            self.system.factor_and_solve(s.rhs).map_err(LinearFailure)?;
            report.linear_solves += 1;
            let mut step_max = 0.0f64;
            let mut step_vertex = 0usize;
            let mut slope = 0.0;
            for i in 0..n {
                for k in 0..3 {
                    let d = s.rhs[3 * i + k];
                    if !d.is_finite() {
                        return Err(LinearFailure("the Newton step is not finite".into()));
                    }
                    if d.abs() > step_max {
                        step_vertex = i;
                    }
                    step_max = step_max.max(d.abs());
                    slope += d * s.g[i][k];
                }
            }
            report.final_step = step_max;
            tracing::trace!(
                iteration = report.iterations,
                step_m = step_max,
                vertex = step_vertex,
                at = ?x[step_vertex].as_slice(),
                contacts = s.penalties.len(),
                friction = friction.len(),
                "newton iteration"
            );
            if step_max <= tolerance {
                for (xi, d) in x.iter_mut().zip(s.rhs.chunks_exact(3)) {
                    *xi += Vector3::new(d[0], d[1], d[2]);
                }
                converged = true;
                break;
            }
            // Backtracking line search on the incremental potential.
            let mut alpha = 1.0;
            let mut accepted = false;
            let mut e = e0;
            for _ in 0..30 {
                for ((t, xi), d) in s.trial.iter_mut().zip(x.iter()).zip(s.rhs.chunks_exact(3)) {
                    *t = xi + Vector3::new(d[0], d[1], d[2]) * alpha;
                }
                e = self.total_energy(
                    s.trial,
                    xn,
                    xhat,
                    body,
                    friction,
                    p,
                    hint,
                    s.trial_penalties,
                );
                if e <= e0 + 1e-4 * alpha * slope {
                    accepted = true;
                    break;
                }
                alpha *= 0.5;
            }
            tracing::trace!(alpha, accepted, "line search");
            // Without a decrease even for tiny steps the energy is flat to rounding here: take
            // the small step (it cannot hurt) and give up after a few in a row.
            std::mem::swap(x, s.trial);
            std::mem::swap(s.penalties, s.trial_penalties);
            e0 = e;
            if accepted {
                stalled = 0;
            } else {
                stalled += 1;
                if stalled >= 3 {
                    break;
                }
            }
        }
        Ok(converged)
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
        friction: &mut Vec<Friction>,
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
        let mut penalties = Vec::new();
        let mut trial_penalties = Vec::new();
        let mut report = StepReport::default();
        let mut relagged = Vec::new();
        // Friction is lagged (IPC): the step is solved with the normal forces and tangents of
        // the lag point, then lagged again at the solution and re-solved until the normal
        // forces agree, so that a vertex that comes into contact during the step feels its
        // friction in that step and not only from the next one.
        self.lag_friction(&xn, &xn, true, body, p, &mut state.hint, friction);
        for round in 0..MAX_LAGGING_ROUNDS {
            // Inside the stick zone of friction (|u| < ε) a step of the tolerance's size can
            // still be the whole sliding of a step: measure convergence against ε as well.
            let tolerance = if friction.is_empty() {
                p.tolerance
            } else {
                p.tolerance.min(STICK_TOLERANCE * p.contact.epsilon)
            };
            let converged = self.newton(
                &mut x,
                &xn,
                &xhat,
                body,
                friction,
                p,
                tolerance,
                &mut state.hint,
                &mut NewtonScratch {
                    g: &mut g,
                    rhs: &mut rhs,
                    trial: &mut trial,
                    penalties: &mut penalties,
                    trial_penalties: &mut trial_penalties,
                },
                &mut report,
            )?;
            if !converged {
                break;
            }
            self.lag_friction(&xn, &x, false, body, p, &mut state.hint, &mut relagged);
            let (change, largest) = self.lag_change(friction, &relagged, p);
            tracing::trace!(
                round,
                change_m = change,
                largest_m = largest,
                "friction lagged again"
            );
            if change <= LAG_TOLERANCE * largest || round + 1 == MAX_LAGGING_ROUNDS {
                report.converged = true;
                break;
            }
            std::mem::swap(friction, &mut relagged);
        }
        // Deepest penetration at the end of the step.
        self.find_penalties(&x, body, p, &mut state.hint, &mut penalties);
        report.max_penetration = penalties
            .iter()
            .map(|c| (-c.distance(&x[c.vertex as usize])).max(0.0))
            .fold(0.0, f64::max);
        for i in 0..n {
            state.v[i] = (x[i] - xn[i]) / p.h;
        }
        state.x = x;
        Ok(report)
    }
}
