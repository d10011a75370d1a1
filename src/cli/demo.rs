//! `knitd demo`.

/// Options of `knitd demo`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> miette::Result<()> {
    Err(miette::miette!("`knitd demo` is not built yet"))
}
