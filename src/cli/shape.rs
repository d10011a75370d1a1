//! `knitd shape`.

/// Options of `knitd shape`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> miette::Result<()> {
    Err(miette::miette!("`knitd shape` is not built yet"))
}
