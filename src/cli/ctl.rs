//! `knitd ctl`.

/// Options of `knitd ctl`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> miette::Result<()> {
    Err(miette::miette!("`knitd ctl` is not built yet"))
}
