//! `knitd mock`: run the mock machine on a pseudo-terminal until interrupted.

use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use miette::IntoDiagnostic;

use crate::machine::brother::protocol::MachineSpec;
use crate::mock::{Fault, FaultPlan, MockConfig, MockMachine};

/// Options of `knitd mock`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Also make a symlink to the pty here (kept pointing at it across unplug faults).
    #[arg(long)]
    pub link: Option<PathBuf>,
    /// Record every knitted pass here (JSONL: pass, direction, selected needles).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Record every frame with its timing here (JSONL), for replay tests.
    #[arg(long)]
    pub transcript: Option<PathBuf>,
    /// Carriage speed, needles per second.
    #[arg(long, default_value_t = 150.0)]
    pub speed: f64,
    /// Machine: a profile name (kh868, kh930, kh270, …) or an AYAB machine code (0, 1, 2).
    #[arg(long, default_value = "kh868")]
    pub machine: String,
    /// Inject a fault (repeatable): drop-frame@L, corrupt-crc@L, delay-req@L:MS, swallow-req@L,
    /// dup-req@L, out-of-sequence@L, unplug@L:MS, jam@L, slow-host@L:MS, impatient@L:MS (L = line
    /// from 0); slow-init@N:MS (N = the N-th accepted reqInit from 0).
    #[arg(long = "fault")]
    pub faults: Vec<Fault>,
    /// A position report every N encoder steps (1: every step, as the firmware does).
    #[arg(long, default_value_t = 1)]
    pub report_every: u32,
    /// Simulate a board that does not reset when DTR is pulsed (it needs a power cycle).
    #[arg(long)]
    pub no_dtr_reset: bool,
    /// Milliseconds the board takes to boot after a reset or power-up.
    #[arg(long, default_value_t = 1000)]
    pub boot_ms: u64,
    /// The operator moves on after waiting this many milliseconds at a turn for the beep of
    /// an accepted line (default: waits as long as it takes).
    #[arg(long)]
    pub patience_ms: Option<u64>,
    /// The AYAB API version the simulated firmware reports (6; another value shows how the
    /// driver refuses a board flashed with a firmware it does not speak).
    #[arg(long, default_value_t = crate::machine::brother::protocol::API_VERSION)]
    pub firmware_api: u8,
}

/// What the operator at the mock can type on its standard input.
const MOCK_HELP: &str =
    "mock commands: clear-jam (free a jammed carriage) · power-cycle [MS] (unplug the board, \
     plug it back in after MS, default 500)";

pub fn run(args: Args) -> miette::Result<()> {
    let machine_code = match args.machine.parse::<u8>() {
        Ok(code) => code,
        Err(_) => MachineSpec::from_machine_name(&args.machine)
            .map(|s| s.code)
            .ok_or_else(|| {
                miette::miette!(
                    help = format!(
                        "use {} or a code 0–2",
                        MachineSpec::machine_names().join(", ")
                    ),
                    "unknown machine `{}`",
                    args.machine
                )
            })?,
    };
    let mock = MockMachine::start(MockConfig {
        machine_code,
        speed: args.speed,
        faults: FaultPlan {
            faults: args.faults.clone(),
        },
        record: args.record.clone(),
        link: args.link.clone(),
        transcript: args.transcript.clone(),
        report_every: args.report_every.max(1),
        dtr_reset: !args.no_dtr_reset,
        boot: Duration::from_millis(args.boot_ms),
        patience: args.patience_ms.map(Duration::from_millis),
        api: args.firmware_api,
        realtime: false,
    })?;
    let mock = Arc::new(mock);
    let status = mock.status();
    // The pty path on stdout (one line) so scripts can read it; the rest goes to stderr.
    println!("{}", status.pty_path.display());
    std::io::stdout().flush().into_diagnostic()?;
    if let Some(link) = &args.link {
        eprintln!(
            "mock machine on {} (link {})",
            status.pty_path.display(),
            link.display()
        );
    } else {
        eprintln!("mock machine on {}", status.pty_path.display());
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .into_diagnostic()?;
    eprintln!("{MOCK_HELP}");
    let operator = mock.clone();
    // The operator's commands, one per line; the reader ends with standard input.
    std::thread::spawn(move || {
        for line in std::io::stdin().lock().lines() {
            let Ok(line) = line else { break };
            let mut words = line.split_whitespace();
            match (
                words.next(),
                words.next().and_then(|w| w.parse::<u64>().ok()),
            ) {
                (Some("clear-jam" | "unjam"), _) => operator.clear_jam(),
                (Some("power-cycle"), ms) => {
                    operator.power_cycle(Duration::from_millis(ms.unwrap_or(500)))
                }
                (None, _) => {}
                _ => eprintln!("{MOCK_HELP}"),
            }
        }
    });
    runtime.block_on(async {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .into_diagnostic()?;
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
        Ok::<(), miette::Report>(())
    })?;
    let status = match Arc::try_unwrap(mock) {
        Ok(m) => m.stop(),
        // The stdin reader still holds it: read the status; dropping stops the mock.
        Err(m) => m.status(),
    };
    eprintln!(
        "mock stopped: {} passes knitted, {} jobs finished, {} frames dropped for bad CRC",
        status.passes.len(),
        status.stats.jobs_finished,
        status.stats.dropped_bad_crc
    );
    if let Some(e) = status.error {
        return Err(miette::miette!("the mock failed: {e}"));
    }
    Ok(())
}
