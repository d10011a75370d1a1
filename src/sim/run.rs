//! The simulation driver: checks the inputs, builds the mechanical model in SI units, settles
//! the garment on the body, steps through the motion and measures stress and sliding.

use nalgebra::Vector3;

use super::bending::BendingElement;
use super::contact::{ContactParams, Friction};
use super::integrator::{BodyStep, Model, State, StepParams, StepReport};
use super::orthotropic::{MembraneElement, Stiffness};
use super::surface::{Surface, SurfaceTopology};
use super::{
    PoseSnapshot, SimError, SimGarment, SimResult, SimSettings, SimStats, MAX_STEPS, MAX_TRIANGLES,
};
use crate::progress::Progress;

const MM: f64 = 1e-3;

/// The body motion in SI units: one topology, keyframed positions.
pub struct Keyframes {
    pub triangles: Vec<[u32; 3]>,
    /// Pose times, s, strictly increasing.
    pub times: Vec<f64>,
    /// Per pose, the vertex positions in m.
    pub positions: Vec<Vec<Vector3<f64>>>,
}

impl Keyframes {
    /// Positions at time `t` (linear between keyframes, held outside).
    fn at(&self, t: f64, out: &mut Vec<Vector3<f64>>) {
        out.clear();
        let k = self.times.partition_point(|&tk| tk <= t);
        if k == 0 {
            out.extend_from_slice(&self.positions[0]);
        } else if k >= self.times.len() {
            out.extend_from_slice(&self.positions[self.times.len() - 1]);
        } else {
            let (t0, t1) = (self.times[k - 1], self.times[k]);
            let w = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
            let (a, b) = (&self.positions[k - 1], &self.positions[k]);
            out.extend(a.iter().zip(b).map(|(p, q)| p + (q - p) * w));
        }
    }

    pub fn check(&self) -> Result<(), SimError> {
        let bad = |reason: String| Err(SimError::BadBody { reason });
        if self.triangles.is_empty() {
            return bad("it has no triangles".into());
        }
        if self.times.is_empty() || self.times.len() != self.positions.len() {
            return bad(format!(
                "it has {} pose times for {} poses",
                self.times.len(),
                self.positions.len()
            ));
        }
        for (k, w) in self.times.windows(2).enumerate() {
            if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
                return bad(format!(
                    "pose {} at {} s does not come after pose {k} at {} s",
                    k + 1,
                    w[1],
                    w[0]
                ));
            }
        }
        if self.times.iter().any(|t| !t.is_finite()) {
            return bad("a pose time is not finite".into());
        }
        let nv = self.positions[0].len();
        for (k, frame) in self.positions.iter().enumerate() {
            if frame.len() != nv {
                return bad(format!(
                    "pose {k} has {} vertices, pose 0 has {nv}",
                    frame.len()
                ));
            }
            if frame.iter().any(|p| !p.iter().all(|c| c.is_finite())) {
                return bad(format!("pose {k} has a non-finite vertex position"));
            }
        }
        for (t, tri) in self.triangles.iter().enumerate() {
            if let Some(&v) = tri.iter().find(|&&v| v as usize >= nv) {
                return bad(format!(
                    "triangle {t} refers to vertex {v}, but there are {nv}"
                ));
            }
        }
        Ok(())
    }
}

fn check_setting(
    ok: bool,
    setting: &'static str,
    value: impl ToString,
    why: &'static str,
) -> Result<(), SimError> {
    if ok {
        Ok(())
    } else {
        Err(SimError::BadSetting {
            setting,
            value: value.to_string(),
            why,
        })
    }
}

fn check_settings(s: &SimSettings, vertices: usize) -> Result<(), SimError> {
    check_setting(
        s.friction.is_finite() && (0.0..=10.0).contains(&s.friction),
        "friction",
        s.friction,
        "μ must be between 0 and 10",
    )?;
    check_setting(
        s.contact_thickness_mm.is_finite()
            && s.contact_thickness_mm > 0.0
            && s.contact_thickness_mm <= 100.0,
        "contact_thickness_mm",
        s.contact_thickness_mm,
        "the thickness must be positive and at most 100 mm",
    )?;
    check_setting(
        s.contact_stiffness_kpa_per_mm.is_finite()
            && s.contact_stiffness_kpa_per_mm > 0.0
            && s.contact_stiffness_kpa_per_mm <= 1e6,
        "contact_stiffness_kpa_per_mm",
        s.contact_stiffness_kpa_per_mm,
        "the contact stiffness must be positive and at most 1e6 kPa/mm",
    )?;
    check_setting(
        s.stick_speed_mm_per_s.is_finite()
            && s.stick_speed_mm_per_s > 0.0
            && s.stick_speed_mm_per_s <= 1e4,
        "stick_speed_mm_per_s",
        s.stick_speed_mm_per_s,
        "the stick speed must be positive and at most 1e4 mm/s",
    )?;
    check_setting(
        s.bending_rigidity_n_mm.is_finite() && (0.0..=1e3).contains(&s.bending_rigidity_n_mm),
        "bending_rigidity_n_mm",
        s.bending_rigidity_n_mm,
        "the bending rigidity must be between 0 and 1000 N·mm",
    )?;
    check_setting(
        s.gravity_m_per_s2
            .iter()
            .all(|g| g.is_finite() && g.abs() <= 1e3),
        "gravity_m_per_s2",
        format!("{:?}", s.gravity_m_per_s2.as_slice()),
        "gravity must be finite (at most 1000 m/s² per axis)",
    )?;
    check_setting(
        (1..=1000).contains(&s.steps_per_pose),
        "steps_per_pose",
        s.steps_per_pose,
        "between 1 and 1000 steps per pose",
    )?;
    check_setting(
        s.settle_steps <= 10_000,
        "settle_steps",
        s.settle_steps,
        "at most 10000 settling steps",
    )?;
    check_setting(
        s.newton_tolerance_mm.is_finite()
            && s.newton_tolerance_mm > 0.0
            && s.newton_tolerance_mm <= 10.0,
        "newton_tolerance_mm",
        s.newton_tolerance_mm,
        "the tolerance must be positive and at most 10 mm",
    )?;
    check_setting(
        (1..=10_000).contains(&s.max_newton_iterations),
        "max_newton_iterations",
        s.max_newton_iterations,
        "between 1 and 10000 iterations",
    )?;
    if !s.sliding_region.is_empty() && s.sliding_region.len() != vertices {
        return Err(SimError::LengthMismatch {
            what: "vertices (sliding region flags)",
            expected: s.sliding_region.len(),
            found: vertices,
        });
    }
    Ok(())
}

fn check_membrane(t: usize, m: &crate::material::Membrane) -> Result<(), SimError> {
    let bad = |field: &'static str, value: f64, why: &'static str| {
        Err(SimError::BadMembrane {
            triangle: t,
            field,
            value,
            why,
        })
    };
    for (field, value) in [
        ("course_modulus_n_per_m", m.course_modulus_n_per_m),
        ("wale_modulus_n_per_m", m.wale_modulus_n_per_m),
        ("shear_modulus_n_per_m", m.shear_modulus_n_per_m),
        ("thickness_mm", m.thickness_mm),
        ("density_kg_per_m3", m.density_kg_per_m3),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return bad(field, value, "must be positive");
        }
    }
    let nu = m.poisson_ratio;
    if !(nu.is_finite() && nu >= 0.0) {
        return bad("poisson_ratio", nu, "must be non-negative");
    }
    let nu21 = nu * m.wale_modulus_n_per_m / m.course_modulus_n_per_m;
    if nu * nu21 >= 1.0 {
        return bad(
            "poisson_ratio",
            nu,
            "ν₁₂·ν₂₁ must stay below 1 for a stable material",
        );
    }
    Ok(())
}

/// The garment's mechanical model (SI) from the validated inputs.
/// `fixed` flags prescribed coordinates (3 per vertex), or is empty.
pub fn build_model(
    garment: &SimGarment,
    settings: &SimSettings,
    fixed: Vec<bool>,
) -> Result<Model, SimError> {
    let mesh = &garment.rest;
    let nt = mesh.triangle_count();
    let nv = mesh.vertex_count();
    if nt == 0 {
        return Err(SimError::EmptyGarment);
    }
    if nt > MAX_TRIANGLES {
        return Err(SimError::TooLarge {
            triangles: nt,
            limit: MAX_TRIANGLES,
        });
    }
    for (what, found) in [
        ("course directions", garment.course_direction.len()),
        ("membranes", garment.membrane.len()),
    ] {
        if found != nt {
            return Err(SimError::LengthMismatch {
                what,
                expected: found,
                found: nt,
            });
        }
    }
    if let Some(vertex) = mesh
        .positions
        .iter()
        .position(|p| !p.iter().all(|c| c.is_finite()))
    {
        return Err(SimError::NonFiniteGarment { vertex });
    }
    let rest: Vec<Vector3<f64>> = mesh.positions.iter().map(|p| p * MM).collect();
    let mut membrane = Vec::with_capacity(nt);
    let mut mass = vec![0.0; nv];
    let mut vertex_area = vec![0.0; nv];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        if let Some(&v) = tri.iter().find(|&&v| v as usize >= nv) {
            return Err(SimError::BadIndex {
                triangle: t,
                vertex: v,
                vertices: nv,
            });
        }
        let m = &garment.membrane[t];
        check_membrane(t, m)?;
        let corners = tri.map(|v| rest[v as usize]);
        let area_mm2 = mesh.triangle_area(t);
        let dir = garment.course_direction[t];
        let normal = (corners[1] - corners[0])
            .cross(&(corners[2] - corners[0]))
            .try_normalize(0.0);
        let in_plane = normal.map(|n| dir.dot(&n).abs() < 1e-3).unwrap_or(false);
        if !((dir.norm() - 1.0).abs() < 1e-3 && in_plane) && area_mm2 > 0.0 {
            return Err(SimError::BadCourseDirection {
                triangle: t,
                direction: format!("({:.4}, {:.4}, {:.4})", dir.x, dir.y, dir.z),
            });
        }
        let element = MembraneElement::new(
            *tri,
            corners,
            dir,
            Stiffness::from_membrane(m),
            m.thickness_mm * MM,
        )
        .filter(|_| area_mm2 > 1e-9)
        .ok_or(SimError::DegenerateTriangle {
            triangle: t,
            area_mm2,
        })?;
        let areal_density = m.density_kg_per_m3 * m.thickness_mm * MM;
        for &v in tri {
            mass[v as usize] += areal_density * element.area / 3.0;
            vertex_area[v as usize] += element.area / 3.0;
        }
        membrane.push(element);
    }
    let bending = bending_elements(&mesh.triangles, &rest, settings.bending_rigidity_n_mm * MM);
    Model::new(nv, membrane, bending, mass, vertex_area, fixed).map_err(|e| SimError::LinearSolve {
        step: 0,
        time_s: 0.0,
        detail: e.0,
    })
}

/// One bending element per edge shared by exactly two triangles.
fn bending_elements(
    triangles: &[[u32; 3]],
    rest: &[Vector3<f64>],
    rigidity: f64,
) -> Vec<BendingElement> {
    let mut edges: Vec<(u32, u32, u32, u32)> = Vec::with_capacity(triangles.len() * 3);
    for (t, tri) in triangles.iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            edges.push((a.min(b), a.max(b), t as u32, k as u32));
        }
    }
    edges.sort_unstable();
    let mut out = Vec::new();
    let mut i = 0;
    while i < edges.len() {
        let mut j = i + 1;
        while j < edges.len() && edges[j].0 == edges[i].0 && edges[j].1 == edges[i].1 {
            j += 1;
        }
        if j - i == 2 {
            let (t1, k1) = (edges[i].2 as usize, edges[i].3 as usize);
            let t2 = edges[i + 1].2 as usize;
            let tri1 = triangles[t1];
            let (x0, x1, x2) = (tri1[k1], tri1[(k1 + 1) % 3], tri1[(k1 + 2) % 3]);
            let x3 = triangles[t2].iter().copied().find(|&v| v != x0 && v != x1);
            if let Some(x3) = x3 {
                let ids = [x0, x1, x2, x3];
                let corners = ids.map(|v| rest[v as usize]);
                if let Some(el) = BendingElement::new(ids, &corners, rigidity) {
                    out.push(el);
                }
            }
        }
        i = j;
    }
    out
}

/// Running maxima of the metrics.
struct Metrics {
    triangle_max: Vec<f64>,
    vertex_max: Vec<f64>,
    /// Per vertex: body triangle and barycentric coordinates of its anchor.
    anchors: Vec<(u32, [f64; 3])>,
}

impl Metrics {
    fn triangle_stress_kpa(model: &Model, x: &[Vector3<f64>]) -> Vec<f64> {
        model
            .membrane
            .iter()
            .map(|el| el.max_principal_stress_pa(&el.vertices.map(|v| x[v as usize])) * 1e-3)
            .collect()
    }

    fn sliding_mm(
        &self,
        topology: &SurfaceTopology,
        body: &Surface,
        x: &[Vector3<f64>],
    ) -> Vec<f64> {
        self.anchors
            .iter()
            .zip(x)
            .map(|(&(t, b), xi)| {
                let offset = xi - body.point(topology, t, b);
                let n = body.face_normals[t as usize];
                (offset - n * n.dot(&offset)).norm() / MM
            })
            .collect()
    }

    fn record(&mut self, stress: &[f64], sliding: &[f64]) {
        for (m, s) in self.triangle_max.iter_mut().zip(stress) {
            *m = m.max(*s);
        }
        for (m, s) in self.vertex_max.iter_mut().zip(sliding) {
            *m = m.max(*s);
        }
    }
}

/// Run the whole simulation (inputs in the interface's units; `body` in SI).
pub fn run(
    garment: &SimGarment,
    body: &Keyframes,
    settings: &SimSettings,
    progress: &dyn Progress,
) -> Result<SimResult, SimError> {
    let nv = garment.rest.vertex_count();
    check_settings(settings, nv)?;
    body.check()?;
    let poses = body.times.len();
    let spp = settings.steps_per_pose as u64;
    let total_steps = (poses as u64 - 1) * spp + settings.settle_steps as u64;
    if total_steps > MAX_STEPS {
        return Err(SimError::TooManySteps {
            steps: total_steps,
            limit: MAX_STEPS,
        });
    }
    let mut model = build_model(garment, settings, Vec::new())?;
    progress.stage("simulate", poses as u64);

    let topology = SurfaceTopology::new(body.triangles.clone(), &body.positions[0]);
    let mut start = Surface::new(&topology, body.positions[0].clone());
    let mut end = start.clone();
    let first_interval = if poses > 1 {
        body.times[1] - body.times[0]
    } else {
        1.0 / 30.0
    };
    let mut params = StepParams {
        h: first_interval / spp as f64,
        gravity: settings.gravity_m_per_s2,
        contact_stiffness: settings.contact_stiffness_kpa_per_mm * 1e6,
        contact: ContactParams {
            thickness: settings.contact_thickness_mm * MM,
            friction: settings.friction,
            epsilon: 0.0,
        },
        tolerance: settings.newton_tolerance_mm * MM,
        max_iterations: settings.max_newton_iterations,
    };
    params.contact.epsilon = settings.stick_speed_mm_per_s * MM * params.h;

    let x0: Vec<Vector3<f64>> = garment.rest.positions.iter().map(|p| p * MM).collect();
    let mut hint = vec![0u32; nv];
    for (h, x) in hint.iter_mut().zip(&x0) {
        *h = start.closest(&topology, x, 0).triangle;
    }
    let mut state = State {
        x: x0,
        v: vec![Vector3::zeros(); nv],
        hint,
    };
    let mut stats = SimStats::default();
    let mut contacts: Vec<Friction> = Vec::new();
    let record_step =
        |report: &StepReport, step: u64, time_s: f64, settle: bool, stats: &mut SimStats| {
            if settle {
                stats.settle_steps += 1;
            } else {
                stats.steps += 1;
            }
            stats.newton_iterations += report.iterations as u64;
            stats.linear_solves += report.linear_solves as u64;
            stats.max_final_step_mm = stats.max_final_step_mm.max(report.final_step / MM);
            stats.last_final_step_mm = report.final_step / MM;
            stats.max_penetration_mm = stats.max_penetration_mm.max(report.max_penetration / MM);
            if report.converged {
                Ok(())
            } else {
                Err(SimError::NoConvergence {
                    step,
                    time_s,
                    iterations: report.iterations,
                    residual_mm: report.final_step / MM,
                    tolerance_mm: settings.newton_tolerance_mm,
                })
            }
        };
    let linear_error = |step: u64, time_s: f64| {
        move |e: super::integrator::LinearFailure| SimError::LinearSolve {
            step,
            time_s,
            detail: e.0,
        }
    };

    // Settle with the body held in pose 0.
    for s in 0..settings.settle_steps as u64 {
        if progress.cancelled() {
            return Err(SimError::Cancelled);
        }
        let step_body = BodyStep {
            topology: &topology,
            start: &start,
            end: &end,
        };
        let report = model
            .step(&mut state, Some(&step_body), None, &params, &mut contacts)
            .map_err(linear_error(s, body.times[0]))?;
        record_step(&report, s, body.times[0], true, &mut stats)?;
    }

    // Anchor every vertex to its closest body point and start measuring.
    let anchors: Vec<(u32, [f64; 3])> = state
        .x
        .iter()
        .zip(state.hint.iter_mut())
        .map(|(x, h)| {
            let c = start.closest(&topology, x, *h);
            *h = c.triangle;
            (c.triangle, c.barycentric)
        })
        .collect();
    let mut metrics = Metrics {
        triangle_max: vec![f64::NEG_INFINITY; garment.rest.triangle_count()],
        vertex_max: vec![0.0; nv],
        anchors,
    };
    let mut snapshots = Vec::new();
    let mut observe = |pose: Option<usize>,
                       time_s: f64,
                       x: &[Vector3<f64>],
                       surface: &Surface,
                       model: &Model,
                       metrics: &mut Metrics| {
        let stress = Metrics::triangle_stress_kpa(model, x);
        let sliding = metrics.sliding_mm(&topology, surface, x);
        metrics.record(&stress, &sliding);
        if let (Some(pose), true) = (pose, settings.keep_poses) {
            snapshots.push(PoseSnapshot {
                pose,
                time_s,
                positions_mm: x.iter().map(|p| p / MM).collect(),
                triangle_stress_kpa: stress,
                vertex_sliding_mm: sliding,
            });
        }
    };
    observe(
        Some(0),
        body.times[0],
        &state.x,
        &start,
        &model,
        &mut metrics,
    );
    progress.advance(1);

    let mut positions = Vec::new();
    let mut step_index = settings.settle_steps as u64;
    for k in 0..poses.saturating_sub(1) {
        let (t0, t1) = (body.times[k], body.times[k + 1]);
        params.h = (t1 - t0) / spp as f64;
        params.contact.epsilon = settings.stick_speed_mm_per_s * MM * params.h;
        for s in 0..spp {
            if progress.cancelled() {
                return Err(SimError::Cancelled);
            }
            let t_end = if s + 1 == spp {
                t1
            } else {
                t0 + (t1 - t0) * (s + 1) as f64 / spp as f64
            };
            std::mem::swap(&mut start, &mut end);
            body.at(t_end, &mut positions);
            end.set_positions(&topology, &positions);
            let step_body = BodyStep {
                topology: &topology,
                start: &start,
                end: &end,
            };
            let report = model
                .step(&mut state, Some(&step_body), None, &params, &mut contacts)
                .map_err(linear_error(step_index, t_end))?;
            record_step(&report, step_index, t_end, false, &mut stats)?;
            let pose = (s + 1 == spp).then_some(k + 1);
            observe(pose, t_end, &state.x, &end, &model, &mut metrics);
            step_index += 1;
        }
        progress.advance(k as u64 + 2);
    }

    let region = |v: usize| settings.sliding_region.is_empty() || settings.sliding_region[v];
    let (mut d_max, mut d_vertex) = (0.0f64, 0usize);
    for (v, &d) in metrics.vertex_max.iter().enumerate() {
        if region(v) && d > d_max {
            d_max = d;
            d_vertex = v;
        }
    }
    let (mut s_max, mut s_tri) = (f64::NEG_INFINITY, 0usize);
    for (t, &s) in metrics.triangle_max.iter().enumerate() {
        if s > s_max {
            s_max = s;
            s_tri = t;
        }
    }
    let mut sorted = metrics.triangle_max.clone();
    sorted.sort_by(f64::total_cmp);
    // Nearest-rank 99th percentile.
    let rank = ((0.99 * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    Ok(SimResult {
        sigma_max_kpa: s_max,
        sigma_p99_kpa: sorted[rank - 1],
        sigma_max_triangle: s_tri,
        d_max_mm: d_max,
        d_max_vertex: d_vertex,
        triangle_sigma_max_kpa: metrics.triangle_max,
        vertex_sliding_max_mm: metrics.vertex_max,
        poses: snapshots,
        stats,
    })
}
