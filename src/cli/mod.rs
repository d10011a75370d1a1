//! The command-line interface. Each subcommand lives in its own module with its own `Args` and a
//! `run` function; `main.rs` only parses and dispatches.

use clap::{Parser, Subcommand};

pub mod bench;
pub mod ctl;
pub mod demo;
pub mod knit;
pub mod mock;
pub mod plan;
pub mod serve;
pub mod shape;
pub mod signals;

/// knitd — computational knitting: design pipeline, Brother KH868 driver, Shima DAT output.
#[derive(Debug, Parser)]
#[command(name = "knitd", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the design pipeline on a design bundle and write a plan folder.
    Plan(plan::Args),
    /// Export a procedural garment shape as an OBJ file.
    Shape(shape::Args),
    /// Knit a planned job on a Brother machine (serial) or in operator-assisted mode.
    Knit(knit::Args),
    /// Run the mock machine on a pseudo-terminal.
    Mock(mock::Args),
    /// Run the knitd service (inbox, job queue, control API).
    Serve(serve::Args),
    /// Talk to a running knitd service.
    Ctl(ctl::Args),
    /// Run everything end to end on the bundled default design with the mock machine.
    Demo(demo::Args),
    /// Benchmarks that print figures.
    Bench(bench::Args),
    /// Plan one design as a child of `knitd serve` (internal: the service runs it).
    #[command(name = "plan-worker", hide = true)]
    PlanWorker(crate::daemon::worker::WorkerArgs),
}

/// A number of seconds on the command line: finite, not negative, at most a year (so that it
/// always fits a `Duration`; "inf" is refused with a message instead of a panic).
pub fn parse_seconds(text: &str) -> Result<f64, String> {
    let max = crate::daemon::config::MAX_CONFIG_SECONDS;
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (0.0..=max).contains(&v) => Ok(v),
        Ok(_) => Err(format!(
            "must be a number of seconds from 0 to {max} (a year)"
        )),
        Err(e) => Err(format!("not a number of seconds: {e}")),
    }
}

/// How log lines are written (to stderr, so stdout stays clean for `--json` output and paths).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogStyle {
    Text,
    Json,
}

/// Installs the process-wide logger once; `RUST_LOG` sets the verbosity (default: info).
/// `knitd serve` calls it after reading its config, every other command before it starts.
pub fn init_logging(style: LogStyle) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| LogWriter);
    // A second call (tests driving several commands in one process) keeps the first logger.
    let _ = match style {
        LogStyle::Text => builder.try_init(),
        LogStyle::Json => builder.json().try_init(),
    };
}

/// The progress bar on the terminal, if one is showing: log lines are printed above it instead
/// of through it.
static PROGRESS_BAR: std::sync::Mutex<Option<indicatif::ProgressBar>> = std::sync::Mutex::new(None);

/// Shows `bar` as the terminal's progress bar (`None` when it is gone).
pub fn set_progress_bar(bar: Option<indicatif::ProgressBar>) {
    *PROGRESS_BAR.lock().unwrap_or_else(|p| p.into_inner()) = bar;
}

/// stderr for log lines: each line is written with the progress bar, if any, lifted out of the
/// way (indicatif's `suspend`) and drawn again below it.
struct LogWriter;

impl std::io::Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let bar = PROGRESS_BAR
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        match bar {
            Some(bar) => bar.suspend(|| std::io::stderr().write_all(buf))?,
            None => std::io::stderr().write_all(buf)?,
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> miette::Result<()> {
    if !matches!(cli.command, Command::Serve(_)) {
        init_logging(LogStyle::Text);
    }
    match cli.command {
        Command::Plan(args) => plan::run(args),
        Command::Shape(args) => shape::run(args),
        Command::Knit(args) => knit::run(args),
        Command::Mock(args) => mock::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Ctl(args) => ctl::run(args),
        Command::Demo(args) => demo::run(args),
        Command::Bench(args) => bench::run(args),
        Command::PlanWorker(args) => std::process::exit(crate::daemon::worker::run_worker(&args)),
    }
}
