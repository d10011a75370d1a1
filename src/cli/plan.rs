//! `knitd plan`.

/// Options of `knitd plan`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> miette::Result<()> {
    Err(miette::miette!("`knitd plan` is not built yet"))
}
