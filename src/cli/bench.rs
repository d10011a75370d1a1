//! `knitd bench`.

/// Options of `knitd bench`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> miette::Result<()> {
    Err(miette::miette!("`knitd bench` is not built yet"))
}
