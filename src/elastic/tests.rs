//! The inverse design's bookkeeping around the simulator, with a stand-in simulator whose
//! answers are known (the physics is tested in `crate::sim`, the whole loop on the bundled
//! examples in the integration tests).

use std::cell::RefCell;
use std::sync::Mutex;

use nalgebra::Vector3;

use super::*;

/// A strip of `n` triangles along x (each shares an edge with the next).
fn strip(n: usize) -> TriMesh {
    let mut positions = Vec::new();
    for i in 0..=n / 2 + 1 {
        positions.push(Vector3::new(10.0 * i as f64, 0.0, 0.0));
        positions.push(Vector3::new(10.0 * i as f64, 10.0, 0.0));
    }
    let triangles = (0..n as u32)
        .map(|t| {
            let k = t / 2;
            if t % 2 == 0 {
                [2 * k, 2 * k + 2, 2 * k + 1]
            } else {
                [2 * k + 1, 2 * k + 2, 2 * k + 3]
            }
        })
        .collect();
    TriMesh::new(positions, triangles)
}

fn membrane(modulus: f64) -> Membrane {
    Membrane {
        course_modulus_n_per_m: modulus,
        wale_modulus_n_per_m: modulus,
        poisson_ratio: 0.3,
        shear_modulus_n_per_m: modulus / 3.0,
        thickness_mm: 1.0,
        density_kg_per_m3: 300.0,
    }
}

/// Stress peaks in the middle of the strip and falls with softer membranes; sliding grows with
/// the soft share. Records what it was asked.
struct StandIn {
    calls: Mutex<Vec<(usize, bool)>>,
    slide_per_soft_mm: f64,
}

impl StandIn {
    fn simulate(
        &self,
        garment: &SimGarment,
        body: &BodyTrack,
        settings: &SimSettings,
        progress: &dyn Progress,
    ) -> Result<SimResult, SimError> {
        let n = garment.membrane.len();
        let soft = garment
            .membrane
            .iter()
            .filter(|m| m.course_modulus_n_per_m < 50.0)
            .count();
        self.calls.lock().unwrap().push((soft, settings.keep_poses));
        progress.stage("simulate", body.frames.len() as u64);
        let sigma: Vec<f64> = garment
            .membrane
            .iter()
            .enumerate()
            .map(|(t, m)| {
                let peak = 1.0 + 4.0 * (1.0 - ((t as f64 + 0.5) / n as f64 - 0.5).abs() * 2.0);
                peak * m.course_modulus_n_per_m / 100.0
            })
            .collect();
        let vertices = garment.rest.vertex_count();
        let sliding = vec![self.slide_per_soft_mm * soft as f64; vertices];
        let poses = if settings.keep_poses {
            (0..body.frames.len())
                .map(|k| crate::sim::PoseSnapshot {
                    pose: k,
                    time_s: body.times[k],
                    positions_mm: garment.rest.positions.clone(),
                    triangle_stress_kpa: sigma.clone(),
                    vertex_sliding_mm: sliding.clone(),
                })
                .collect()
        } else {
            Vec::new()
        };
        Ok(SimResult {
            sigma_max_kpa: sigma.iter().copied().fold(0.0, f64::max),
            sigma_p99_kpa: 0.5,
            sigma_max_triangle: 0,
            d_max_mm: sliding[0],
            d_max_vertex: 0,
            triangle_sigma_max_kpa: sigma,
            vertex_sliding_max_mm: sliding,
            poses,
            stats: SimStats::default(),
        })
    }
}

fn body() -> BodyTrack {
    BodyTrack {
        triangles: vec![[0, 1, 2]],
        frames: vec![vec![Vector3::zeros(), Vector3::x(), Vector3::y()]; 3],
        times: vec![0.0, 0.5, 1.0],
    }
}

/// Records stage names; cancels once `cancel_after` stages began.
#[derive(Default)]
struct Recorder {
    stages: Mutex<Vec<String>>,
    cancel_after: Option<usize>,
}

impl Progress for Recorder {
    fn stage(&self, name: &str, _total: u64) {
        self.stages.lock().unwrap().push(name.to_string());
    }
    fn advance(&self, _done: u64) {}
    fn cancelled(&self) -> bool {
        self.cancel_after
            .is_some_and(|n| self.stages.lock().unwrap().len() >= n)
    }
}

fn input<'a>(
    worn: &'a TriMesh,
    frames: &'a [Frame],
    fixed: &'a [Option<u8>],
    body: &'a BodyTrack,
) -> ElasticInput<'a> {
    ElasticInput {
        worn,
        frames,
        fixed_levels: fixed,
        membranes: [membrane(100.0), membrane(60.0), membrane(20.0)],
        body,
        settings: SimSettings::default(),
        max_sliding_mm: 10.0,
        max_iterations: 12,
    }
}

fn frames(n: usize) -> Vec<Frame> {
    vec![
        Frame {
            course: Vector3::x(),
            wale: Vector3::y(),
            normal: Vector3::z(),
        };
        n
    ]
}

#[test]
fn the_report_follows_the_loop_and_keeps_the_chosen_poses() {
    let worn = strip(40);
    let frames = frames(40);
    let fixed = vec![None; 40];
    let body = body();
    let stand_in = StandIn {
        calls: Mutex::new(Vec::new()),
        slide_per_soft_mm: 1.0,
    };
    let ticks = RefCell::new(0.0);
    let clock = || {
        *ticks.borrow_mut() += 1.5;
        *ticks.borrow()
    };
    let progress = Recorder::default();
    let outcome = inverse_design_with(
        &input(&worn, &frames, &fixed, &body),
        &clock,
        &progress,
        &|g, b, s, p| stand_in.simulate(g, b, s, p),
    )
    .unwrap();
    let report = &outcome.report;
    let calls = stand_in.calls.lock().unwrap().clone();
    // all-firm, all-soft, then one simulation per iteration after the start.
    assert_eq!(calls.len(), 2 + report.iterations.len() - 1);
    assert_eq!(calls[0], (0, true));
    assert_eq!(calls[1], (40, false), "all-soft needs no pose snapshots");
    assert_eq!(report.all_soft.d_max_mm, 40.0);
    assert_eq!(report.stop, Stop::SlidingLimit);
    assert!(report.iterations.last().unwrap().figures.d_max_mm > 10.0);
    let kept = &report.iterations[report.chosen];
    assert!(kept.figures.d_max_mm <= 10.0 && report.met_limit);
    assert!(kept.figures.sigma_max_kpa < report.all_firm.sigma_max_kpa);
    assert_eq!(report.chosen, report.iterations.len() - 2);
    assert_eq!(kept.triangles_per_level.iter().sum::<usize>(), 40);
    assert_eq!(
        outcome.levels.iter().filter(|&&l| l == 2).count(),
        kept.triangles_per_level[2]
    );
    // Seconds come from the clock passed in: one tick before, one after each simulation.
    assert_eq!(report.all_firm.seconds, 1.5);
    // The kept distribution's simulation keeps its poses; σ scale is all-firm's.
    assert_eq!(outcome.chosen.poses.len(), 3);
    assert_eq!(
        outcome.chosen.triangle_sigma_max_kpa,
        outcome.chosen.poses[0].triangle_stress_kpa
    );
    assert_eq!(
        outcome.all_firm_sigma_max_kpa,
        report.all_firm.sigma_max_kpa
    );
    // The progress names the distribution being simulated.
    let stages = progress.stages.lock().unwrap().clone();
    assert_eq!(stages[0], "simulate all-firm");
    assert_eq!(stages[1], "simulate all-soft");
    assert_eq!(stages[2], "simulate iteration 1 of at most 12");
}

#[test]
fn fixed_triangles_stay_and_cancellation_and_errors_stop_the_loop() {
    let worn = strip(20);
    let frames = frames(20);
    let mut fixed = vec![None; 20];
    fixed[10] = Some(0);
    fixed[0] = Some(2);
    let body = body();
    let stand_in = StandIn {
        calls: Mutex::new(Vec::new()),
        slide_per_soft_mm: 0.0,
    };
    let clock = || 0.0;
    let outcome = inverse_design_with(
        &input(&worn, &frames, &fixed, &body),
        &clock,
        &Recorder::default(),
        &|g, b, s, p| stand_in.simulate(g, b, s, p),
    )
    .unwrap();
    assert_eq!(outcome.levels[10], 0);
    assert_eq!(outcome.levels[0], 2);
    assert_eq!(outcome.report.fixed_triangles, 2);
    // all-soft softens every free triangle, not the fixed firm one.
    assert_eq!(stand_in.calls.lock().unwrap()[1].0, 19);

    let cancelling = Recorder {
        cancel_after: Some(2),
        ..Recorder::default()
    };
    let err = inverse_design_with(
        &input(&worn, &frames, &fixed, &body),
        &clock,
        &cancelling,
        &|g, b, s, p| stand_in.simulate(g, b, s, p),
    )
    .unwrap_err();
    assert!(matches!(err, ElasticError::Cancelled), "{err}");
    let err = inverse_design_with(
        &input(&worn, &frames, &fixed, &body),
        &clock,
        &Recorder::default(),
        &|_, _, _, _| Err(SimError::Cancelled),
    )
    .unwrap_err();
    assert!(matches!(err, ElasticError::Cancelled), "{err}");
    // A simulator error names the distribution and keeps the simulator's sentence and help.
    let err = inverse_design_with(
        &input(&worn, &frames, &fixed, &body),
        &clock,
        &Recorder::default(),
        &|_, _, _, _| Err(SimError::EmptyGarment),
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(
        text.starts_with("simulating the all-firm distribution: "),
        "{text}"
    );
    assert!(text.contains(&SimError::EmptyGarment.to_string()), "{text}");
    // A mismatch between frames and triangles is refused before any simulation.
    let err = inverse_design_with(
        &input(&worn, &frames[..3], &fixed, &body),
        &clock,
        &Recorder::default(),
        &|g, b, s, p| stand_in.simulate(g, b, s, p),
    )
    .unwrap_err();
    assert!(matches!(err, ElasticError::FrameCount { .. }), "{err}");
}
