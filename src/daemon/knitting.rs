//! Knitting sessions: one job at a time per machine, operator commands routed to it, its events
//! recorded (cursor, pause state, link state) and re-broadcast to API clients.
//!
//! The machine driver is reached through [`Knitter`]; the real one wraps
//! `crate::machine::brother::session::run_job`. A session's port is held only while a job runs:
//! dropping the session (SIGTERM, cancel) releases it.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use futures::future::BoxFuture;
use serde::{Deserialize, Serialize};
use tokio::sync::{broadcast, mpsc};
use tokio::task::JoinHandle;

use crate::machine::brother::Cursor;
use crate::machine::control::{KnitEvent, LinkState, OperatorCommand};

use super::backends::ASSIST_PORT;
use super::config::MachineConfig;
use super::error::DaemonError;
use super::store::{JobState, Store};

/// What the driver needs to knit one planned job.
#[derive(Debug, Clone, PartialEq)]
pub struct KnitRequest {
    pub job_id: String,
    pub machine: MachineConfig,
    /// The job's plan folder (holds `needles.jsonl`).
    pub plan_dir: PathBuf,
    /// Where the driver saves the last confirmed course after every course.
    pub cursor_path: PathBuf,
    /// Resume at the saved cursor without asking the operator.
    pub auto_confirm: bool,
}

/// How a knitting session ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KnitResult {
    Finished,
    Cancelled {
        pass: u32,
    },
    /// Stopped before the end (disconnect, jam); resumable at the saved cursor.
    Stopped {
        pass: u32,
        reason: String,
    },
}

/// Runs a knitting session to its end. `commands` carries operator commands, `events` reports
/// progress. Errors are driver failures in words (the job becomes interrupted, resumable).
pub trait Knitter: Send + Sync + 'static {
    fn knit(
        &self,
        request: KnitRequest,
        commands: mpsc::Receiver<OperatorCommand>,
        events: broadcast::Sender<KnitEvent>,
    ) -> BoxFuture<'static, Result<KnitResult, String>>;
}

/// What API clients see on the event stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum DaemonEvent {
    /// A job changed state.
    Job { job_id: String, state: JobState },
    /// A machine reported something about the job it knits.
    Knit {
        job_id: String,
        machine: String,
        event: KnitEvent,
    },
    /// Planning progress of a job: the stage it is in (e.g. "simulate iteration 2 of at most
    /// 12" of the inverse design) and how far (e.g. poses simulated of the motion's). Sent when
    /// a stage starts and then at most four times a second.
    Progress {
        job_id: String,
        stage: String,
        done: u64,
        total: u64,
    },
    /// A DAT file reached the share (or failed to, and waits in the spool).
    Delivery {
        job_id: String,
        file_name: String,
        delivered: bool,
        error: Option<String>,
    },
}

/// A machine as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MachineView {
    pub name: String,
    pub profile: String,
    pub port: String,
    pub link: LinkState,
    pub detail: String,
    /// The job on the machine now.
    pub job: Option<String>,
    /// Knitted by hand, course by course (`port = "assist"`): the operator sends `step`.
    #[serde(default)]
    pub assist: bool,
    /// Where the running job stands: the pass on the machine now, or knitted next.
    #[serde(default)]
    pub position: Option<KnitPosition>,
    /// The session waits for the operator to confirm resuming here (after a restart, a
    /// reconnect or a spoiled pass): `confirm_resume`, or `back`/`jump` to move first.
    #[serde(default)]
    pub confirmation: Option<KnitPosition>,
    /// The link to the machine was lost while knitting and is being re-established: the
    /// driver's words. `None` while the link is up or no job runs.
    #[serde(default)]
    pub lost: Option<String>,
}

/// A place in a knitting job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct KnitPosition {
    pub pass: u32,
    /// Its knitting-map course, when known (`None` for cast-on, carriage-move and bind-off
    /// passes, and where the event did not say).
    pub course: Option<u32>,
}

struct Slot {
    config: MachineConfig,
    link: LinkState,
    detail: String,
    job: Option<String>,
    commands: Option<mpsc::Sender<OperatorCommand>>,
    /// The operator already confirmed resuming: answer the session's first confirmation
    /// request with `confirm_resume` (a command sent before the session asks is not kept).
    confirm_once: bool,
    task: Option<JoinHandle<()>>,
    watch: SessionWatch,
}

/// What the hub follows of a running session from its events, for the console.
#[derive(Debug, Clone, Default, PartialEq)]
struct SessionWatch {
    position: Option<KnitPosition>,
    /// After a move while a line was out: that pass's `pass_done` does not advance.
    moved_after: Option<u32>,
    confirmation: Option<KnitPosition>,
    lost: Option<String>,
    ended: bool,
}

impl SessionWatch {
    /// A session starting at `position` (from the saved cursor).
    fn starting(position: KnitPosition) -> SessionWatch {
        SessionWatch {
            position: Some(position),
            ..SessionWatch::default()
        }
    }

    fn at(&mut self, pass: u32, course: Option<u32>) {
        self.position = Some(KnitPosition { pass, course });
    }

    fn follow(&mut self, event: &KnitEvent) {
        match *event {
            KnitEvent::PassDone { pass, .. } => {
                if self.moved_after.take() != Some(pass) {
                    self.at(pass + 1, None);
                }
                self.confirmation = None;
            }
            KnitEvent::Moved {
                pass,
                course,
                on_machine,
            } => {
                self.at(pass, course);
                self.moved_after = on_machine;
            }
            KnitEvent::NeedsConfirmation { pass, course } => {
                self.at(pass, course);
                self.moved_after = None;
                self.confirmation = Some(KnitPosition { pass, course });
            }
            // A question (late pass, final blank pass, power cycle) is about this pass; the
            // text reaches the console as the link detail that comes with it.
            KnitEvent::Question { pass, course, .. } => {
                self.at(pass, course);
                self.moved_after = None;
            }
            KnitEvent::Instruction { pass, course, .. } => {
                self.at(pass, course);
                self.moved_after = None;
                self.confirmation = None;
            }
            KnitEvent::Paused { pass } | KnitEvent::Resumed { pass } => {
                // While a moved-to pass waits behind the line out, the driver reports the
                // line out; the place to show is still the target.
                if self.moved_after.is_none() {
                    let course = self
                        .position
                        .filter(|p| p.pass == pass)
                        .and_then(|p| p.course);
                    self.at(pass, course);
                }
            }
            KnitEvent::Link { state, ref detail } => match state {
                LinkState::Disconnected if !self.ended => {
                    self.lost = Some(detail.clone());
                    self.confirmation = None;
                }
                LinkState::WaitingForCarriage
                | LinkState::Knitting
                | LinkState::Paused
                | LinkState::WaitingForOperator => self.lost = None,
                LinkState::Disconnected | LinkState::Connecting => {}
            },
            KnitEvent::Finished | KnitEvent::Cancelled { .. } | KnitEvent::Failed { .. } => {
                self.ended = true;
                self.lost = None;
                self.confirmation = None;
            }
        }
    }
}

/// The machines and their running sessions.
pub struct MachineHub {
    slots: Mutex<HashMap<String, Slot>>,
    order: Vec<String>,
    store: Arc<Store>,
    knitter: Arc<dyn Knitter>,
    events: broadcast::Sender<DaemonEvent>,
    jobs_dir: PathBuf,
}

impl MachineHub {
    pub fn new(
        machines: &[MachineConfig],
        store: Arc<Store>,
        knitter: Arc<dyn Knitter>,
        events: broadcast::Sender<DaemonEvent>,
        jobs_dir: PathBuf,
    ) -> Arc<MachineHub> {
        let slots = machines
            .iter()
            .map(|m| {
                (
                    m.name.clone(),
                    Slot {
                        config: m.clone(),
                        link: LinkState::Disconnected,
                        detail: String::new(),
                        job: None,
                        commands: None,
                        confirm_once: false,
                        task: None,
                        watch: SessionWatch::default(),
                    },
                )
            })
            .collect();
        Arc::new(MachineHub {
            slots: Mutex::new(slots),
            order: machines.iter().map(|m| m.name.clone()).collect(),
            store,
            knitter,
            events,
            jobs_dir,
        })
    }

    fn slots(&self) -> std::sync::MutexGuard<'_, HashMap<String, Slot>> {
        // Slot updates are single assignments; a poisoned lock holds consistent data.
        self.slots.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Every machine, in config order.
    pub fn machines(&self) -> Vec<MachineView> {
        let slots = self.slots();
        self.order
            .iter()
            .filter_map(|name| slots.get(name))
            .map(|s| MachineView {
                name: s.config.name.clone(),
                profile: s.config.profile.clone(),
                port: s.config.port.clone(),
                link: s.link,
                detail: s.detail.clone(),
                job: s.job.clone(),
                assist: s.config.port == ASSIST_PORT,
                position: s.job.as_ref().and(s.watch.position),
                confirmation: s.job.as_ref().and(s.watch.confirmation),
                lost: s.job.as_ref().and(s.watch.lost.clone()),
            })
            .collect()
    }

    fn publish(&self, event: DaemonEvent) {
        // No subscribers is normal (no API client watching).
        let _ = self.events.send(event);
    }

    /// Starts knitting `job_id` on `machine`. Must be called on the tokio runtime.
    pub fn start(
        self: &Arc<Self>,
        job_id: &str,
        machine: &str,
        auto_confirm: bool,
    ) -> Result<(), DaemonError> {
        self.start_session(job_id, machine, auto_confirm, false)
    }

    fn start_session(
        self: &Arc<Self>,
        job_id: &str,
        machine: &str,
        auto_confirm: bool,
        confirm_once: bool,
    ) -> Result<(), DaemonError> {
        let job = self.store.job(job_id)?;
        if !job.state.can_knit() {
            return Err(DaemonError::WrongState {
                id: job.id,
                state: job.state.to_string(),
                action: "knitting",
                expected: "planned, interrupted, cancelled or done",
            });
        }
        let planned = planned_machine(&job.out_dir);
        let mut slots = self.slots();
        let slot = slots
            .get_mut(machine)
            .ok_or_else(|| DaemonError::NoSuchMachine {
                name: machine.to_string(),
            })?;
        if let Some(planned) = planned {
            if !planned.eq_ignore_ascii_case(&slot.config.profile) {
                return Err(DaemonError::PlannedForOther {
                    job: job_id.to_string(),
                    planned,
                    machine: machine.to_string(),
                    profile: slot.config.profile.clone(),
                });
            }
        }
        if let Some(other) = &slot.job {
            return Err(DaemonError::MachineBusy {
                name: machine.to_string(),
                job: other.clone(),
            });
        }
        if let Some(other) = slots.values().find(|s| s.job.as_deref() == Some(job_id)) {
            return Err(DaemonError::MachineBusy {
                name: other.config.name.clone(),
                job: job_id.to_string(),
            });
        }
        let slot = slots
            .get_mut(machine)
            .ok_or_else(|| DaemonError::NoSuchMachine {
                name: machine.to_string(),
            })?;
        let cursor_path = self.jobs_dir.join(job_id).join("cursor.json");
        if job.state == JobState::Done {
            // Knitting a finished job again is a new piece: from the first pass.
            match std::fs::remove_file(&cursor_path) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(DaemonError::io("remove", &cursor_path, e)),
            }
        }
        let start = match Cursor::load(&cursor_path) {
            Ok(Some(c)) => KnitPosition {
                pass: c.pass,
                course: c.course,
            },
            // A damaged cursor is the driver's to report; the console starts at the top.
            Ok(None) | Err(_) => KnitPosition {
                pass: 0,
                course: None,
            },
        };
        self.store.set_knitting(job_id, machine)?;
        let request = KnitRequest {
            job_id: job_id.to_string(),
            machine: slot.config.clone(),
            plan_dir: job.out_dir.clone(),
            cursor_path,
            auto_confirm,
        };
        let (cmd_tx, cmd_rx) = mpsc::channel(16);
        let (ev_tx, ev_rx) = broadcast::channel(1024);
        let session = self.knitter.knit(request, cmd_rx, ev_tx);
        let hub = Arc::clone(self);
        let (job_id, machine) = (job_id.to_string(), machine.to_string());
        slot.job = Some(job_id.clone());
        slot.commands = Some(cmd_tx);
        slot.confirm_once = confirm_once;
        slot.watch = SessionWatch::starting(start);
        slot.link = LinkState::Connecting;
        slot.detail.clear();
        slot.task = Some(tokio::spawn(hub.run_session(
            job_id.clone(),
            machine,
            session,
            ev_rx,
        )));
        drop(slots);
        self.publish(DaemonEvent::Job {
            job_id,
            state: JobState::Knitting,
        });
        Ok(())
    }

    async fn run_session(
        self: Arc<Self>,
        job_id: String,
        machine: String,
        session: BoxFuture<'static, Result<KnitResult, String>>,
        events: broadcast::Receiver<KnitEvent>,
    ) {
        let recorder =
            tokio::spawn(Arc::clone(&self).record_events(job_id.clone(), machine.clone(), events));
        let result = session.await;
        // The session's sender is gone now: the recorder drains what is left and ends, so the
        // final state below is written after every cursor update.
        let _ = recorder.await;
        let (state, reason) = match &result {
            Ok(KnitResult::Finished) => (JobState::Done, None),
            Ok(KnitResult::Cancelled { .. }) => (JobState::Cancelled, None),
            Ok(KnitResult::Stopped { reason, .. }) => (JobState::Interrupted, Some(reason.clone())),
            Err(e) => (JobState::Interrupted, Some(e.clone())),
        };
        let recorded = match &reason {
            Some(reason) => self.store.set_interrupted(&job_id, reason),
            None => self.store.set_state(&job_id, state),
        };
        if let Err(e) = recorded {
            tracing::error!(job = %job_id, error = %e, "cannot record the end of knitting");
        }
        tracing::info!(job = %job_id, machine = %machine, state = %state, reason = ?reason, "knitting ended");
        if let Some(slot) = self.slots().get_mut(&machine) {
            slot.job = None;
            slot.commands = None;
            slot.confirm_once = false;
            slot.task = None;
            slot.watch = SessionWatch::default();
            slot.link = LinkState::Disconnected;
            slot.detail = reason.unwrap_or_default();
        }
        self.publish(DaemonEvent::Job { job_id, state });
    }

    async fn record_events(
        self: Arc<Self>,
        job_id: String,
        machine: String,
        mut events: broadcast::Receiver<KnitEvent>,
    ) {
        loop {
            let event = match events.recv().await {
                Ok(event) => event,
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    tracing::warn!(job = %job_id, skipped = n, "knitting events skipped");
                    continue;
                }
                Err(broadcast::error::RecvError::Closed) => break,
            };
            let mut answer = None;
            if let Some(slot) = self.slots().get_mut(&machine) {
                slot.watch.follow(&event);
                match &event {
                    KnitEvent::Link { state, detail } => {
                        slot.link = *state;
                        slot.detail = detail.clone();
                    }
                    KnitEvent::NeedsConfirmation { .. }
                        if std::mem::take(&mut slot.confirm_once) =>
                    {
                        slot.watch.confirmation = None;
                        answer = slot.commands.clone();
                    }
                    _ => {}
                }
            }
            if let Some(sender) = answer {
                // The recorder must not wait on the session (which may be waiting for its
                // event queue): a full command queue means commands are pending.
                let _ = sender.try_send(OperatorCommand::ConfirmResume);
            }
            let recorded = match &event {
                KnitEvent::PassDone { pass, course } => {
                    self.store.set_cursor(&job_id, *pass, *course)
                }
                KnitEvent::Paused { .. } => self
                    .store
                    .transition(&job_id, &[JobState::Knitting], JobState::Paused)
                    .map(drop),
                KnitEvent::Resumed { .. } => self
                    .store
                    .transition(&job_id, &[JobState::Paused], JobState::Knitting)
                    .map(drop),
                _ => Ok(()),
            };
            if let Err(e) = recorded {
                tracing::error!(job = %job_id, error = %e, "cannot record a knitting event");
            }
            self.publish(DaemonEvent::Knit {
                job_id: job_id.clone(),
                machine: machine.clone(),
                event,
            });
        }
    }

    /// Sends an operator command to the job's session. On a job that is not running:
    /// `cancel` cancels it, `resume`/`confirm_resume` on an interrupted job restarts it on its
    /// machine and confirms the saved course.
    pub async fn command(
        self: &Arc<Self>,
        job_id: &str,
        command: OperatorCommand,
    ) -> Result<(), DaemonError> {
        let sender = self
            .slots()
            .values_mut()
            .find(|s| s.job.as_deref() == Some(job_id))
            .and_then(|s| {
                if matches!(
                    command,
                    OperatorCommand::ConfirmResume | OperatorCommand::Resume
                ) {
                    // Answered; a session that still wants confirmation asks again.
                    s.watch.confirmation = None;
                }
                s.commands.clone()
            });
        if let Some(sender) = sender {
            return sender
                .send(command)
                .await
                .map_err(|_| DaemonError::NotRunning {
                    id: job_id.to_string(),
                });
        }
        let job = self.store.job(job_id)?;
        match (command, job.state) {
            (OperatorCommand::Cancel, JobState::Interrupted | JobState::Planned) => {
                self.store.set_state(job_id, JobState::Cancelled)?;
                self.publish(DaemonEvent::Job {
                    job_id: job_id.to_string(),
                    state: JobState::Cancelled,
                });
                Ok(())
            }
            (OperatorCommand::Resume | OperatorCommand::ConfirmResume, JobState::Interrupted) => {
                let machine = job.machine.ok_or_else(|| DaemonError::NotRunning {
                    id: job_id.to_string(),
                })?;
                self.start_session(job_id, &machine, false, true)
            }
            _ => Err(DaemonError::NotRunning {
                id: job_id.to_string(),
            }),
        }
    }

    /// Stops every session (SIGTERM): the driver futures are dropped, which closes the ports;
    /// the jobs become interrupted at their saved cursor.
    pub async fn shutdown(&self) {
        let running: Vec<(String, Option<String>, Option<JoinHandle<()>>)> = self
            .slots()
            .values_mut()
            .map(|s| {
                s.commands = None;
                s.confirm_once = false;
                (s.config.name.clone(), s.job.take(), s.task.take())
            })
            .collect();
        for (machine, job, task) in running {
            let Some(task) = task else { continue };
            task.abort();
            let _ = task.await;
            if let Some(job) = job {
                if let Err(e) = self.store.set_interrupted(&job, "the daemon was stopped") {
                    tracing::error!(job = %job, error = %e, "cannot mark the job interrupted");
                }
                tracing::info!(job = %job, machine = %machine, "knitting interrupted by shutdown");
            }
        }
    }
}

/// The machine profile a plan's needle stream was made for (the `machine` of the header line of
/// `needles.jsonl`), or `None` when the plan has no readable stream (the knitter reports that).
fn planned_machine(plan_dir: &Path) -> Option<String> {
    use std::io::{BufRead, Read};
    let file = std::fs::File::open(plan_dir.join("needles.jsonl")).ok()?;
    let mut header = String::new();
    // The header is one short line; a file without a newline in its first 4 KiB has none.
    std::io::BufReader::new(file.take(4096))
        .read_line(&mut header)
        .ok()?;
    serde_json::from_str::<crate::machine::stream::StreamHeader>(&header)
        .ok()
        .map(|h| h.machine)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;
    use std::time::Duration;

    /// Knits `passes` passes, one per step command if `stepped`, else straight through.
    struct FakeKnitter {
        passes: u32,
    }

    impl Knitter for FakeKnitter {
        fn knit(
            &self,
            request: KnitRequest,
            mut commands: mpsc::Receiver<OperatorCommand>,
            events: broadcast::Sender<KnitEvent>,
        ) -> BoxFuture<'static, Result<KnitResult, String>> {
            let passes = self.passes;
            Box::pin(async move {
                let start = std::fs::read_to_string(&request.cursor_path)
                    .ok()
                    .and_then(|s| s.trim().parse::<u32>().ok())
                    .map_or(0, |p| p + 1);
                if start > 0 && !request.auto_confirm {
                    // Like the real driver: commands sent before it asks are not kept.
                    while commands.try_recv().is_ok() {}
                    let _ = events.send(KnitEvent::NeedsConfirmation {
                        pass: start,
                        course: Some(start),
                    });
                    loop {
                        match commands.recv().await {
                            Some(OperatorCommand::ConfirmResume) => break,
                            Some(OperatorCommand::Cancel) | None => {
                                return Ok(KnitResult::Cancelled { pass: start })
                            }
                            _ => {}
                        }
                    }
                }
                let _ = events.send(KnitEvent::Link {
                    state: LinkState::Knitting,
                    detail: "fake".into(),
                });
                for pass in start..passes {
                    // Each pass waits for a step: the test drives the pace.
                    match commands.recv().await {
                        Some(OperatorCommand::Step) => {}
                        Some(OperatorCommand::Pause) => {
                            let _ = events.send(KnitEvent::Paused { pass });
                            while !matches!(
                                commands.recv().await,
                                Some(OperatorCommand::Resume) | None
                            ) {}
                            let _ = events.send(KnitEvent::Resumed { pass });
                        }
                        Some(OperatorCommand::Cancel) | None => {
                            let _ = events.send(KnitEvent::Cancelled { pass });
                            return Ok(KnitResult::Cancelled { pass });
                        }
                        Some(_) => {}
                    }
                    std::fs::write(&request.cursor_path, pass.to_string())
                        .map_err(|e| e.to_string())?;
                    let _ = events.send(KnitEvent::PassDone {
                        pass,
                        course: Some(pass),
                    });
                }
                let _ = events.send(KnitEvent::Finished);
                Ok(KnitResult::Finished)
            })
        }
    }

    fn setup(
        passes: u32,
    ) -> (
        tempfile::TempDir,
        Arc<Store>,
        Arc<MachineHub>,
        broadcast::Receiver<DaemonEvent>,
    ) {
        let tmp = tempfile::tempdir().unwrap();
        let store = Arc::new(Store::open(&tmp.path().join("j.sqlite")).unwrap());
        std::fs::create_dir_all(tmp.path().join("jobs/j-1")).unwrap();
        store
            .insert_job("j-1", "j", Path::new("/d"), Path::new("/o"))
            .unwrap();
        store.set_state("j-1", JobState::Planned).unwrap();
        let (tx, rx) = broadcast::channel(256);
        let machines = [MachineConfig {
            name: "m".into(),
            profile: "kh868".into(),
            port: "mock".into(),
            mock_speed: 150.0,
            reset: Default::default(),
            boot_ms: 2000,
        }];
        let hub = MachineHub::new(
            &machines,
            Arc::clone(&store),
            Arc::new(FakeKnitter { passes }),
            tx,
            tmp.path().join("jobs"),
        );
        (tmp, store, hub, rx)
    }

    async fn wait_state(store: &Store, id: &str, state: JobState) {
        for _ in 0..500 {
            if store.job(id).unwrap().state == state {
                return;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        panic!(
            "job {id} never reached {state}: {:?}",
            store.job(id).unwrap()
        );
    }

    #[test]
    fn the_watch_follows_passes_moves_confirmations_and_link_losses() {
        let at = |pass, course| Some(KnitPosition { pass, course });
        let mut w = SessionWatch::starting(KnitPosition {
            pass: 4,
            course: Some(2),
        });
        w.follow(&KnitEvent::PassDone {
            pass: 4,
            course: Some(2),
        });
        assert_eq!(w.position, at(5, None));
        // Back while pass 5's line is out: 5 is knitted anyway, then pass 2.
        w.follow(&KnitEvent::Moved {
            pass: 2,
            course: Some(0),
            on_machine: Some(5),
        });
        assert_eq!(w.position, at(2, Some(0)));
        w.follow(&KnitEvent::Paused { pass: 5 });
        assert_eq!(w.position, at(2, Some(0)), "the driver names the line out");
        w.follow(&KnitEvent::PassDone {
            pass: 5,
            course: Some(3),
        });
        assert_eq!(w.position, at(2, Some(0)));
        w.follow(&KnitEvent::PassDone {
            pass: 2,
            course: Some(0),
        });
        assert_eq!(w.position, at(3, None));
        // A move with nothing out takes effect at once.
        w.follow(&KnitEvent::Moved {
            pass: 7,
            course: Some(5),
            on_machine: None,
        });
        w.follow(&KnitEvent::PassDone {
            pass: 7,
            course: Some(5),
        });
        assert_eq!(w.position, at(8, None));
        // The link goes; the banner text stays until the machine is initialised again.
        w.follow(&KnitEvent::Link {
            state: LinkState::Disconnected,
            detail: "link lost".into(),
        });
        assert_eq!(w.lost.as_deref(), Some("link lost"));
        w.follow(&KnitEvent::Link {
            state: LinkState::Connecting,
            detail: "opening".into(),
        });
        assert!(w.lost.is_some());
        w.follow(&KnitEvent::Link {
            state: LinkState::WaitingForCarriage,
            detail: "initialised".into(),
        });
        assert_eq!(w.lost, None);
        w.follow(&KnitEvent::NeedsConfirmation {
            pass: 8,
            course: Some(6),
        });
        assert_eq!(w.confirmation, at(8, Some(6)));
        w.follow(&KnitEvent::PassDone {
            pass: 8,
            course: Some(6),
        });
        assert_eq!((w.confirmation, w.position), (None, at(9, None)));
        // The end of the job is not a lost link.
        w.follow(&KnitEvent::Finished);
        w.follow(&KnitEvent::Link {
            state: LinkState::Disconnected,
            detail: "job finished".into(),
        });
        assert_eq!(w.lost, None);
    }

    #[tokio::test]
    async fn knitting_a_done_job_again_starts_at_the_first_pass() {
        let (tmp, store, hub, _rx) = setup(2);
        let cursor = tmp.path().join("jobs/j-1/cursor.json");
        std::fs::write(&cursor, "1").unwrap();
        store.set_state("j-1", JobState::Done).unwrap();
        hub.start("j-1", "m", false).unwrap();
        assert!(!cursor.exists(), "the finished job's cursor is gone");
        assert_eq!(hub.machines()[0].position.map(|p| p.pass), Some(0));
        hub.command("j-1", OperatorCommand::Step).await.unwrap();
        hub.command("j-1", OperatorCommand::Step).await.unwrap();
        wait_state(&store, "j-1", JobState::Done).await;
    }

    #[tokio::test]
    async fn knits_records_cursor_and_frees_the_machine() {
        let (_tmp, store, hub, mut rx) = setup(3);
        hub.start("j-1", "m", false).unwrap();
        assert!(matches!(
            hub.start("j-1", "m", false),
            Err(DaemonError::WrongState { .. })
        ));
        for _ in 0..3 {
            hub.command("j-1", OperatorCommand::Step).await.unwrap();
        }
        wait_state(&store, "j-1", JobState::Done).await;
        let job = store.job("j-1").unwrap();
        assert_eq!(
            (job.cursor_pass, job.machine.as_deref()),
            (Some(2), Some("m"))
        );
        assert_eq!(hub.machines()[0].job, None);
        let mut saw_finished = false;
        while let Ok(ev) = rx.try_recv() {
            saw_finished |= matches!(
                ev,
                DaemonEvent::Knit {
                    event: KnitEvent::Finished,
                    ..
                }
            );
        }
        assert!(saw_finished);
    }

    #[tokio::test]
    async fn pause_resume_and_unknown_machine() {
        let (_tmp, store, hub, _rx) = setup(2);
        assert!(matches!(
            hub.start("j-1", "nope", false),
            Err(DaemonError::NoSuchMachine { .. })
        ));
        hub.start("j-1", "m", false).unwrap();
        hub.command("j-1", OperatorCommand::Pause).await.unwrap();
        wait_state(&store, "j-1", JobState::Paused).await;
        assert_eq!(hub.machines()[0].link, LinkState::Knitting);
        hub.command("j-1", OperatorCommand::Resume).await.unwrap();
        wait_state(&store, "j-1", JobState::Knitting).await;
        hub.command("j-1", OperatorCommand::Cancel).await.unwrap();
        wait_state(&store, "j-1", JobState::Cancelled).await;
    }

    #[tokio::test]
    async fn shutdown_interrupts_and_resume_needs_confirmation_at_the_saved_pass() {
        let (_tmp, store, hub, mut rx) = setup(5);
        hub.start("j-1", "m", false).unwrap();
        hub.command("j-1", OperatorCommand::Step).await.unwrap();
        hub.command("j-1", OperatorCommand::Step).await.unwrap();
        for _ in 0..500 {
            if store.job("j-1").unwrap().cursor_pass == Some(1) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        hub.shutdown().await;
        let job = store.job("j-1").unwrap();
        assert_eq!(
            (job.state, job.cursor_pass),
            (JobState::Interrupted, Some(1))
        );
        while rx.try_recv().is_ok() {}
        // The operator resumes: restarted on the same machine; the hub answers the session's
        // confirmation request (at pass 2) for them.
        hub.command("j-1", OperatorCommand::ConfirmResume)
            .await
            .unwrap();
        let confirmed_at = loop {
            match rx.recv().await.unwrap() {
                DaemonEvent::Knit {
                    event: KnitEvent::NeedsConfirmation { pass, .. },
                    ..
                } => break pass,
                _ => continue,
            }
        };
        assert_eq!(confirmed_at, 2);
        for _ in 0..3 {
            hub.command("j-1", OperatorCommand::Step).await.unwrap();
        }
        wait_state(&store, "j-1", JobState::Done).await;
        let mut first_pass = None;
        while let Ok(ev) = rx.try_recv() {
            if let DaemonEvent::Knit {
                event: KnitEvent::PassDone { pass, .. },
                ..
            } = ev
            {
                first_pass.get_or_insert(pass);
            }
        }
        assert_eq!(first_pass, Some(2), "no pass knitted twice");
    }
}
