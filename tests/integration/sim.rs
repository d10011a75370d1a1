//! Simulator area: validation against analytic and limiting answers (docs/simulation.md).
//!
//! Each test sets up a scene whose answer is known without the simulator: a block on an
//! incline (Coulomb's threshold tan θ = μ and the sliding acceleration g(sin θ − μ cos θ)), a
//! drape coming to rest, a tight tube on a still body (no sliding, hoop stress of its stretch),
//! and a short motion simulated with two time steps.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use knitd::body::BodyTrack;
use knitd::material::Membrane;
use knitd::mesh::TriMesh;
use knitd::progress::{NoProgress, Progress};
use knitd::sim::{scenes, simulate, SimError, SimGarment, SimResult, SimSettings};
use nalgebra::Vector3;

/// The firm pattern's constants of the bundled library, written out: the tests' input.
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

fn garment(mesh: TriMesh, course: impl Fn(&Vector3<f64>) -> Vector3<f64>) -> SimGarment {
    let course_direction = scenes::directions_in_plane(&mesh, course);
    let membrane = vec![firm(); mesh.triangle_count()];
    SimGarment {
        rest: mesh,
        course_direction,
        membrane,
    }
}

fn times(poses: usize, duration: f64) -> Vec<f64> {
    (0..poses)
        .map(|k| duration * k as f64 / (poses - 1) as f64)
        .collect()
}

/// A sheet resting d̂ above a plane tilted by θ about the x axis, simulated for `duration`.
fn incline(theta: f64, settings: &SimSettings, duration: f64) -> SimResult {
    let uphill = Vector3::new(0.0, theta.cos(), theta.sin());
    let normal = Vector3::new(0.0, -theta.sin(), theta.cos());
    let plane = scenes::sheet(
        -Vector3::x() * 1000.0 - uphill * 1000.0,
        Vector3::x(),
        uphill,
        2000.0,
        2000.0,
        1,
        1,
    );
    let body = scenes::still_body(&plane, vec![0.0, duration]);
    let sheet = scenes::sheet(
        normal * settings.contact_thickness_mm - Vector3::x() * 20.0 - uphill * 20.0,
        Vector3::x(),
        uphill,
        40.0,
        40.0,
        8,
        8,
    );
    let g = garment(sheet, |_| Vector3::x());
    simulate(&g, &body, settings, &NoProgress).expect("simulates")
}

#[test]
fn a_sheet_on_an_incline_slides_only_when_tan_theta_exceeds_mu() {
    let mu = 0.3;
    let duration = 0.5;
    let settings = SimSettings {
        friction: mu,
        steps_per_pose: 50,
        settle_steps: 0,
        ..SimSettings::default()
    };
    let g = 9.81;
    // Below the threshold friction sticks: the smooth Coulomb law lets a stuck vertex creep
    // by less than ε_v·h per step, so less than ε_v·T in all.
    let creep_bound_mm = settings.stick_speed_mm_per_s * duration;
    for ratio in [0.5, 0.9] {
        let theta = (ratio * mu).atan();
        let r = incline(theta, &settings, duration);
        assert!(
            r.d_max_mm < creep_bound_mm,
            "tan θ = {ratio} μ: slid {} mm (creep bound {creep_bound_mm} mm)",
            r.d_max_mm
        );
    }
    // Above it the sheet slides with a = g (sin θ − μ cos θ): s = ½ a T². Backward Euler
    // overshoots by the factor (1 + 1/N) with N = 50 steps.
    for ratio in [1.1, 1.5] {
        let theta = (ratio * mu).atan();
        let r = incline(theta, &settings, duration);
        let expected_mm = 0.5 * g * (theta.sin() - mu * theta.cos()) * duration * duration * 1e3;
        let rel = (r.d_max_mm - expected_mm).abs() / expected_mm;
        assert!(
            rel < 0.05,
            "tan θ = {ratio} μ: slid {} mm, Coulomb says {expected_mm} mm ({:.1} % off)",
            r.d_max_mm,
            rel * 100.0
        );
    }
}

#[test]
fn a_drape_over_a_sphere_comes_to_rest_outside_it() {
    let radius = 50.0;
    let center = Vector3::zeros();
    let ball = scenes::sphere(center, radius, 24, 48);
    let duration = 1.5;
    let poses = 31;
    let body = scenes::still_body(&ball, times(poses, duration));
    let settings = SimSettings {
        settle_steps: 0,
        keep_poses: true,
        ..SimSettings::default()
    };
    let side = 160.0;
    let sheet = scenes::sheet(
        Vector3::new(
            -side / 2.0,
            -side / 2.0,
            radius + settings.contact_thickness_mm,
        ),
        Vector3::x(),
        Vector3::y(),
        side,
        side,
        24,
        24,
    );
    let corners = [0usize, 24, 24 * 25, 25 * 25 - 1];
    let g = garment(sheet, |_| Vector3::x());
    let r = simulate(&g, &body, &settings, &NoProgress).expect("simulates");
    let last = &r.poses[poses - 1];
    let before = &r.poses[poses - 2];
    let dt = last.time_s - before.time_s;
    let speed = last
        .positions_mm
        .iter()
        .zip(&before.positions_mm)
        .map(|(a, b)| (a - b).norm() / dt)
        .fold(0.0, f64::max);
    // At rest: no vertex moves faster than the friction's stick speed.
    assert!(
        speed < settings.stick_speed_mm_per_s,
        "still moving at {speed} mm/s"
    );
    // It did drape: the corners hang well below the top of the sphere.
    for &c in &corners {
        let drop = radius - last.positions_mm[c].z;
        assert!(drop > 30.0, "corner {c} only {drop} mm below the top");
    }
    // And it lies on the sphere, not in it.
    let inside = last
        .positions_mm
        .iter()
        .map(|p| (p - center).norm())
        .fold(f64::INFINITY, f64::min);
    assert!(
        inside > radius,
        "a vertex is {} mm inside the sphere",
        radius - inside
    );
}

/// Vertices around the cylinder body: its facets lie up to 50·(1 − cos(π/96)) = 0.03 mm
/// inside the round cylinder.
const BODY_AROUND: usize = 96;

/// A cylinder body of radius 50 mm (z from −150 to 150) whose radius bulges by `bulge(t)` mm
/// around z = 0 (a muscle contracting).
fn bulging_cylinder(times: Vec<f64>, bulge: impl Fn(f64) -> f64) -> BodyTrack {
    scenes::moving_body(times, |t| {
        let b = bulge(t);
        scenes::tube_with_radius(-150.0, 300.0, BODY_AROUND, 60, |z| {
            50.0 + b * (-(z / 30.0) * (z / 30.0)).exp()
        })
    })
}

/// A tube 1 % narrower than the body plus the contact thickness, 160 mm long, courses around.
fn tight_tube(settings: &SimSettings) -> SimGarment {
    let rest_radius = (50.0 + settings.contact_thickness_mm) / 1.01;
    let mesh = scenes::tube(rest_radius, -80.0, 160.0, 64, 32);
    garment(mesh, scenes::around_z)
}

#[test]
fn a_tight_tube_on_a_still_body_does_not_slide_and_carries_its_hoop_stress() {
    let settings = SimSettings::default();
    let duration = 1.0;
    let body = bulging_cylinder(times(11, duration), |_| 0.0);
    let r = simulate(&tight_tube(&settings), &body, &settings, &NoProgress).expect("simulates");
    let creep_bound_mm = settings.stick_speed_mm_per_s * duration;
    assert!(
        r.d_max_mm < creep_bound_mm,
        "slid {} mm on a body that does not move",
        r.d_max_mm
    );
    // The tube is stretched around by ε = (contact radius)/(rest radius) − 1, where the
    // contact radius lies between the facets' distance from the axis and the body's vertex
    // radius, each plus d̂. Its hoop stress lies between the uniaxial value E₁ε (free to
    // shorten axially) and C₁₁ε = E₁ε/(1 − ν₁₂ν₂₁) (held axially by friction).
    let m = firm();
    let rest_radius = tight_tube(&settings).rest.positions[0].xy().norm();
    let d_hat = settings.contact_thickness_mm;
    let facet = 50.0 * (std::f64::consts::PI / BODY_AROUND as f64).cos();
    let (eps_low, eps_high) = (
        (facet + d_hat) / rest_radius - 1.0,
        (50.0 + d_hat) / rest_radius - 1.0,
    );
    let nu21 = m.poisson_ratio * m.wale_modulus_n_per_m / m.course_modulus_n_per_m;
    let to_kpa = 1.0 / m.thickness_mm; // N/m over mm = kPa
    let low = m.course_modulus_n_per_m * eps_low * to_kpa;
    let high = m.course_modulus_n_per_m * eps_high * to_kpa / (1.0 - m.poisson_ratio * nu21);
    let median = {
        let mut s = r.triangle_sigma_max_kpa.clone();
        s.sort_by(f64::total_cmp);
        s[s.len() / 2]
    };
    assert!(
        median > 0.98 * low && median < 1.02 * high,
        "hoop stress {median} kPa outside [{low}, {high}] kPa"
    );
}

#[test]
fn halving_the_time_step_barely_changes_the_metrics_of_a_short_motion() {
    let duration = 0.5;
    let body = bulging_cylinder(times(11, duration), |t| 12.0 * t / duration);
    let run = |steps_per_pose| {
        let settings = SimSettings {
            steps_per_pose,
            ..SimSettings::default()
        };
        simulate(&tight_tube(&settings), &body, &settings, &NoProgress).expect("simulates")
    };
    let coarse = run(2);
    let fine = run(4);
    // The bulge stretches the tube and pushes it along the axis: both metrics are well above
    // their resting values.
    eprintln!(
        "coarse σ_max {} σ_p99 {} d_max {}; fine σ_max {} σ_p99 {} d_max {}",
        coarse.sigma_max_kpa,
        coarse.sigma_p99_kpa,
        coarse.d_max_mm,
        fine.sigma_max_kpa,
        fine.sigma_p99_kpa,
        fine.d_max_mm
    );
    assert!(fine.sigma_max_kpa > 8.0, "σ_max {}", fine.sigma_max_kpa);
    assert!(fine.d_max_mm > 1.0, "d_max {}", fine.d_max_mm);
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(
        rel(coarse.sigma_max_kpa, fine.sigma_max_kpa) < 0.02,
        "σ_max {} vs {} kPa",
        coarse.sigma_max_kpa,
        fine.sigma_max_kpa
    );
    assert!(
        rel(coarse.sigma_p99_kpa, fine.sigma_p99_kpa) < 0.02,
        "σ_p99 {} vs {} kPa",
        coarse.sigma_p99_kpa,
        fine.sigma_p99_kpa
    );
    assert!(
        rel(coarse.d_max_mm, fine.d_max_mm) < 0.05,
        "d_max {} vs {} mm",
        coarse.d_max_mm,
        fine.d_max_mm
    );
}

/// Records the progress calls and cancels after `cancel_after` advances.
struct Recorder {
    stages: Mutex<Vec<(String, u64)>>,
    advanced: AtomicU64,
    cancel_after: u64,
}

impl Progress for Recorder {
    fn stage(&self, name: &str, total: u64) {
        if let Ok(mut s) = self.stages.lock() {
            s.push((name.to_string(), total));
        }
    }
    fn advance(&self, done: u64) {
        self.advanced.store(done, Ordering::SeqCst);
    }
    fn cancelled(&self) -> bool {
        self.advanced.load(Ordering::SeqCst) >= self.cancel_after
    }
}

#[test]
fn progress_counts_poses_and_cancel_stops_between_steps() {
    let settings = SimSettings {
        settle_steps: 1,
        ..SimSettings::default()
    };
    let body = bulging_cylinder(times(6, 0.25), |t| 20.0 * t);
    let g = tight_tube(&settings);
    let all = Recorder {
        stages: Mutex::new(Vec::new()),
        advanced: AtomicU64::new(0),
        cancel_after: u64::MAX,
    };
    let r = simulate(&g, &body, &settings, &all).expect("simulates");
    assert_eq!(
        *all.stages.lock().expect("lock"),
        vec![("simulate".to_string(), 6)]
    );
    assert_eq!(all.advanced.load(Ordering::SeqCst), 6);
    assert_eq!(r.stats.steps, 5 * 2);
    assert_eq!(r.stats.settle_steps, 1);
    assert!(r.stats.linear_solves >= r.stats.steps);
    assert_eq!(r.triangle_sigma_max_kpa.len(), g.rest.triangle_count());
    assert_eq!(r.vertex_sliding_max_mm.len(), g.rest.vertex_count());
    assert!(r.poses.is_empty());

    let cancelling = Recorder {
        stages: Mutex::new(Vec::new()),
        advanced: AtomicU64::new(0),
        cancel_after: 2,
    };
    let err = simulate(&g, &body, &settings, &cancelling).expect_err("cancelled");
    assert!(matches!(err, SimError::Cancelled), "{err}");
    assert_eq!(cancelling.advanced.load(Ordering::SeqCst), 2);
}

#[test]
fn the_same_inputs_give_the_same_bits() {
    let settings = SimSettings::default();
    let body = bulging_cylinder(times(4, 0.15), |t| 20.0 * t);
    let g = tight_tube(&settings);
    let a = simulate(&g, &body, &settings, &NoProgress).expect("simulates");
    let b = simulate(&g, &body, &settings, &NoProgress).expect("simulates");
    assert_eq!(a, b);
}

#[test]
fn bad_inputs_are_refused_with_the_reason() {
    let settings = SimSettings::default();
    let body = bulging_cylinder(times(2, 0.1), |_| 0.0);
    let good = tight_tube(&settings);

    let mut g = good.clone();
    g.membrane.pop();
    let err = simulate(&g, &body, &settings, &NoProgress).expect_err("refused");
    assert!(matches!(err, SimError::LengthMismatch { .. }), "{err}");

    let mut g = good.clone();
    g.membrane[3].poisson_ratio = 1.0; // ν₁₂ν₂₁ = 2
    let err = simulate(&g, &body, &settings, &NoProgress).expect_err("refused");
    assert!(
        matches!(err, SimError::BadMembrane { triangle: 3, .. }),
        "{err}"
    );

    let mut g = good.clone();
    g.course_direction[5] = Vector3::z();
    let err = simulate(&g, &body, &settings, &NoProgress).expect_err("refused");
    assert!(
        matches!(err, SimError::BadCourseDirection { triangle: 5, .. }),
        "{err}"
    );

    let bad = SimSettings {
        friction: -0.1,
        ..SimSettings::default()
    };
    let err = simulate(&good, &body, &bad, &NoProgress).expect_err("refused");
    assert!(
        matches!(
            err,
            SimError::BadSetting {
                setting: "friction",
                ..
            }
        ),
        "{err}"
    );

    let bad = SimSettings {
        sliding_region: vec![true; 3],
        ..SimSettings::default()
    };
    let err = simulate(&good, &body, &bad, &NoProgress).expect_err("refused");
    assert!(matches!(err, SimError::LengthMismatch { .. }), "{err}");

    let mut b = body.clone();
    b.times[1] = 0.0;
    let err = simulate(&good, &b, &settings, &NoProgress).expect_err("refused");
    assert!(matches!(err, SimError::BadBody { .. }), "{err}");
}

#[test]
fn degenerate_and_oversized_inputs_are_refused_before_any_work() {
    let settings = SimSettings::default();
    let body = bulging_cylinder(times(2, 0.1), |_| 0.0);
    let good = tight_tube(&settings);

    // Vertex 1 collapsed onto vertex 0: triangle 0 (which has both) has no area.
    let mut g = good.clone();
    g.rest.positions[1] = g.rest.positions[0];
    let err = simulate(&g, &body, &settings, &NoProgress).expect_err("refused");
    assert!(
        matches!(err, SimError::DegenerateTriangle { triangle: 0, .. }),
        "{err}"
    );

    let mut g = good.clone();
    g.rest.positions[7].y = f64::NAN;
    let err = simulate(&g, &body, &settings, &NoProgress).expect_err("refused");
    assert!(
        matches!(err, SimError::NonFiniteGarment { vertex: 7 }),
        "{err}"
    );

    // More triangles than the limit.
    let cells = (knitd::sim::MAX_TRIANGLES / 2 + 1) as f64;
    let n = cells.sqrt().ceil() as usize;
    let huge = scenes::sheet(
        Vector3::zeros(),
        Vector3::x(),
        Vector3::y(),
        1000.0,
        1000.0,
        n,
        n,
    );
    let g = garment(huge, |_| Vector3::x());
    let err = simulate(&g, &body, &settings, &NoProgress).expect_err("refused");
    assert!(matches!(err, SimError::TooLarge { .. }), "{err}");

    // More time steps than the limit: 101 poses × 1000 steps per pose.
    let long = bulging_cylinder(times(101, 10.0), |_| 0.0);
    let bad = SimSettings {
        steps_per_pose: 1000,
        ..SimSettings::default()
    };
    let err = simulate(&good, &long, &bad, &NoProgress).expect_err("refused");
    assert!(
        matches!(err, SimError::TooManySteps { steps, limit } if steps > limit),
        "{err}"
    );
}

#[test]
fn a_newton_solve_that_runs_out_of_iterations_is_an_error_that_names_the_step() {
    // One Newton iteration cannot settle a tube onto a body it is tight on.
    let settings = SimSettings {
        max_newton_iterations: 1,
        ..SimSettings::default()
    };
    let body = bulging_cylinder(times(3, 0.1), |t| 100.0 * t);
    let err = simulate(&tight_tube(&settings), &body, &settings, &NoProgress)
        .expect_err("does not converge");
    match &err {
        SimError::NoConvergence {
            iterations,
            residual_mm,
            tolerance_mm,
            ..
        } => {
            assert_eq!(*iterations, 1);
            assert!(residual_mm > tolerance_mm, "{err}");
        }
        other => panic!("expected NoConvergence, got {other}"),
    }
    let text = err.to_string();
    assert!(text.contains("time step"), "{text}");
    use miette::Diagnostic as _;
    assert!(err.help().is_some());
}
