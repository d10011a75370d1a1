//! `knitd bench`: benchmarks that print figures (not tests). Each case is a subcommand whose
//! implementation lives in `src/bench/`.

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
    Pipeline(crate::bench::pipeline::PipelineArgs),
    /// Stitch-size compensation and SJJ tiling (MST and BFS) with floats, ~800k stitches.
    Tiling(crate::bench::tiling::Args),
    /// Host response time (reqLine → cnfLine) over a pseudo-terminal against the mock machine.
    Serial(crate::bench::serial::Args),
    /// The geodesic field on 20k- and 280k-triangle garments (wall and CPU seconds, windows).
    Field(crate::bench::field::Args),
    /// One cloth-simulation cycle at the paper's leggings scale (~16k triangles, 72 poses) and
    /// at ~3k triangles: seconds, Newton iterations, linear solves.
    Simulate(crate::bench::simulate::Args),
}

pub fn run(args: Args) -> miette::Result<()> {
    match args.case {
        Case::Pipeline(a) => crate::bench::pipeline::run(a),
        Case::Tiling(a) => crate::bench::tiling::run(a),
        Case::Serial(a) => crate::bench::serial::run(a),
        Case::Field(a) => crate::bench::field::run(a),
        Case::Simulate(a) => crate::bench::simulate::run(a),
    }
}
