//! `knitd bench`: benchmarks that print figures (not tests). Each case is a subcommand whose
//! implementation lives with the code it measures.

/// Options of `knitd bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub case: Case,
}

/// The benchmark cases.
#[derive(Debug, clap::Subcommand)]
pub enum Case {
    /// Field → wale curves → stitch mesh → knitting map on a hemisphere at the paper's scale.
    Pipeline(crate::stitch::bench::PipelineArgs),
    /// Stitch-size compensation and SJJ tiling (MST and BFS) with floats, ~800k stitches.
    Tiling(crate::tiling::bench::Args),
    /// Host response time (reqLine → cnfLine) over a pseudo-terminal against the mock machine.
    Serial(crate::machine::brother::bench::Args),
    /// The geodesic field on 20k- and 280k-triangle garments (wall and CPU seconds, windows).
    Field(crate::field::bench::Args),
}

pub fn run(args: Args) -> miette::Result<()> {
    match args.case {
        Case::Pipeline(a) => crate::stitch::bench::run(a),
        Case::Tiling(a) => crate::tiling::bench::run(a),
        Case::Serial(a) => crate::machine::brother::bench::run(a),
        Case::Field(a) => crate::field::bench::run(a),
    }
}
