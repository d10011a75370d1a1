//! The course-by-course knitting session over the serial link: handshake, init, operator
//! confirmation on resume, carriage wait, reqStart, then serving line requests until the
//! lastLine row and the reqInfo barrier. Reconnects after a disconnect and asks the operator
//! before resuming.
//!
//! A pass is *confirmed* when the device requests the next line after it; the first pass not
//! confirmed is saved (fsync'd) in the cursor file after every confirmation, so a restart
//! resumes exactly there.

use std::path::PathBuf;
use std::time::Duration;

use tokio::sync::{broadcast, mpsc};
use tokio::time::Instant;

use super::cursor::{Cursor, CursorWriter};
use super::error::DriverError;
use super::lines::{LineTracker, Request};
use super::link::{Link, LinkLost};
use super::message::{DeviceMessage, HostMessage, IndState};
use super::plan::JobPlan;
use super::protocol::{err, needle_under_selection, start_flags, API_VERSION, LINE_FLAG_LAST};
use crate::machine::control::{KnitEvent, LinkState, OperatorCommand};
use crate::machine::stream::NeedleStream;

/// Every timeout and retry interval of the session. `Default` holds the values for a real
/// machine; tests shorten them.
#[derive(Debug, Clone, PartialEq)]
pub struct Timeouts {
    /// Interval between reqInfo (and reqInit) retries during the handshake.
    pub handshake_retry: Duration,
    /// How long to wait for cnfInfo before giving up.
    pub handshake: Duration,
    /// How long to wait for cnfInit.
    pub init: Duration,
    /// Interval between reqStart retries, and how long to wait for cnfStart.
    pub start_retry: Duration,
    pub start: Duration,
    /// How long to wait for the carriage to pass a hall sensor (`None`: as long as it takes).
    pub carriage: Option<Duration>,
    /// Re-send the current line when no next request came within this time; doubles up to
    /// `line_resend_max`. Duplicates of an accepted line are ignored by the firmware.
    pub line_resend: Duration,
    pub line_resend_max: Duration,
    /// The carriage has not moved and no line was requested for this long while a line is
    /// out: treated as a jam, the job stops safely.
    pub stall: Duration,
    /// Interval between attempts to reopen a lost port, and when to give up.
    pub reconnect_interval: Duration,
    pub reconnect_give_up: Duration,
    /// How long to wait for cnfInfo after the lastLine row.
    pub barrier: Duration,
    /// How often an idle link checks that the device path still exists.
    pub link_check: Duration,
    /// Consecutive out-of-sequence line requests tolerated before the job stops.
    pub max_out_of_sequence: u32,
}

impl Default for Timeouts {
    fn default() -> Timeouts {
        Timeouts {
            handshake_retry: Duration::from_millis(100),
            handshake: Duration::from_secs(5),
            init: Duration::from_secs(5),
            start_retry: Duration::from_millis(500),
            start: Duration::from_secs(5),
            carriage: None,
            line_resend: Duration::from_millis(250),
            line_resend_max: Duration::from_secs(2),
            stall: Duration::from_secs(600),
            reconnect_interval: Duration::from_secs(1),
            reconnect_give_up: Duration::from_secs(120),
            barrier: Duration::from_secs(2),
            link_check: Duration::from_millis(250),
            max_out_of_sequence: 8,
        }
    }
}

/// A job for [`run_job`] (and [`super::assist::run_assist`]).
#[derive(Debug, Clone)]
pub struct KnitJob {
    pub job_id: String,
    pub stream: NeedleStream,
    /// Where the durable row cursor lives (created on the first confirmed pass).
    pub cursor_path: PathBuf,
    /// Answer every confirmation with yes (`--yes`, automation, tests).
    pub auto_confirm: bool,
    pub timeouts: Timeouts,
}

/// How a job that ran ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KnitOutcome {
    /// Every pass was knitted, the lastLine row sent and the barrier passed.
    Finished,
    /// The operator cancelled; `pass` is where the cursor stands.
    Cancelled { pass: u32 },
    /// The job stopped safely (jam, link lost for good, protocol trouble); the cursor keeps
    /// `pass` and a new run resumes there after confirmation.
    Stopped { pass: u32, reason: String },
}

/// Why the session left its current phase.
pub(crate) enum Stop {
    Lost(LinkLost),
    Outcome(KnitOutcome),
    Fatal(DriverError),
}

impl From<DriverError> for Stop {
    fn from(e: DriverError) -> Stop {
        Stop::Fatal(e)
    }
}

type Step<T> = Result<T, Stop>;

enum Input {
    Device(DeviceMessage),
    Command(OperatorCommand),
    /// The command channel closed; nothing to do.
    Nothing,
    Timeout,
}

/// The line that is out on the machine.
#[derive(Debug, Clone, Copy)]
struct Serving {
    abs: u64,
    pass: u32,
    /// The carriage started it before its line arrived: it must be ripped back and re-knitted.
    late: bool,
    /// Direction the carriage was first seen inside the working range on this line.
    inside_dir: Option<u8>,
}

/// Knits `job` on the AYAB device at `port`.
pub async fn run_job(
    port: &str,
    job: KnitJob,
    commands: mpsc::Receiver<OperatorCommand>,
    events: broadcast::Sender<KnitEvent>,
) -> Result<KnitOutcome, DriverError> {
    let plan = JobPlan::new(&job.stream)?;
    let Some(resume) = load_resume_point(&job, &plan, &events)? else {
        return Ok(KnitOutcome::Finished);
    };
    let mut s = Session {
        cursor: CursorWriter::start(job.cursor_path.clone()),
        port: port.to_string(),
        plan,
        job_id: job.job_id,
        auto_confirm: job.auto_confirm,
        t: job.timeouts,
        commands,
        commands_open: true,
        events,
        next: resume,
        serving: None,
        paused: false,
        carriage_seen: false,
    };
    let mut needs_confirm = resume > 0;
    let mut connected_before = false;
    loop {
        let result = match s.connect(connected_before).await {
            Ok(mut link) => {
                connected_before = true;
                let r = s.run_on_link(&mut link, needs_confirm).await;
                if let Err(Stop::Lost(lost)) = &r {
                    let (slip, drops) = link.dropped();
                    tracing::warn!(?slip, ?drops, detail = %lost.detail, "link lost");
                }
                r
            }
            Err(e) => Err(e),
        };
        match result {
            Ok(outcome) | Err(Stop::Outcome(outcome)) => {
                s.cursor.flush().await?;
                return Ok(outcome);
            }
            Err(Stop::Fatal(e)) => {
                if let Err(flush) = s.cursor.flush().await {
                    tracing::warn!(error = %flush, "cursor not saved");
                }
                s.emit(KnitEvent::Failed {
                    message: e.to_string(),
                });
                return Err(e);
            }
            Err(Stop::Lost(lost)) => {
                s.lose_serving();
                s.link_state(
                    LinkState::Disconnected,
                    format!(
                        "link to {} lost at pass {}: {}; reconnecting",
                        s.port,
                        s.resume_point(),
                        lost.detail
                    ),
                );
                needs_confirm = true;
            }
        }
    }
}

/// The pass to start at from the cursor file; `None` when the job is already finished.
pub(crate) fn load_resume_point(
    job: &KnitJob,
    plan: &JobPlan,
    events: &broadcast::Sender<KnitEvent>,
) -> Result<Option<u32>, DriverError> {
    let Some(cursor) = Cursor::load(&job.cursor_path)? else {
        return Ok(Some(0));
    };
    if cursor.job_id != job.job_id {
        return Err(DriverError::CursorMismatch {
            path: job.cursor_path.clone(),
            found: cursor.job_id,
            expected: job.job_id.clone(),
        });
    }
    if cursor.finished {
        tracing::info!(job = %job.job_id, "the cursor says this job is finished");
        let _ = events.send(KnitEvent::Finished);
        return Ok(None);
    }
    Ok(Some(cursor.pass.min(plan.len())))
}

pub(crate) struct Session {
    cursor: CursorWriter,
    port: String,
    plan: JobPlan,
    job_id: String,
    auto_confirm: bool,
    t: Timeouts,
    commands: mpsc::Receiver<OperatorCommand>,
    commands_open: bool,
    events: broadcast::Sender<KnitEvent>,
    /// The pass served on the next new line request.
    next: u32,
    serving: Option<Serving>,
    paused: bool,
    /// An indState with err 0 was seen since the last reqInit.
    carriage_seen: bool,
}

impl Session {
    fn emit(&self, event: KnitEvent) {
        // No subscriber is fine: events are informative.
        let _ = self.events.send(event);
    }

    fn link_state(&self, state: LinkState, detail: String) {
        tracing::info!(?state, "{detail}");
        self.emit(KnitEvent::Link { state, detail });
    }

    /// The first pass not confirmed knitted.
    fn resume_point(&self) -> u32 {
        match self.serving {
            Some(s) => s.pass,
            None => self.next,
        }
    }

    /// After a disconnect the line out is not confirmed: knit it again.
    fn lose_serving(&mut self) {
        if let Some(s) = self.serving.take() {
            self.next = s.pass;
        }
    }

    fn describe(&self, pass: u32) -> String {
        match self.plan.course_of(pass) {
            Some(c) => format!("pass {pass} (course {c})"),
            None if pass >= self.plan.len() => format!("pass {pass} (end of job)"),
            None => format!("pass {pass}"),
        }
    }

    /// Queues the cursor (first pass not confirmed) for a durable save in the background.
    fn save_cursor(&mut self, finished: bool) -> Step<()> {
        let pass = self.resume_point();
        let cursor = Cursor {
            job_id: self.job_id.clone(),
            pass,
            course: self.plan.course_of(pass),
            total_passes: self.plan.len(),
            finished,
        };
        self.cursor.submit(cursor).map_err(Stop::Fatal)
    }

    /// Saves the cursor and waits until it is on disk.
    async fn save_cursor_now(&mut self, finished: bool) -> Step<()> {
        self.save_cursor(finished)?;
        self.cursor.flush().await.map_err(Stop::Fatal)
    }

    async fn next_input(&mut self, link: &mut Link, deadline: Option<Instant>) -> Step<Input> {
        let sleep = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(d).await,
                None => std::future::pending().await,
            }
        };
        let commands_open = self.commands_open;
        let got = tokio::select! {
            msg = link.recv() => Ok(msg.map(Input::Device)),
            cmd = self.commands.recv(), if commands_open => Err(cmd),
            _ = sleep => Ok(Ok(Input::Timeout)),
        };
        match got {
            Ok(msg) => msg.map_err(Stop::Lost),
            Err(Some(cmd)) => Ok(Input::Command(cmd)),
            Err(None) => {
                self.commands_open = false;
                Ok(Input::Nothing)
            }
        }
    }

    /// Waits for a command only (no link), until `deadline`.
    async fn next_command(&mut self, deadline: Instant) -> Option<OperatorCommand> {
        if !self.commands_open {
            tokio::time::sleep_until(deadline).await;
            return None;
        }
        match tokio::time::timeout_at(deadline, self.commands.recv()).await {
            Ok(Some(cmd)) => Some(cmd),
            Ok(None) => {
                self.commands_open = false;
                tokio::time::sleep_until(deadline).await;
                None
            }
            Err(_) => None,
        }
    }

    /// Opens the port, retrying: for `handshake` on the first connection, for
    /// `reconnect_give_up` after a disconnect.
    async fn connect(&mut self, reconnecting: bool) -> Step<Link> {
        let started = Instant::now();
        let give_up = if reconnecting {
            self.t.reconnect_give_up
        } else {
            self.t.handshake
        };
        self.link_state(LinkState::Connecting, format!("opening {}", self.port));
        loop {
            match Link::open(&self.port, self.t.link_check) {
                Ok(link) => return Ok(link),
                Err(e) => {
                    if started.elapsed() >= give_up {
                        if !reconnecting {
                            return Err(Stop::Fatal(e));
                        }
                        let pass = self.resume_point();
                        let reason = format!(
                            "the link to {} did not come back within {} s ({e}); the cursor \
                             keeps {}",
                            self.port,
                            give_up.as_secs(),
                            self.describe(pass)
                        );
                        self.emit(KnitEvent::Failed {
                            message: reason.clone(),
                        });
                        return Err(Stop::Outcome(KnitOutcome::Stopped { pass, reason }));
                    }
                    tracing::debug!(error = %e, "port not available yet");
                }
            }
            let wake = Instant::now() + self.t.reconnect_interval.min(give_up);
            while let Some(cmd) = self.next_command(wake).await {
                if cmd == OperatorCommand::Cancel {
                    let pass = self.resume_point();
                    self.emit(KnitEvent::Cancelled { pass });
                    return Err(Stop::Outcome(KnitOutcome::Cancelled { pass }));
                }
                self.offline_command(cmd).await?;
            }
        }
    }

    /// Commands that make sense while no line is out (before reqStart or without a link).
    async fn offline_command(&mut self, cmd: OperatorCommand) -> Step<()> {
        match cmd {
            OperatorCommand::Pause => {
                self.paused = true;
                self.emit(KnitEvent::Paused {
                    pass: self.resume_point(),
                });
            }
            OperatorCommand::Resume => {
                if self.paused {
                    self.paused = false;
                    self.emit(KnitEvent::Resumed {
                        pass: self.resume_point(),
                    });
                }
            }
            OperatorCommand::Back { .. } | OperatorCommand::Jump { .. } => {
                self.navigate(&cmd).await?;
            }
            OperatorCommand::Step | OperatorCommand::ConfirmResume | OperatorCommand::Cancel => {}
        }
        Ok(())
    }

    /// Back N courses / jump to a course. A line already out is knitted anyway (the firmware
    /// has it), so N counts back from the pass after it; the target is served on the next
    /// line request.
    async fn navigate(&mut self, cmd: &OperatorCommand) -> Step<()> {
        let from = match self.serving {
            Some(s) => s.pass + 1,
            None => self.next,
        };
        let target = match *cmd {
            OperatorCommand::Back { courses } => self.plan.back_from(from, courses),
            OperatorCommand::Jump { course } => match self.plan.first_pass_of_course(course) {
                Some(p) => p,
                None => {
                    self.link_state(
                        self.current_state(),
                        format!("jump refused: the job has no course {course}"),
                    );
                    return Ok(());
                }
            },
            _ => return Ok(()),
        };
        self.next = target;
        self.save_cursor_now(false).await?;
        self.emit(KnitEvent::Moved {
            pass: target,
            course: self.plan.course_of(target),
            on_machine: self.serving.map(|s| s.pass),
        });
        self.link_state(
            self.current_state(),
            format!(
                "moved from {} to {}: it is knitted on the next line request",
                self.describe(from),
                self.describe(target)
            ),
        );
        Ok(())
    }

    fn current_state(&self) -> LinkState {
        if self.paused {
            LinkState::Paused
        } else {
            LinkState::Knitting
        }
    }

    async fn run_on_link(&mut self, link: &mut Link, needs_confirm: bool) -> Step<KnitOutcome> {
        self.carriage_seen = false;
        self.handshake(link).await?;
        self.init(link).await?;
        if needs_confirm {
            self.confirm_resume(link).await?;
        }
        self.wait_for_carriage(link).await?;
        self.start(link).await?;
        self.knit(link).await
    }

    async fn handshake(&mut self, link: &mut Link) -> Step<()> {
        let started = Instant::now();
        loop {
            link.send(&HostMessage::ReqInfo).await.map_err(Stop::Lost)?;
            let retry = Instant::now() + self.t.handshake_retry;
            loop {
                match self.next_input(link, Some(retry)).await? {
                    Input::Device(DeviceMessage::CnfInfo {
                        api,
                        major,
                        minor,
                        patch,
                        suffix,
                    }) => {
                        if api < API_VERSION {
                            return Err(Stop::Fatal(DriverError::ApiTooOld {
                                port: self.port.clone(),
                                api,
                            }));
                        }
                        self.link_state(
                            LinkState::Connecting,
                            format!("firmware {major}.{minor}.{patch}{suffix} (API {api})"),
                        );
                        return Ok(());
                    }
                    Input::Command(cmd) => self.command_before_knitting(link, cmd).await?,
                    Input::Timeout => break,
                    Input::Device(_) | Input::Nothing => {}
                }
            }
            if started.elapsed() >= self.t.handshake {
                return Err(Stop::Fatal(DriverError::HandshakeTimeout {
                    port: self.port.clone(),
                    waited_ms: started.elapsed().as_millis() as u64,
                }));
            }
        }
    }

    async fn command_before_knitting(&mut self, link: &mut Link, cmd: OperatorCommand) -> Step<()> {
        if cmd == OperatorCommand::Cancel {
            return Err(self.cancel(link).await);
        }
        self.offline_command(cmd).await
    }

    /// quit (back to wait-for-machine from any state) then reqInit until cnfInit.
    async fn init(&mut self, link: &mut Link) -> Step<()> {
        let machine = self.plan.spec.code;
        let started = Instant::now();
        loop {
            link.send(&HostMessage::Quit).await.map_err(Stop::Lost)?;
            link.send(&HostMessage::ReqInit { machine })
                .await
                .map_err(Stop::Lost)?;
            let retry = Instant::now() + self.t.handshake_retry;
            loop {
                match self.next_input(link, Some(retry)).await? {
                    Input::Device(DeviceMessage::CnfInit { err: err::OK }) => {
                        self.link_state(
                            LinkState::WaitingForCarriage,
                            "machine initialised: move the carriage across a turn mark (hall \
                             sensor)"
                                .to_string(),
                        );
                        return Ok(());
                    }
                    // Not in wait-for-machine yet: the next round sends quit again.
                    Input::Device(DeviceMessage::CnfInit {
                        err: err::WRONG_MACHINE_STATE,
                    }) => break,
                    Input::Device(DeviceMessage::CnfInit { err }) => {
                        return Err(Stop::Fatal(DriverError::InitRefused { machine, err }));
                    }
                    Input::Device(DeviceMessage::IndState(s)) if s.err == err::OK => {
                        self.carriage_seen = true;
                    }
                    Input::Command(cmd) => self.command_before_knitting(link, cmd).await?,
                    Input::Timeout => break,
                    Input::Device(_) | Input::Nothing => {}
                }
            }
            if started.elapsed() >= self.t.init {
                return Err(Stop::Fatal(DriverError::InitTimeout {
                    waited_ms: started.elapsed().as_millis() as u64,
                }));
            }
        }
    }

    /// Never resume silently: the operator confirms the course (unless `auto_confirm`).
    async fn confirm_resume(&mut self, link: &mut Link) -> Step<()> {
        loop {
            let pass = self.resume_point();
            let course = self.plan.course_of(pass);
            self.emit(KnitEvent::NeedsConfirmation { pass, course });
            if self.auto_confirm {
                self.link_state(
                    LinkState::WaitingForOperator,
                    format!("resuming at {} (confirmed by --yes)", self.describe(pass)),
                );
                return Ok(());
            }
            self.link_state(
                LinkState::WaitingForOperator,
                format!(
                    "resume at {}? waiting for confirmation",
                    self.describe(pass)
                ),
            );
            loop {
                match self.next_input(link, None).await? {
                    Input::Command(OperatorCommand::ConfirmResume) => return Ok(()),
                    Input::Command(
                        cmd @ (OperatorCommand::Back { .. } | OperatorCommand::Jump { .. }),
                    ) => {
                        self.navigate(&cmd).await?;
                        break; // ask again for the new place
                    }
                    Input::Command(cmd) => self.command_before_knitting(link, cmd).await?,
                    Input::Device(DeviceMessage::IndState(s)) if s.err == err::OK => {
                        self.carriage_seen = true;
                    }
                    _ => {}
                }
            }
        }
    }

    async fn wait_for_carriage(&mut self, link: &mut Link) -> Step<()> {
        let deadline = self.t.carriage.map(|d| Instant::now() + d);
        while !self.carriage_seen {
            match self.next_input(link, deadline).await? {
                Input::Device(DeviceMessage::IndState(s)) if s.err == err::OK => {
                    self.carriage_seen = true;
                }
                Input::Command(cmd) => self.command_before_knitting(link, cmd).await?,
                Input::Timeout => {
                    let pass = self.resume_point();
                    let reason = "the carriage never passed a turn mark (hall sensor)".to_string();
                    return Err(Stop::Outcome(KnitOutcome::Stopped { pass, reason }));
                }
                _ => {}
            }
        }
        Ok(())
    }

    async fn start(&mut self, link: &mut Link) -> Step<()> {
        let (start, stop) = (self.plan.start_needle, self.plan.stop_needle);
        let msg = HostMessage::ReqStart {
            start_needle: start,
            stop_needle: stop,
            flags: start_flags::CONTINUOUS_REPORTING | start_flags::BEEPER,
        };
        let started = Instant::now();
        loop {
            link.send(&msg).await.map_err(Stop::Lost)?;
            let retry = Instant::now() + self.t.start_retry;
            loop {
                match self.next_input(link, Some(retry)).await? {
                    Input::Device(DeviceMessage::CnfStart { err: err::OK }) => {
                        self.link_state(
                            LinkState::Knitting,
                            format!(
                                "knitting needles {start}..{stop} from {}",
                                self.describe(self.next)
                            ),
                        );
                        return Ok(());
                    }
                    Input::Device(DeviceMessage::CnfStart { err }) => {
                        return Err(Stop::Fatal(DriverError::StartRefused { start, stop, err }));
                    }
                    Input::Command(cmd) => self.command_before_knitting(link, cmd).await?,
                    Input::Timeout => break,
                    _ => {}
                }
            }
            if started.elapsed() >= self.t.start {
                return Err(Stop::Fatal(DriverError::StartTimeout {
                    waited_ms: started.elapsed().as_millis() as u64,
                }));
            }
        }
    }

    /// Cancel: quit (the machine stops selecting) then reInit so it is ready for a new job.
    async fn cancel(&mut self, link: &mut Link) -> Stop {
        let pass = self.resume_point();
        let _ = link.send(&HostMessage::Quit).await;
        let machine = self.plan.spec.code;
        let deadline = Instant::now() + self.t.init.min(Duration::from_secs(2));
        'init: while Instant::now() < deadline {
            if link.send(&HostMessage::ReqInit { machine }).await.is_err() {
                break;
            }
            let retry = Instant::now() + self.t.handshake_retry;
            loop {
                match tokio::time::timeout_at(retry, link.recv()).await {
                    Ok(Ok(DeviceMessage::CnfInit { .. })) => break 'init,
                    Ok(Ok(_)) => {}
                    Ok(Err(_)) => break 'init,
                    Err(_) => break,
                }
            }
        }
        if let Err(Stop::Fatal(e)) = self.save_cursor_now(false).await {
            tracing::warn!(error = %e, "cursor not saved on cancel");
        }
        self.emit(KnitEvent::Cancelled { pass });
        self.link_state(
            LinkState::Disconnected,
            format!("cancelled at {}", self.describe(pass)),
        );
        Stop::Outcome(KnitOutcome::Cancelled { pass })
    }

    /// Stops safely: the machine stops selecting, the cursor keeps the place.
    async fn stop_safely(&mut self, link: &mut Link, reason: String) -> Stop {
        let _ = link.send(&HostMessage::Quit).await;
        self.lose_serving();
        if let Err(Stop::Fatal(e)) = self.save_cursor_now(false).await {
            return Stop::Fatal(e);
        }
        let pass = self.resume_point();
        self.emit(KnitEvent::Failed {
            message: reason.clone(),
        });
        self.link_state(LinkState::WaitingForOperator, reason.clone());
        Stop::Outcome(KnitOutcome::Stopped { pass, reason })
    }

    fn line_message(&self, abs: u64, pass: u32) -> HostMessage {
        HostMessage::CnfLine {
            line: abs as u8,
            color: 0,
            flags: 0,
            data: self.plan.lines[pass as usize].clone(),
        }
    }

    /// Is the carriage inside the working range, and in which direction?
    fn inside_range(&self, s: &IndState) -> Option<u8> {
        let needle = needle_under_selection(s.position, s.direction, s.carriage)?;
        let inside = needle >= i32::from(self.plan.start_needle)
            && needle <= i32::from(self.plan.stop_needle);
        inside.then_some(s.direction)
    }

    /// Serves line `abs`: the next pass, or the lastLine row and the end of the job.
    /// Serves line `abs`: the next pass, or the lastLine row and the end of the job.
    async fn serve(&mut self, link: &mut Link, abs: u64, late: bool) -> Step<Option<KnitOutcome>> {
        if self.next >= self.plan.len() {
            return self.finish(link, abs, None).await.map(Some);
        }
        let pass = self.next;
        self.next += 1;
        let msg = self.line_message(abs, pass);
        link.send(&msg).await.map_err(Stop::Lost)?;
        self.serving = Some(Serving {
            abs,
            pass,
            late,
            inside_dir: None,
        });
        Ok(None)
    }

    /// The blank lastLine row, then the reqInfo barrier so the final frame is not lost on close.
    /// `confirmed` is the last real pass when this very request confirmed it.
    async fn finish(
        &mut self,
        link: &mut Link,
        abs: u64,
        confirmed: Option<u32>,
    ) -> Step<KnitOutcome> {
        let last = HostMessage::CnfLine {
            line: abs as u8,
            color: 0,
            flags: LINE_FLAG_LAST,
            data: vec![0; self.plan.spec.line_bytes()],
        };
        // Sent twice: a duplicate of an accepted line is ignored, a lost one is covered.
        link.send(&last).await.map_err(Stop::Lost)?;
        link.send(&last).await.map_err(Stop::Lost)?;
        self.serving = None;
        self.next = self.plan.len();
        self.save_cursor_now(true).await?;
        if let Some(pass) = confirmed {
            self.emit(KnitEvent::PassDone {
                pass,
                course: self.plan.course_of(pass),
            });
        }
        let deadline = Instant::now() + self.t.barrier;
        let mut barrier_passed = false;
        'barrier: while Instant::now() < deadline {
            link.send(&HostMessage::ReqInfo).await.map_err(Stop::Lost)?;
            let retry = (Instant::now() + self.t.handshake_retry).min(deadline);
            loop {
                match tokio::time::timeout_at(retry, link.recv()).await {
                    Ok(Ok(DeviceMessage::CnfInfo { .. })) => {
                        barrier_passed = true;
                        break 'barrier;
                    }
                    Ok(Ok(_)) => {}
                    Ok(Err(lost)) => {
                        tracing::warn!(detail = %lost.detail, "link lost at the end-of-job barrier");
                        break 'barrier;
                    }
                    Err(_) => break,
                }
            }
        }
        if !barrier_passed {
            tracing::warn!(
                "no cnfInfo after lastLine: the final row may not have reached the machine"
            );
        }
        self.emit(KnitEvent::Finished);
        self.link_state(
            LinkState::Disconnected,
            format!("job finished: {} passes knitted", self.plan.len()),
        );
        Ok(KnitOutcome::Finished)
    }

    async fn knit(&mut self, link: &mut Link) -> Step<KnitOutcome> {
        let mut tracker = LineTracker::new();
        // A new request held back (pause, or waiting for the operator after a late pass).
        let mut pending: Option<u64> = None;
        let mut pending_late = false;
        // The carriage is knitting the next pass without its line.
        let mut late_next = false;
        let mut awaiting_rip_back = false;
        let mut resend_gap = self.t.line_resend;
        let mut resend_at = Instant::now() + resend_gap;
        let mut last_motion = Instant::now();
        let mut last_report: Option<(u8, u8)> = None;
        let mut bad_requests = 0u32;

        loop {
            let line_out = self.serving.is_some() && pending.is_none();
            let deadline = line_out.then(|| {
                let stall = last_motion + self.t.stall;
                if self.paused {
                    resend_at
                } else {
                    resend_at.min(stall)
                }
            });
            match self.next_input(link, deadline).await? {
                Input::Device(DeviceMessage::ReqLine { line, .. }) => {
                    match tracker.classify(line) {
                        Request::New { abs } => {
                            bad_requests = 0;
                            last_motion = Instant::now();
                            resend_gap = self.t.line_resend;
                            resend_at = Instant::now() + resend_gap;
                            // A slow host: reports of the carriage already inside the range on the
                            // new pass were queued behind this request.
                            let prev_dir = self.serving.and_then(|s| s.inside_dir);
                            let late = std::mem::take(&mut late_next)
                            || link.queued().any(|m| match m {
                                DeviceMessage::IndState(s) => {
                                    matches!((self.inside_range(s), prev_dir), (Some(d), Some(p)) if d != p)
                                }
                                _ => false,
                            });
                            let confirmed = self.confirm_serving();
                            if let Confirmed::Late(pass) = confirmed {
                                awaiting_rip_back |= self.ask_rip_back(pass);
                            }
                            if awaiting_rip_back || self.paused {
                                pending = Some(abs);
                                pending_late = late;
                            } else if self.next >= self.plan.len() {
                                let done = match confirmed {
                                    Confirmed::Done(pass) => Some(pass),
                                    _ => None,
                                };
                                return self.finish(link, abs, done).await;
                            } else {
                                self.serve(link, abs, late).await?;
                            }
                            self.save_cursor(false)?;
                            match confirmed {
                                Confirmed::Done(pass) => self.emit(KnitEvent::PassDone {
                                    pass,
                                    course: self.plan.course_of(pass),
                                }),
                                Confirmed::Late(_) | Confirmed::Nothing => {}
                            }
                        }
                        Request::Repeat { abs } => {
                            if pending != Some(abs) {
                                if let Some(s) = self.serving.filter(|s| s.abs == abs) {
                                    let msg = self.line_message(abs, s.pass);
                                    link.send(&msg).await.map_err(Stop::Lost)?;
                                }
                            }
                        }
                        Request::OutOfSequence { got, expected } => {
                            bad_requests += 1;
                            tracing::warn!(got, expected, "out-of-sequence line request");
                            if bad_requests > self.t.max_out_of_sequence {
                                let reason = format!(
                                    "the machine asked for line {got} while {expected} was due, \
                                 {bad_requests} times in a row; stopped at {}",
                                    self.describe(self.resume_point())
                                );
                                return Err(self.stop_safely(link, reason).await);
                            }
                            // Re-sending the current line makes the firmware repeat its request
                            // with the number it really wants.
                            if let Some(s) = self.serving {
                                let msg = self.line_message(s.abs, s.pass);
                                link.send(&msg).await.map_err(Stop::Lost)?;
                            }
                        }
                    }
                }
                Input::Device(DeviceMessage::IndState(s)) => {
                    if last_report != Some((s.position, s.direction)) {
                        last_report = Some((s.position, s.direction));
                        last_motion = Instant::now();
                    }
                    if s.err != err::OK {
                        tracing::warn!(err = s.err, state = s.fsm_state, "device reports an error");
                    }
                    if let Some(dir) = self.inside_range(&s) {
                        if pending.is_some() {
                            pending_late = true;
                        } else if let Some(sv) = self.serving.as_mut() {
                            match sv.inside_dir {
                                None => sv.inside_dir = Some(dir),
                                Some(d0) if d0 != dir => late_next = true,
                                Some(_) => {}
                            }
                        }
                    }
                }
                Input::Device(_) | Input::Nothing => {}
                Input::Command(cmd) => match cmd {
                    OperatorCommand::Cancel => return Err(self.cancel(link).await),
                    OperatorCommand::Pause => {
                        if !self.paused {
                            self.paused = true;
                            let pass = self.resume_point();
                            self.emit(KnitEvent::Paused { pass });
                            self.link_state(
                                LinkState::Paused,
                                format!(
                                    "paused: the machine gets no new line after {}",
                                    self.describe(pass)
                                ),
                            );
                        }
                    }
                    OperatorCommand::Resume | OperatorCommand::ConfirmResume => {
                        if cmd == OperatorCommand::Resume && self.paused {
                            self.paused = false;
                            self.emit(KnitEvent::Resumed {
                                pass: self.resume_point(),
                            });
                            self.link_state(LinkState::Knitting, "resumed".to_string());
                        }
                        awaiting_rip_back = false;
                        if !self.paused {
                            if let Some(abs) = pending.take() {
                                let late = std::mem::take(&mut pending_late);
                                if let Some(outcome) = self.serve(link, abs, late).await? {
                                    return Ok(outcome);
                                }
                                last_motion = Instant::now();
                                resend_gap = self.t.line_resend;
                                resend_at = Instant::now() + resend_gap;
                            }
                        }
                    }
                    OperatorCommand::Back { .. } | OperatorCommand::Jump { .. } => {
                        self.navigate(&cmd).await?;
                    }
                    OperatorCommand::Step => {}
                },
                Input::Timeout => {
                    let now = Instant::now();
                    if !self.paused && now >= last_motion + self.t.stall {
                        let pass = self.resume_point();
                        let reason = format!(
                            "the carriage has not moved for {} s during {}: jammed? Clear it, \
                             rip back the row if needed, and resume",
                            self.t.stall.as_secs_f32(),
                            self.describe(pass)
                        );
                        return Err(self.stop_safely(link, reason).await);
                    }
                    if now >= resend_at {
                        if let Some(s) = self.serving {
                            let msg = self.line_message(s.abs, s.pass);
                            link.send(&msg).await.map_err(Stop::Lost)?;
                        }
                        resend_gap = (resend_gap * 2).min(self.t.line_resend_max);
                        resend_at = now + resend_gap;
                    }
                }
            }
        }
    }

    /// The line out was knitted (the next one was requested).
    fn confirm_serving(&mut self) -> Confirmed {
        match self.serving.take() {
            None => Confirmed::Nothing,
            Some(s) if s.late => {
                // Knit it again on the next line: the row started with the previous pattern.
                self.next = s.pass;
                Confirmed::Late(s.pass)
            }
            Some(s) => Confirmed::Done(s.pass),
        }
    }

    /// Tells the operator a pass was spoiled by a late line; returns whether to wait for them.
    fn ask_rip_back(&self, pass: u32) -> bool {
        let message = format!(
            "{} started before its line reached the machine (host too slow): the row began with \
             the previous pattern. Rip it back; it is knitted again",
            self.describe(pass)
        );
        self.emit(KnitEvent::NeedsConfirmation {
            pass,
            course: self.plan.course_of(pass),
        });
        if self.auto_confirm {
            self.link_state(
                LinkState::Knitting,
                format!("{message} (confirmed by --yes)"),
            );
            false
        } else {
            self.link_state(LinkState::WaitingForOperator, message);
            true
        }
    }
}

enum Confirmed {
    Nothing,
    Done(u32),
    Late(u32),
}
