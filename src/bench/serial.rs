//! `knitd bench serial`: host response time over a pseudo-terminal, measured on the device
//! side (the mock): from writing reqLine to reading the matching cnfLine — both pty hops and
//! the driver's whole turn-around, over a long synthetic job. Prints p50/p99/p99.9/max for a
//! quiet run and for a busy one, next to each other: in the busy run the bench itself starts
//! one busy-looping process per core (`sh -c 'while :; do :; done'`) for the whole job.
//!
//! The driver's runtime threads and the mock's thread ask for real-time scheduling
//! (SCHED_FIFO through `chrt`, which needs root or CAP_SYS_NICE); whether they got it is printed.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use miette::IntoDiagnostic;
use tokio::sync::{broadcast, mpsc};

use crate::machine::brother::board::BoardOptions;
use crate::machine::brother::realtime;
use crate::machine::brother::session::{run_job, KnitJob, KnitOutcome, Timeouts};
use crate::machine::stream::NeedleStream;
use crate::mock::{FaultPlan, MockConfig, MockMachine};

/// Options of `knitd bench serial`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Passes in the synthetic job (each run).
    #[arg(long, default_value_t = 1000)]
    pub passes: u32,
    /// Mock carriage speed, needles per second (high, so the host is the only wait).
    #[arg(long, default_value_t = 100_000.0)]
    pub speed: f64,
    /// Busy-loop processes for the busy run (default: one per core).
    #[arg(long)]
    pub burners: Option<usize>,
    /// Do not ask for real-time scheduling (to measure the difference).
    #[arg(long)]
    pub no_realtime: bool,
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

/// One cnfLine on the wire at 115200 baud, 10 bits a byte: 30 payload bytes + 2 frame ends.
const CNF_LINE_WIRE: Duration = Duration::from_micros(2778);

struct Measured {
    times: Vec<Duration>,
    wall: Duration,
    realtime: String,
}

/// Busy-loop processes, killed when dropped.
struct Burners(Vec<Child>);

impl Burners {
    fn start(n: usize) -> miette::Result<Burners> {
        let mut kids = Vec::new();
        for _ in 0..n {
            let child = Command::new("sh")
                .args(["-c", "while :; do :; done"])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .into_diagnostic()?;
            kids.push(child);
        }
        Ok(Burners(kids))
    }
}

impl Drop for Burners {
    fn drop(&mut self) {
        for k in &mut self.0 {
            let _ = k.kill();
            let _ = k.wait();
        }
    }
}

fn one_run(args: &Args) -> miette::Result<Measured> {
    let dir = tempfile::tempdir().into_diagnostic()?;
    let link = dir.path().join("kh868");
    let mock = MockMachine::start(MockConfig {
        machine_code: 1,
        speed: args.speed,
        faults: FaultPlan::none(),
        link: Some(link.clone()),
        boot: Duration::from_millis(50),
        realtime: !args.no_realtime,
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
    let want_rt = !args.no_realtime;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .on_thread_start(move || {
            if want_rt {
                let _ = realtime::raise_current_thread();
            }
        })
        .build()
        .into_diagnostic()?;
    let realtime = if want_rt {
        match runtime
            .block_on(async { tokio::task::spawn(async { realtime::is_realtime() }).await })
        {
            Ok(true) => "SCHED_FIFO".to_string(),
            _ => "normal (real-time scheduling refused: not root / no CAP_SYS_NICE?)".to_string(),
        }
    } else {
        "normal (--no-realtime)".to_string()
    };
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
    Ok(Measured {
        times,
        wall,
        realtime,
    })
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".to_string())
}

fn print_run(name: &str, m: &Measured, passes: u32) {
    let t = &m.times;
    let max = percentile(t, 1.0);
    println!(
        "  {name:<5} n = {:>5}  p50 {:.3} ms  p99 {:.3} ms  p99.9 {:.3} ms  max {:.3} ms  {}  ({:.0} passes/s; serial threads: {})",
        t.len(),
        ms(percentile(t, 0.50)),
        ms(percentile(t, 0.99)),
        ms(percentile(t, 0.999)),
        ms(max),
        if max < CNF_LINE_WIRE {
            "max < one cnfLine"
        } else {
            "max OVER one cnfLine"
        },
        f64::from(passes) / m.wall.as_secs_f64(),
        m.realtime
    );
}

pub fn run(args: Args) -> miette::Result<()> {
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    let burners = args.burners.unwrap_or(cores);
    println!(
        "bench serial: {} passes over a pty per run, mock carriage at {} needles/s, {} cores",
        args.passes, args.speed, cores
    );
    println!("  host response = reqLine written → matching cnfLine read, on the device side");
    println!(
        "  wire time of one cnfLine at 115200 baud: {:.2} ms (30 bytes + framing)",
        ms(CNF_LINE_WIRE)
    );
    println!("  load average before: {}", load_average());
    let quiet = one_run(&args)?;
    print_run("quiet", &quiet, args.passes);
    let busy = {
        let _burn = Burners::start(burners)?;
        // Let the burners get going.
        std::thread::sleep(Duration::from_millis(300));
        let load = load_average();
        let m = one_run(&args)?;
        println!(
            "  busy run: {burners} busy-loop processes started by the bench; load average {load}"
        );
        m
    };
    print_run("busy", &busy, args.passes);
    println!("  load average after: {}", load_average());
    Ok(())
}
