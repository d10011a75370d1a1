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
        .with_writer(std::io::stderr);
    // A second call (tests driving several commands in one process) keeps the first logger.
    let _ = match style {
        LogStyle::Text => builder.try_init(),
        LogStyle::Json => builder.json().try_init(),
    };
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
    }
}
