//! `knitd bench simulate`: times one cloth-simulation cycle (paper Table 1, "Per 4D Sim.") at
//! the paper's leggings scale (about 16k triangles, 72 poses; ARCSim took 631 s on an 8-core
//! i7-9700) and at about 3k triangles, and prints seconds, Newton iterations and linear solves.
//!
//! The scene is a tube worn on a leg-sized body: a tapered cylinder (thigh 78 mm to knee
//! 47 mm in radius) whose thigh muscle bulges and whose surface moves along and around its axis
//! through the motion, with the garment fitted at the contact thickness in pose 0.

use std::time::Instant;

use nalgebra::Vector3;

use crate::body::BodyTrack;
use crate::material::{Membrane, PatternLibrary};
use crate::progress::NoProgress;
use crate::sim::{scenes, simulate, SimGarment, SimSettings};

/// Options of `knitd bench simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Approximate garment triangle counts to time, one cycle each (the paper's leggings have
    /// 16,247).
    #[arg(long, value_delimiter = ',', default_values_t = vec![3_000usize, 16_247])]
    pub triangles: Vec<usize>,
    /// Body poses of the motion (the paper's leggings: 72).
    #[arg(long, default_value_t = 72)]
    pub poses: usize,
    /// Length of the motion, seconds.
    #[arg(long, default_value_t = 2.4)]
    pub duration_s: f64,
    /// Implicit Euler steps per pose interval.
    #[arg(long, default_value_t = SimSettings::default().steps_per_pose)]
    pub steps_per_pose: u32,
    /// Negative ease of the garment: the body's girth over the garment's stress-free girth,
    /// minus one.
    #[arg(long, default_value_t = 0.03)]
    pub ease: f64,
}

/// CPU seconds this process has run (Linux `/proc/self/schedstat`); `None` elsewhere.
fn cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

const TOP_MM: f64 = 0.0;
const LENGTH_MM: f64 = 430.0;

/// The body radius at height z (mm) and motion fraction s ∈ [0, 1].
fn leg_radius(z: f64, s: f64) -> f64 {
    let u = ((TOP_MM - z) / LENGTH_MM).clamp(0.0, 1.0);
    let taper = 78.0 + (47.0 - 78.0) * u;
    // The thigh muscle bulges by up to 8 mm around a third of the way down.
    let bulge = 8.0 * s * (-((u - 0.35) / 0.15).powi(2)).exp();
    taper + bulge
}

/// The body through the motion: the bulge grows and the skin slides 15 mm down the thigh and
/// turns by 6° about it (smooth in time).
fn leg_body(poses: usize, duration_s: f64) -> BodyTrack {
    let times: Vec<f64> = (0..poses)
        .map(|k| duration_s * k as f64 / (poses.max(2) - 1) as f64)
        .collect();
    let total = duration_s.max(f64::MIN_POSITIVE);
    scenes::moving_body(times, |t| {
        let x = (t / total).clamp(0.0, 1.0);
        let s = x * x * (3.0 - 2.0 * x);
        let mut mesh =
            scenes::tube_with_radius(TOP_MM - LENGTH_MM - 120.0, LENGTH_MM + 240.0, 72, 90, |z| {
                leg_radius(z, s)
            });
        let (shift, turn) = (-15.0 * s, 6f64.to_radians() * s);
        for p in &mut mesh.positions {
            let (c, sn) = (turn.cos(), turn.sin());
            *p = Vector3::new(c * p.x - sn * p.y, sn * p.x + c * p.y, p.z + shift);
        }
        mesh
    })
}

/// A tube around the leg from 40 mm below the top to 40 mm above the bottom of the body's
/// tapered part, with about `triangles` triangles. Leggings are worn tight: the tube's
/// stress-free radius is the body's plus the contact thickness `offset`, divided by
/// 1 + `ease` (a negative ease), so it starts inside the contact surface and settling stretches
/// it onto the leg; a garment with no negative ease would carry no pressure, hence no friction,
/// and slide down the leg under gravity.
fn garment(triangles: usize, offset: f64, ease: f64, firm: Membrane) -> SimGarment {
    let (top, bottom) = (TOP_MM - 40.0, TOP_MM - LENGTH_MM + 40.0);
    let length = top - bottom;
    let mean_radius = (leg_radius((top + bottom) / 2.0, 0.0) + offset) / (1.0 + ease);
    // Near-equilateral cells: rows are √3/2 of a cell width apart.
    let cells = triangles as f64 / 2.0;
    let around = (cells * 0.866 * std::f64::consts::TAU * mean_radius / length)
        .sqrt()
        .round()
        .max(8.0) as usize;
    let along = (cells / around as f64).round().max(2.0) as usize;
    let mesh = scenes::tube_with_radius(bottom, length, around, along, |z| {
        (leg_radius(z, 0.0) + offset) / (1.0 + ease)
    });
    SimGarment {
        course_direction: scenes::directions_in_plane(&mesh, scenes::around_z),
        membrane: vec![firm; mesh.triangle_count()],
        rest: mesh,
    }
}

pub fn run(args: Args) -> miette::Result<()> {
    if !(0.0..=0.5).contains(&args.ease) {
        miette::bail!("--ease {} is outside 0 to 0.5", args.ease);
    }
    if !(2..=10_000).contains(&args.poses) {
        miette::bail!("--poses {} is outside 2 to 10000", args.poses);
    }
    if !(args.duration_s.is_finite() && args.duration_s > 0.0 && args.duration_s <= 3600.0) {
        miette::bail!("--duration-s {} is outside (0, 3600] s", args.duration_s);
    }
    if let Some(&n) = args
        .triangles
        .iter()
        .find(|&&n| !(8..=crate::sim::MAX_TRIANGLES).contains(&n))
    {
        miette::bail!(
            "--triangles {n} is outside 8 to {} (the simulator's limit)",
            crate::sim::MAX_TRIANGLES
        );
    }
    let firm = PatternLibrary::bundled()?.for_level(0)?.membrane;
    let settings = SimSettings {
        steps_per_pose: args.steps_per_pose,
        ..SimSettings::default()
    };
    let body = leg_body(args.poses, args.duration_s);
    println!(
        "knitd bench simulate: tube on a moving leg-sized body ({} body triangles), {} poses over {} s, {} steps per pose, firm pattern, {} % negative ease",
        body.triangles.len(),
        args.poses,
        args.duration_s,
        args.steps_per_pose,
        args.ease * 100.0
    );
    println!(
        "paper (ARCSim, 8-core i7-9700): leggings 16,247 triangles, 72 poses: 631.15 s per cycle"
    );
    for &n in &args.triangles {
        let g = garment(n, settings.contact_thickness_mm, args.ease, firm);
        let cpu0 = cpu_seconds();
        let start = Instant::now();
        let r = simulate(&g, &body, &settings, &NoProgress)?;
        let wall = start.elapsed().as_secs_f64();
        let cpu = cpu0.and_then(|c0| cpu_seconds().map(|c1| c1 - c0));
        let s = r.stats;
        println!(
            "{:>6} triangles {:>6} vertices: {:>8.2} s wall, {} CPU; {} steps (+{} settling), {} Newton iterations ({:.2} per step), {} linear solves; σ_max {:.2} kPa, σ_p99 {:.2} kPa, d_max {:.2} mm",
            g.rest.triangle_count(),
            g.rest.vertex_count(),
            wall,
            cpu.map_or("n/a".to_string(), |c| format!("{c:.2} s")),
            s.steps,
            s.settle_steps,
            s.newton_iterations,
            s.newton_iterations as f64 / (s.steps + s.settle_steps).max(1) as f64,
            s.linear_solves,
            r.sigma_max_kpa,
            r.sigma_p99_kpa,
            r.d_max_mm
        );
    }
    Ok(())
}
