//! `knitd bench`: benchmarks that print figures (they are not tests, and tests never time
//! anything). Each case builds its own inputs, runs the library code it measures and prints
//! wall-clock and CPU seconds (the machine may be shared; CPU time does not depend on the
//! neighbours).
//!
//! Benchmarks sit at the edge of the crate, beside the CLI: they may use every module, read the
//! clock and write files, which the pipeline modules they measure never do.

pub mod field;
pub mod gdist;
pub mod pipeline;
pub mod serial;
pub mod simulate;
pub mod tiling;
