//! Validation: a strip pulled along the course (or the wale) with free lateral edges reproduces
//! the membrane modulus of that direction and the Poisson contraction −ν ε.
//!
//! The strip is clamped only where a tensile test would not constrain it: the end coordinates
//! along the pull, one corner across it, and the out-of-plane coordinate everywhere (the
//! membrane has no out-of-plane stiffness in a flat state). The homogeneous uniaxial state then
//! satisfies every clamp, and the clamp's reaction force is the force of a tensile tester.

use nalgebra::Vector3;

use super::contact::ContactParams;
use super::integrator::{State, StepParams};
use super::run::build_model;
use super::{scenes, SimGarment, SimSettings};
use crate::material::Membrane;

struct Measured {
    modulus_n_per_m: f64,
    force_n: f64,
    lateral_strain: f64,
}

fn pull(course: Vector3<f64>, eps: f64, m: Membrane) -> Measured {
    let (length, width, nu, nv) = (100.0, 20.0, 20, 4);
    let mesh = scenes::sheet(
        Vector3::zeros(),
        Vector3::x(),
        Vector3::y(),
        length,
        width,
        nu,
        nv,
    );
    let nvert = mesh.vertex_count();
    let garment = SimGarment {
        course_direction: vec![course; mesh.triangle_count()],
        membrane: vec![m; mesh.triangle_count()],
        rest: mesh.clone(),
    };
    let settings = SimSettings {
        bending_rigidity_n_mm: 0.0,
        ..SimSettings::default()
    };
    let left = |p: &Vector3<f64>| p.x == 0.0;
    let right = |p: &Vector3<f64>| p.x == length;
    let mut fixed = vec![false; 3 * nvert];
    let mut target = Vec::with_capacity(nvert);
    for (i, p) in mesh.positions.iter().enumerate() {
        let mut t = p * 1e-3;
        if left(p) || right(p) {
            fixed[3 * i] = true;
        }
        if right(p) {
            t.x = length * (1.0 + eps) * 1e-3;
        }
        fixed[3 * i + 2] = true;
        target.push(t);
    }
    fixed[1] = true; // vertex 0 is the corner (0, 0): hold it across the pull
    let mut model = build_model(&garment, &settings, fixed).expect("model");
    let mut state = State {
        x: mesh.positions.iter().map(|p| p * 1e-3).collect(),
        v: vec![Vector3::zeros(); nvert],
        hint: vec![0; nvert],
    };
    // A quasi-static solve: a time step so long that inertia does not matter.
    let params = StepParams {
        h: 1e4,
        gravity: Vector3::zeros(),
        contact_stiffness: 0.0,
        contact: ContactParams {
            thickness: 1e-3,
            friction: 0.0,
            epsilon: 1e-6,
        },
        tolerance: 1e-11,
        max_iterations: 50,
    };
    let mut contacts = Vec::new();
    let report = model
        .step(&mut state, None, Some(&target), &params, &mut contacts)
        .expect("solves");
    assert!(report.converged, "{report:?}");
    let forces = model.elastic_forces(&state.x);
    let force_n: f64 = mesh
        .positions
        .iter()
        .zip(&forces)
        .filter(|(p, _)| right(p))
        .map(|(_, f)| f.x)
        .sum();
    // Lateral strain at mid-length, where the clamps' influence would be smallest.
    let mid: Vec<usize> = (0..nvert)
        .filter(|&i| mesh.positions[i].x == length / 2.0)
        .collect();
    let ys: Vec<f64> = mid.iter().map(|&i| state.x[i].y).collect();
    let spread = ys.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - ys.iter().cloned().fold(f64::INFINITY, f64::min);
    Measured {
        modulus_n_per_m: force_n / (width * 1e-3 * eps),
        force_n,
        lateral_strain: spread / (width * 1e-3) - 1.0,
    }
}

fn firm() -> Membrane {
    Membrane {
        course_modulus_n_per_m: 320.0,
        wale_modulus_n_per_m: 640.0,
        poisson_ratio: 0.30,
        shear_modulus_n_per_m: 40.0,
        thickness_mm: 1.0,
        density_kg_per_m3: 260.0,
    }
}

/// The exact St. Venant–Kirchhoff answer: nominal force (1 + ε)·E·(ε + ε²/2)·W and lateral
/// stretch √(1 − 2ν(ε + ε²/2)).
fn exact(modulus: f64, nu: f64, eps: f64, width_m: f64) -> (f64, f64) {
    let g = eps + 0.5 * eps * eps;
    (
        (1.0 + eps) * modulus * g * width_m,
        (1.0 - 2.0 * nu * g).sqrt() - 1.0,
    )
}

#[test]
fn a_strip_pulled_along_the_course_has_the_course_modulus() {
    let m = firm();
    let eps = 0.005;
    let r = pull(Vector3::x(), eps, m);
    let e1 = m.course_modulus_n_per_m;
    assert!(
        (r.modulus_n_per_m - e1).abs() < 0.02 * e1,
        "measured {} N/m, pattern says {e1} N/m",
        r.modulus_n_per_m
    );
    let nu12 = m.poisson_ratio;
    assert!(
        (r.lateral_strain + nu12 * eps).abs() < 0.02 * nu12 * eps,
        "lateral strain {}, expected −ν₁₂ε = {}",
        r.lateral_strain,
        -nu12 * eps
    );
    // And the nonlinear model itself to solver precision.
    let (force, lateral) = exact(e1, nu12, eps, 0.02);
    assert!(
        (r.force_n - force).abs() < 1e-6 * force,
        "{} vs {force}",
        r.force_n
    );
    assert!((r.lateral_strain - lateral).abs() < 1e-6 * lateral.abs());
}

#[test]
fn a_strip_pulled_along_the_wale_has_the_wale_modulus() {
    let m = firm();
    let eps = 0.005;
    // Course across the strip: the wale n × course = z × y = −x runs along the pull.
    let r = pull(Vector3::y(), eps, m);
    let e2 = m.wale_modulus_n_per_m;
    assert!(
        (r.modulus_n_per_m - e2).abs() < 0.02 * e2,
        "measured {} N/m, pattern says {e2} N/m",
        r.modulus_n_per_m
    );
    let nu21 = m.poisson_ratio * e2 / m.course_modulus_n_per_m;
    assert!(
        (r.lateral_strain + nu21 * eps).abs() < 0.02 * nu21 * eps,
        "lateral strain {}, expected −ν₂₁ε = {}",
        r.lateral_strain,
        -nu21 * eps
    );
    let (force, lateral) = exact(e2, nu21, eps, 0.02);
    assert!(
        (r.force_n - force).abs() < 1e-6 * force,
        "{} vs {force}",
        r.force_n
    );
    assert!((r.lateral_strain - lateral).abs() < 1e-6 * lateral.abs());
}
