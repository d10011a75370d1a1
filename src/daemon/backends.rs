//! The real [`Planner`] and [`Knitter`] behind `knitd serve` and `knitd demo`: the design
//! pipeline (`crate::pipeline::plan_to_dir`) and the Brother session driver
//! (`crate::machine::brother::session::run_job`), with the built-in mock machine
//! (`crate::mock::MockMachine` on a pseudo-terminal) for machines configured as `port = "mock"`,
//! and the operator-assisted mode (`crate::machine::brother::run_assist`) for `port = "assist"`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use futures::future::BoxFuture;
use tokio::sync::{broadcast, mpsc};

use crate::machine::brother::board::BoardOptions;
use crate::machine::brother::session::{run_job, KnitJob, KnitOutcome, Timeouts};
use crate::machine::brother::stream_file::read_needle_stream;
use crate::machine::brother::{run_assist, DriverError};
use crate::machine::control::{KnitEvent, LinkState, OperatorCommand};
use crate::machine::profile::MachineKind;
use crate::mock::{MockConfig, MockMachine};
use crate::pipeline::PlanConfig;
use crate::progress::Progress;

use super::config::{Config, PlanningConfig};
use super::error::DaemonError;
use super::knitting::{KnitRequest, KnitResult, Knitter};
use super::planning::{PlanFailure, PlanOutcome, Planner};
use super::service::Backends;
use super::worker::{ChildPlanner, PlanLimits};

/// The `port` value that selects the built-in mock machine.
pub const MOCK_PORT: &str = "mock";

/// The `port` value of a machine knitted by hand without the interface board (assist mode:
/// the operator sets the needles as each pass's instructions say and sends `step`).
pub const ASSIST_PORT: &str = "assist";

/// How long the mock machine may take to bring its carriage across a turn mark before the
/// session stops (the job becomes interrupted and can be resumed).
pub const MOCK_CARRIAGE_TIMEOUT: Duration = Duration::from_secs(10);
/// Boot time of the built-in mock after its DTR reset.
const MOCK_BOOT: Duration = Duration::from_millis(100);

/// The backends of this build: planning in `knitd plan-worker` children of this executable
/// with the configured limits and site configuration, knitting on Brother machines.
pub fn builtin(config: &Config) -> Result<Backends, DaemonError> {
    check_site_config(config)?;
    let exe =
        std::env::current_exe().map_err(|e| DaemonError::io("find", "the knitd executable", e))?;
    Ok(Backends {
        planner: Arc::new(child_planner(exe, &config.planning)),
        knitter: Arc::new(BrotherKnitter),
    })
}

/// Reads the site's pattern library and machine catalogue once at start, so that a broken file
/// stops the service with its reason instead of failing every design, and checks that every
/// `[[machine]] profile` is a Brother profile of that catalogue (one truth for a machine's
/// identity: the plan's stream names the profile, the session refuses another one).
pub fn check_site_config(config: &Config) -> Result<PlanConfig, DaemonError> {
    let site = PlanConfig::load(
        config.planning.patterns.as_deref(),
        config.planning.machines.as_deref(),
    )
    .map_err(|e| DaemonError::ConfigInvalid {
        path: PathBuf::from("[planning] patterns/machines"),
        message: e.to_string(),
    })?;
    for machine in &config.machines {
        let bad = |problem: String| DaemonError::BadMachineProfile {
            machine: machine.name.clone(),
            profile: machine.profile.clone(),
            problem,
        };
        let entry = site
            .machines
            .entry(&machine.profile)
            .map_err(|_| bad("which is not in the machine catalogue".to_string()))?;
        if entry.profile.kind != MachineKind::BrotherSingleBed {
            return Err(bad(
                "a V-bed: the service drives Brother single-bed machines (V-beds get DAT files on the share)"
                    .to_string(),
            ));
        }
    }
    Ok(site)
}

/// The child-process planner for a `[planning]` section, running `exe` (the knitd binary).
pub fn child_planner(exe: PathBuf, planning: &PlanningConfig) -> ChildPlanner {
    ChildPlanner {
        exe,
        patterns: planning.patterns.clone(),
        machines: planning.machines.clone(),
        limits: PlanLimits {
            memory_bytes: planning.memory_limit_mb.saturating_mul(1 << 20),
            time: Duration::from_secs_f64(planning.time_limit_seconds),
        },
    }
}

/// Plans in this process with the design pipeline and the bundled pattern library and machine
/// profiles (tests and tools; the service plans in child processes, [`ChildPlanner`]).
#[derive(Debug, Default, Clone, Copy)]
pub struct PipelinePlanner;

impl Planner for PipelinePlanner {
    fn plan(
        &self,
        design_dir: &Path,
        out_dir: &Path,
        progress: &dyn Progress,
    ) -> Result<PlanOutcome, PlanFailure> {
        match crate::pipeline::plan_to_dir(design_dir, out_dir, progress) {
            Ok(summary) => Ok(PlanOutcome {
                outputs: summary.outputs,
                dat: summary.dat,
            }),
            // The inverse design stopped between two simulation steps (Progress::cancelled).
            Err(e) if e.is_cancelled() => Err(PlanFailure::cancelled()),
            Err(e) => Err(PlanFailure::from_diagnostic(&e)),
        }
    }
}

/// Knits needle streams on Brother machines over AYAB, or on the mock machine.
#[derive(Debug, Default, Clone, Copy)]
pub struct BrotherKnitter;

impl Knitter for BrotherKnitter {
    fn knit(
        &self,
        request: KnitRequest,
        commands: mpsc::Receiver<OperatorCommand>,
        events: broadcast::Sender<KnitEvent>,
    ) -> BoxFuture<'static, Result<KnitResult, String>> {
        Box::pin(async move {
            let needles = request.plan_dir.join("needles.jsonl");
            if !needles.is_file() {
                return Err(format!(
                    "the plan has no needle stream ({} is missing): the design does not target a Brother machine",
                    needles.display()
                ));
            }
            let stream = read_needle_stream(&needles).map_err(|e| e.to_string())?;
            if !stream
                .header
                .machine
                .eq_ignore_ascii_case(&request.machine.profile)
            {
                return Err(DaemonError::PlannedForOther {
                    job: request.job_id.clone(),
                    planned: stream.header.machine.clone(),
                    machine: request.machine.name.clone(),
                    profile: request.machine.profile.clone(),
                }
                .to_string());
            }
            if request.machine.port == ASSIST_PORT {
                let _ = events.send(KnitEvent::Link {
                    state: LinkState::WaitingForOperator,
                    detail: "assist mode: set the needles as shown, knit the pass, then step"
                        .to_string(),
                });
                let job = KnitJob {
                    job_id: request.job_id,
                    stream,
                    cursor_path: request.cursor_path,
                    auto_confirm: request.auto_confirm,
                    timeouts: Timeouts::default(),
                    // No board: nothing to reset.
                    board: BoardOptions::default(),
                };
                return outcome(run_assist(job, commands, events).await);
            }
            // The mock lives exactly as long as the session: dropping it closes the pty.
            let mock = if request.machine.port == MOCK_PORT {
                let config = MockConfig {
                    speed: request.machine.mock_speed,
                    boot: MOCK_BOOT,
                    ..MockConfig::default()
                };
                Some(MockMachine::start(config).map_err(|e| e.to_string())?)
            } else {
                None
            };
            let port = match &mock {
                Some(m) => m.port().to_string_lossy().into_owned(),
                None => request.machine.port.clone(),
            };
            let mut timeouts = Timeouts::default();
            let mut board = request.machine.board();
            if mock.is_some() {
                // The mock moves its own carriage within milliseconds; a person at a real
                // machine may take as long as they need.
                timeouts.carriage = Some(MOCK_CARRIAGE_TIMEOUT);
                // The built-in mock boots quickly after its DTR reset.
                board.boot = MOCK_BOOT + Duration::from_millis(50);
            }
            let job = KnitJob {
                job_id: request.job_id,
                stream,
                cursor_path: request.cursor_path,
                auto_confirm: request.auto_confirm,
                timeouts,
                board,
            };
            let result = run_job(&port, job, commands, events).await;
            drop(mock);
            outcome(result)
        })
    }
}

fn outcome(result: Result<KnitOutcome, DriverError>) -> Result<KnitResult, String> {
    match result {
        Ok(KnitOutcome::Finished) => Ok(KnitResult::Finished),
        Ok(KnitOutcome::Cancelled { pass }) => Ok(KnitResult::Cancelled { pass }),
        Ok(KnitOutcome::Stopped { pass, reason }) => Ok(KnitResult::Stopped { pass, reason }),
        Err(e) => Err(e.to_string()),
    }
}
