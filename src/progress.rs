//! Progress reporting for long pipeline stages.
//!
//! The pipeline core does no IO, so it reports progress through this trait; the binary shows a
//! terminal progress bar, the daemon writes the stage into its job store.

/// Receives progress from a running pipeline. Implementations must be cheap: stages call
/// [`Progress::advance`] often.
pub trait Progress: Sync {
    /// A new stage begins (`name` is a short, stable identifier such as `"field"`).
    fn stage(&self, name: &str, total: u64);
    /// `done` of the current stage's `total` units are finished.
    fn advance(&self, done: u64);
    /// The current stage has finished after `seconds`.
    fn finish_stage(&self, name: &str, seconds: f64) {
        let _ = (name, seconds);
    }
    /// Whether whoever started the work wants it stopped (a cancelled daemon job). Long stages
    /// (the cloth simulation) check it between steps and return their `Cancelled` error.
    fn cancelled(&self) -> bool {
        false
    }
}

/// A [`Progress`] that discards everything (tests, benchmarks).
#[derive(Debug, Default, Clone, Copy)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn stage(&self, _name: &str, _total: u64) {}
    fn advance(&self, _done: u64) {}
}
