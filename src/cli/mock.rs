//! `knitd mock`.

/// Options of `knitd mock`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> miette::Result<()> {
    Err(miette::miette!("`knitd mock` is not built yet"))
}
