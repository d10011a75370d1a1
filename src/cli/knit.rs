//! `knitd knit`.

/// Options of `knitd knit`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> miette::Result<()> {
    Err(miette::miette!("`knitd knit` is not built yet"))
}
