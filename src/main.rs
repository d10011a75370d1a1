//! The `knitd` binary: a thin layer over the library (`knitd::cli`).

use clap::Parser;

fn main() -> miette::Result<()> {
    knitd::cli::run(knitd::cli::Cli::parse())
}
