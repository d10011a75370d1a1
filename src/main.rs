//! The `knitd` binary: a thin layer over the library (`knitd::cli`).

use clap::Parser;
use tracing_subscriber::EnvFilter;

fn main() -> miette::Result<()> {
    // RUST_LOG controls verbosity (default: info); logs go to stderr so stdout stays clean for
    // `--json` output and printed paths.
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    knitd::cli::run(knitd::cli::Cli::parse())
}
