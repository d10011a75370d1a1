//! `knitd serve`.

/// Options of `knitd serve`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> miette::Result<()> {
    Err(miette::miette!("`knitd serve` is not built yet"))
}
