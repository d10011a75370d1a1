//! `knitd bench serial`: host response time over a pseudo-terminal, measured on the device
//! side (the mock): from writing reqLine to reading the matching cnfLine — both pty hops and
//! the driver's whole turn-around, over a long synthetic job. Prints p50/p99/max.

use std::time::{Duration, Instant};

use miette::IntoDiagnostic;
use tokio::sync::{broadcast, mpsc};

use crate::machine::brother::board::BoardOptions;
use crate::machine::brother::session::{run_job, KnitJob, KnitOutcome, Timeouts};
use crate::machine::stream::NeedleStream;
use crate::mock::{FaultPlan, MockConfig, MockMachine};

/// Options of `knitd bench serial`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Passes in the synthetic job.
    #[arg(long, default_value_t = 1000)]
    pub passes: u32,
    /// Mock carriage speed, needles per second (high, so the host is the only wait).
    #[arg(long, default_value_t = 100_000.0)]
    pub speed: f64,
}

/// A job over the whole 200-needle bed with a different pattern on every pass.
fn synthetic_job(passes: u32) -> NeedleStream {
    crate::machine::synthetic::needle_stream(passes, [0, 199], Some, |n, p| {
        (u32::from(n) * 7 + p * 5) % 9 < 4
    })
}

fn percentile(sorted: &[Duration], q: f64) -> Duration {
    if sorted.is_empty() {
        return Duration::ZERO;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

pub fn run(args: Args) -> miette::Result<()> {
    let dir = tempfile::tempdir().into_diagnostic()?;
    let link = dir.path().join("kh868");
    let mock = MockMachine::start(MockConfig {
        machine_code: 1,
        speed: args.speed,
        faults: FaultPlan::none(),
        link: Some(link.clone()),
        boot: Duration::from_millis(50),
        ..MockConfig::default()
    })?;
    let job = KnitJob {
        job_id: "bench".into(),
        stream: synthetic_job(args.passes),
        cursor_path: dir.path().join("cursor.json"),
        auto_confirm: true,
        timeouts: Timeouts::default(),
        board: BoardOptions {
            boot: Duration::from_millis(80),
            ..BoardOptions::default()
        },
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .into_diagnostic()?;
    let started = Instant::now();
    let port = link.to_string_lossy().into_owned();
    let outcome = runtime.block_on(async move {
        let (_cmd_tx, cmd_rx) = mpsc::channel(1);
        let (ev_tx, _ev_rx) = broadcast::channel(16);
        run_job(&port, job, cmd_rx, ev_tx).await
    })?;
    let wall = started.elapsed();
    let status = mock.stop();
    if outcome != KnitOutcome::Finished {
        return Err(miette::miette!("the bench job did not finish: {outcome:?}"));
    }
    let mut times = status.response_times.clone();
    times.sort_unstable();
    println!(
        "bench serial: {} passes over a pty, mock carriage at {} needles/s",
        args.passes, args.speed
    );
    println!(
        "  host response (reqLine written → cnfLine read, device side), n = {}",
        times.len()
    );
    println!(
        "  p50 {:.3} ms   p99 {:.3} ms   max {:.3} ms",
        ms(percentile(&times, 0.50)),
        ms(percentile(&times, 0.99)),
        ms(percentile(&times, 1.0))
    );
    println!(
        "  wire time of one cnfLine at 115200 baud: {:.2} ms (30 bytes + framing)",
        32.0 * 10.0 / 115_200.0 * 1e3
    );
    println!(
        "  job wall time {:.2} s ({:.0} passes/s), cursor saved (fsync) after every pass",
        wall.as_secs_f64(),
        f64::from(args.passes) / wall.as_secs_f64()
    );
    Ok(())
}
