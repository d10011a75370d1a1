//! The real [`Planner`] and [`Knitter`] behind `knitd serve` and `knitd demo`.
//!
//! They adapt the design pipeline (`crate::pipeline::plan_to_dir`) and the Brother session
//! driver (`crate::machine::brother::session::run_job`, with `crate::mock::MockMachine` for
//! `port = "mock"`). Until those land in this build, each reports that it is missing, so a
//! design dropped into the inbox ends in `failed/` with that message instead of vanishing.
//!
//! The adapters, once the functions exist:
//!
//! ```ignore
//! // PipelinePlanner::plan
//! match crate::pipeline::plan_to_dir(design_dir, out_dir, progress) {
//!     Ok(summary) => Ok(PlanOutcome { outputs: summary.outputs, dat: summary.dat }),
//!     Err(e) => Err(PlanFailure::from_diagnostic(&e)),
//! }
//! // BrotherKnitter::knit
//! Box::pin(async move {
//!     let stream = /* parse request.plan_dir.join("needles.jsonl") */;
//!     let (port, _mock) = if request.machine.port == "mock" {
//!         let mock = crate::mock::MockMachine::start_pty(..)?; (mock.path(), Some(mock))
//!     } else { (request.machine.port.clone(), None) };
//!     let job = KnitJob { job_id: request.job_id, stream, cursor_path: request.cursor_path,
//!                         auto_confirm: request.auto_confirm, timeouts: Timeouts::default() };
//!     match run_job(&port, job, commands, events).await {
//!         Ok(KnitOutcome::Finished) => Ok(KnitResult::Finished),
//!         Ok(KnitOutcome::Cancelled { pass }) => Ok(KnitResult::Cancelled { pass }),
//!         Ok(KnitOutcome::Stopped { pass, reason }) => Ok(KnitResult::Stopped { pass, reason }),
//!         Err(e) => Err(e.to_string()),
//!     }
//! })
//! ```

use std::path::Path;
use std::sync::Arc;

use futures::future::BoxFuture;
use tokio::sync::{broadcast, mpsc};

use crate::machine::control::{KnitEvent, OperatorCommand};
use crate::progress::Progress;

use super::knitting::{KnitRequest, KnitResult, Knitter};
use super::planning::{PlanFailure, PlanOutcome, Planner};
use super::service::Backends;

/// The backends of this build.
pub fn builtin() -> Backends {
    Backends {
        planner: Arc::new(PipelinePlanner),
        knitter: Arc::new(BrotherKnitter),
    }
}

/// Plans with the design pipeline.
#[derive(Debug, Default, Clone, Copy)]
pub struct PipelinePlanner;

impl Planner for PipelinePlanner {
    fn plan(
        &self,
        design_dir: &Path,
        _out_dir: &Path,
        _progress: &dyn Progress,
    ) -> Result<PlanOutcome, PlanFailure> {
        Err(PlanFailure {
            message: format!(
                "this knitd build has no design pipeline yet, so {} cannot be planned",
                design_dir.display()
            ),
            help: Some(
                "build knitd from a branch where crate::pipeline::plan_to_dir is merged".into(),
            ),
        })
    }
}

/// Knits on Brother machines over AYAB (or on the mock machine).
#[derive(Debug, Default, Clone, Copy)]
pub struct BrotherKnitter;

impl Knitter for BrotherKnitter {
    fn knit(
        &self,
        request: KnitRequest,
        _commands: mpsc::Receiver<OperatorCommand>,
        _events: broadcast::Sender<KnitEvent>,
    ) -> BoxFuture<'static, Result<KnitResult, String>> {
        Box::pin(async move {
            Err(format!(
                "this knitd build has no Brother driver yet, so job {} cannot be knitted on {} \
                 (build from a branch where machine::brother::session::run_job is merged)",
                request.job_id, request.machine.port
            ))
        })
    }
}
