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

/// Runs the parsed command line.
pub fn run(cli: Cli) -> miette::Result<()> {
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
