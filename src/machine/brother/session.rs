//! The course-by-course knitting session over the serial link: board reset, handshake, init,
//! operator confirmation on resume, carriage wait, reqStart, then serving line requests until
//! the lastLine row and the final blank pass. Reconnects after a disconnect and asks the
//! operator before resuming.
//!
//! A pass is *confirmed* when the device requests the next line after it and the device's own
//! report sequence shows its row arrived in time; the first pass not confirmed is saved
//! (fsync'd) in the cursor file after every confirmation, so a restart resumes exactly there.
//!
//! Lateness is judged from the order of the device's own messages, never from when the bytes
//! happen to be read: every cnfLine is followed by a reqInfo, whose cnfInfo (the *marker*) the
//! firmware emits right after it has taken the line. A report that shows the carriage inside
//! the working needles and comes before the marker of any copy sent was made before the
//! row reached the board; a second traversal before the next request means the row never got
//! there. Such a pass is flagged, the cursor stays on it and the operator is asked
//! ([`Question::LatePass`]). Recovery keeps the plan's pass directions: a pass is only ever
//! served when the carriage stands on the side it starts from, otherwise an empty
//! carriage-move row goes first.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

use tokio::sync::{broadcast, mpsc};
use tokio::time::Instant;

use super::board::{BoardOptions, ResetMethod};
use super::cursor::{Cursor, CursorWriter};
use super::error::DriverError;
use super::lines::{LineTracker, Request};
use super::link::{Link, LinkLost};
use super::message::{DeviceMessage, HostMessage, IndState};
use super::plan::JobPlan;
use super::protocol::{
    direction as protocol_direction, err, needle_under_selection, start_flags, FirmwareState,
    API_VERSION, LINE_FLAG_LAST,
};
use crate::knitmap::Direction;
use crate::machine::control::{KnitEvent, LinkState, OperatorCommand, Question};
use crate::machine::stream::NeedleStream;
use crate::text::printable;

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
    /// After quit, how long to let the firmware's loop apply it before reqInit (sent back to
    /// back, reqInit gets `EF`).
    pub quit_settle: Duration,
    /// Interval between reqStart retries, and how long to wait for cnfStart.
    pub start_retry: Duration,
    pub start: Duration,
    /// How long to wait for the carriage to pass a hall sensor (`None`: as long as it takes).
    pub carriage: Option<Duration>,
    /// A freshly reset board asks for line 0 right after cnfStart; without it within this
    /// long (and with the carriage still), the board is not fresh: the operator is asked for
    /// a power cycle.
    pub first_request: Duration,
    /// Re-send the current line when no next request came within this time and the carriage
    /// has not entered the needles; doubles up to `line_resend_max`.
    pub line_resend: Duration,
    pub line_resend_max: Duration,
    /// The carriage has not moved and no line was requested for this long while a line is
    /// out: treated as a jam, the job stops safely.
    pub stall: Duration,
    /// Interval between attempts to reopen a lost port, and when to give up.
    pub reconnect_interval: Duration,
    pub reconnect_give_up: Duration,
    /// How long to wait for the final blank pass (`None`: as long as it takes).
    pub final_pass: Option<Duration>,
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
            quit_settle: Duration::from_millis(50),
            start_retry: Duration::from_millis(500),
            start: Duration::from_secs(5),
            carriage: None,
            first_request: Duration::from_secs(3),
            line_resend: Duration::from_millis(250),
            line_resend_max: Duration::from_secs(2),
            stall: Duration::from_secs(600),
            reconnect_interval: Duration::from_secs(1),
            reconnect_give_up: Duration::from_secs(120),
            final_pass: None,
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
    /// Answer every question with the safe default (resume yes, late pass: re-knit, power
    /// cycle: go on) — `--yes`, automation, tests.
    pub auto_confirm: bool,
    pub timeouts: Timeouts,
    /// How the board is reset before the job.
    pub board: BoardOptions,
}

/// How a job that ran ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum KnitOutcome {
    /// Every pass was knitted, the lastLine row taken and the final blank pass made.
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
    /// The board has to be reset by hand (`text` says why); connect again once the operator
    /// says it was.
    PowerCycle(String),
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

/// What a line on the machine carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Row {
    Pass(u32),
    /// Nothing selected: the operator moves the carriage to the other side without knitting.
    Move,
    /// The blank lastLine row.
    Last,
}

/// The carriage's passes through the working needles, from the device's reports.
#[derive(Debug, Clone, Copy, Default)]
struct Track {
    inside: bool,
    entries: u32,
    exits: u32,
    /// It entered the needles before the row was on the board (no copy sent yet, or no
    /// copy's marker reported yet).
    entered_early: bool,
    /// The last report showed it leaving the needles (the firmware's request for the next
    /// line comes in the same loop pass as that report: the next message must be it).
    exit_unanswered: bool,
    /// That exit came after the row was on the board (every copy's marker reported before
    /// it): the firmware had the row, so no request means it did not take it (a corrupted
    /// copy) or its request got lost.
    exit_after_row: bool,
}

impl Track {
    /// Traversals made: a line request is itself the firmware's word that the carriage left
    /// the needles (with a report rate above one step it can come before the report showing
    /// it).
    fn traversals(&self) -> u32 {
        self.exits + u32::from(self.inside)
    }
}

/// The line out on the machine.
#[derive(Debug, Clone, Copy)]
struct LineOut {
    abs: u64,
    row: Row,
    copies: u32,
    /// Markers of this line's copies not yet reported.
    markers: u32,
    track: Track,
    /// The track as it was when the carriage first left the needles on this line.
    first_exit: Option<Track>,
    /// The last copy's marker came after the last report (a coarse report rate: the carriage
    /// may have entered the needles between that report and the next one).
    row_since_report: bool,
}

/// Line `n` answered again after an unexplained exit (see [`Session::answer_again`]): the
/// original line out, until the board's reply to the new answer tells which case it was.
#[derive(Debug, Clone, Copy)]
struct AnsweredAgain {
    original: LineOut,
    /// The original pass was already flagged late (the carriage had come back to its side).
    flagged: bool,
}

/// A late pass waiting for the operator's answer.
#[derive(Debug, Clone, Copy)]
struct Late {
    pass: u32,
    traversals: u32,
    /// The row was the host's (it may be kept); `false` when the carriage ran before any row.
    ours: bool,
}

/// Which side of the working needles the carriage stands on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Left,
    Right,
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
        board: job.board,
        commands,
        commands_open: true,
        events,
        next: resume,
        line: None,
        pre: Track::default(),
        pending: None,
        late: None,
        markers: VecDeque::with_capacity(16),
        side: None,
        paused: false,
        carriage_seen: false,
        final_wait: false,
        cancel_requested: false,
        last_motion: Instant::now(),
        last_report: None,
        answered_again: None,
        knitting_began: false,
    };
    let mut needs_confirm = resume > 0;
    let mut connected_before = false;
    let mut power_cycle = (s.board.reset == ResetMethod::PowerCycle).then(|| {
        "the board is reset by hand before the job: switch it off and on (unplug and replug \
         its USB cable), then confirm"
            .to_string()
    });
    loop {
        if let Some(text) = power_cycle.take() {
            match s.ask_power_cycle(text).await {
                Ok(()) => {}
                Err(Stop::Outcome(outcome)) => {
                    s.cursor.flush().await?;
                    return Ok(outcome);
                }
                Err(Stop::Fatal(e)) => return Err(e),
                Err(_) => {}
            }
            connected_before = true;
        }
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
            Err(Stop::PowerCycle(text)) => {
                s.lose_line();
                power_cycle = Some(text);
                needs_confirm = s.resume_point() > 0;
            }
            Err(Stop::Lost(lost)) => {
                // A link lost before the board knitted anything on it (say while the board
                // reset after a power cycle) leaves nothing to confirm that was not already.
                needs_confirm = needs_confirm || s.knitting_began || s.resume_point() > 0;
                s.lose_line();
                s.link_state(
                    LinkState::Disconnected,
                    format!(
                        "link to {} lost at pass {}: {}; reconnecting",
                        s.port,
                        s.resume_point(),
                        lost.detail
                    ),
                );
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
    board: BoardOptions,
    commands: mpsc::Receiver<OperatorCommand>,
    commands_open: bool,
    events: broadcast::Sender<KnitEvent>,
    /// The pass served on the next line.
    next: u32,
    line: Option<LineOut>,
    /// The carriage's traversals before the first line request.
    pre: Track,
    /// A line request not answered yet (paused, or a question open).
    pending: Option<u64>,
    late: Option<Late>,
    /// Lines whose marker (cnfInfo answer to the reqInfo after a copy) has not come back
    /// yet, oldest first, each with the link's reqInfo count before its marker.
    markers: VecDeque<(u64, u64)>,
    side: Option<Side>,
    paused: bool,
    /// The ready report (err 0 in init) came after the last cnfInit.
    carriage_seen: bool,
    /// The lastLine row is out: waiting for the final blank pass.
    final_wait: bool,
    /// A cancel came while reqInit was out.
    cancel_requested: bool,
    last_motion: Instant,
    last_report: Option<(u8, u8)>,
    /// A line answered again after an unexplained exit, until the board's reply.
    answered_again: Option<AnsweredAgain>,
    /// The board accepted reqStart on the current link: it may have selected rows since.
    knitting_began: bool,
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
        match self.line {
            Some(LineOut {
                row: Row::Pass(p), ..
            }) => p,
            _ => self.next,
        }
    }

    /// After a disconnect the line out is not confirmed: knit it again.
    fn lose_line(&mut self) {
        if let Some(LineOut {
            row: Row::Pass(p), ..
        }) = self.line.take()
        {
            self.next = p;
        }
        self.line = None;
        self.pending = None;
        self.late = None;
        self.final_wait = false;
        self.markers.clear();
        // Whether the board took the original line is not known: it is knitted again.
        self.answered_again = None;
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

    /// The next input: a message already decoded, else whatever comes first.
    async fn next_input(&mut self, link: &mut Link, deadline: Option<Instant>) -> Step<Input> {
        if let Some(msg) = link.pop() {
            return Ok(Input::Device(msg));
        }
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
    async fn next_command(&mut self, deadline: Option<Instant>) -> Option<OperatorCommand> {
        let wait = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(d).await,
                None => std::future::pending().await,
            }
        };
        tokio::pin!(wait);
        if self.commands_open {
            tokio::select! {
                cmd = self.commands.recv() => match cmd {
                    Some(cmd) => return Some(cmd),
                    None => self.commands_open = false,
                },
                _ = &mut wait => return None,
            }
        }
        // Nobody can answer: wait out the deadline, never for ever.
        if deadline.is_some() {
            wait.await;
        }
        None
    }

    fn question(&self, question: Question, pass: u32, traversals: u32, text: String) {
        self.emit(KnitEvent::Question {
            question,
            pass,
            course: self.plan.course_of(pass),
            traversals,
            text: text.clone(),
        });
        self.link_state(LinkState::WaitingForOperator, text);
    }

    /// Asks for a power cycle and waits for the operator's `step` (`--yes`: goes on at once,
    /// the reconnect loop waits for the port).
    async fn ask_power_cycle(&mut self, text: String) -> Step<()> {
        let pass = self.resume_point();
        self.question(Question::PowerCycle, pass, 0, text);
        if self.auto_confirm {
            return Ok(());
        }
        loop {
            match self.next_command(None).await {
                Some(OperatorCommand::Step | OperatorCommand::ConfirmResume) => return Ok(()),
                Some(OperatorCommand::Cancel) => {
                    let pass = self.resume_point();
                    self.save_cursor_now(false).await?;
                    self.emit(KnitEvent::Cancelled { pass });
                    return Err(Stop::Outcome(KnitOutcome::Cancelled { pass }));
                }
                Some(cmd) => self.offline_command(cmd).await?,
                None => return Ok(()),
            }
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
            while let Some(cmd) = self.next_command(Some(wake)).await {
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
            OperatorCommand::Step
            | OperatorCommand::ConfirmResume
            | OperatorCommand::Reknit
            | OperatorCommand::KeepPass
            | OperatorCommand::Cancel => {}
        }
        Ok(())
    }

    /// Back N courses / jump to a course. A line already out is knitted anyway (the firmware
    /// has it), so N counts back from the pass after it; the target is served on the next
    /// line request (after a carriage-move pass when the carriage is on the wrong side).
    async fn navigate(&mut self, cmd: &OperatorCommand) -> Step<()> {
        let on_machine = match self.line {
            Some(LineOut {
                row: Row::Pass(p), ..
            }) => Some(p),
            _ => None,
        };
        let from = on_machine.map_or(self.next, |p| p + 1);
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
        self.late = None;
        // A second answer in flight no longer decides anything: the target is served next
        // either way (a line passed over without a traversal is not confirmed).
        self.answered_again = None;
        self.save_cursor_now(false).await?;
        self.emit(KnitEvent::Moved {
            pass: target,
            course: self.plan.course_of(target),
            on_machine,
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
        self.side = None;
        self.pre = Track::default();
        self.markers.clear();
        self.knitting_began = false;
        self.reset_board(link).await?;
        self.handshake(link).await?;
        self.init(link).await?;
        if needs_confirm {
            self.confirm_resume(link).await?;
        }
        self.wait_for_carriage(link).await?;
        self.start(link).await?;
        self.knitting_began = true;
        self.knit(link).await
    }

    /// Pulses DTR and waits for the boot, so the job starts on a fresh board.
    async fn reset_board(&mut self, link: &mut Link) -> Step<()> {
        if self.board.reset != ResetMethod::Dtr {
            return Ok(());
        }
        self.link_state(
            LinkState::Connecting,
            format!(
                "resetting the board (DTR pulse), then {} ms for it to boot",
                self.board.boot.as_millis()
            ),
        );
        if let Err(e) = link.pulse_dtr(self.board.dtr_pulse).await {
            // A port that went away under us (a replug): open it again.
            return Err(Stop::Lost(LinkLost {
                detail: e.to_string(),
            }));
        }
        let boot_end = Instant::now() + self.board.boot;
        while let Some(cmd) = self.next_command(Some(boot_end)).await {
            self.command_before_knitting(link, cmd).await?;
        }
        link.discard_input();
        Ok(())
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
                        // Only API 6 is spoken: the reference host's "≥ 6" would knit a
                        // newer firmware's frames (or a corrupted cnfInfo's 255) as if they
                        // were API 6 ones.
                        if api != API_VERSION {
                            return Err(Stop::Fatal(DriverError::UnsupportedApi {
                                port: self.port.clone(),
                                api,
                            }));
                        }
                        let suffix = printable(&suffix);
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

    /// reqInit until cnfInit ok: `EF` means the board is not in wait-for-machine yet (quit is
    /// applied only after the firmware's current loop), so quit, let it settle, and retry.
    ///
    /// Each reqInit is followed by a reqInfo, and its answer is the cnfInit that comes before
    /// the cnfInfo answering that reqInfo (the *marker*). Until the marker comes, only the
    /// reqInfo is repeated, never quit and reqInit: a second round sent while the first one's
    /// answer is still on its way (a slow or loaded host) would put a board that had already
    /// gone ready back into init, and the first round's cnfInit ok and ready report would
    /// then make the driver send reqStart to a board in init (`EF`). With one round in flight
    /// at a time, every report after the marker describes the board as the last reqInit left
    /// it.
    async fn request_init(&mut self, link: &mut Link, within: Duration) -> Step<Option<u8>> {
        let machine = self.plan.spec.code;
        let started = Instant::now();
        loop {
            link.send(&HostMessage::Quit).await.map_err(Stop::Lost)?;
            let settle = Instant::now() + self.t.quit_settle;
            while Instant::now() < settle {
                match self.next_input(link, Some(settle)).await? {
                    Input::Command(cmd) => self.command_during_init(cmd).await?,
                    Input::Timeout => break,
                    _ => {}
                }
            }
            link.send(&HostMessage::ReqInit { machine })
                .await
                .map_err(Stop::Lost)?;
            let sent_before_marker = link.infos_sent();
            link.send(&HostMessage::ReqInfo).await.map_err(Stop::Lost)?;
            // Within one round every cnfInit answers this round's reqInit: the previous
            // round ended with its own marker, which the firmware sent after its cnfInit.
            let mut answer = None;
            let mut retry = Instant::now() + self.t.handshake_retry;
            loop {
                match self.next_input(link, Some(retry)).await? {
                    Input::Device(DeviceMessage::CnfInit { err }) => answer = Some(err),
                    Input::Device(DeviceMessage::CnfInfo { .. })
                        if link.infos_taken() > sent_before_marker =>
                    {
                        match answer {
                            Some(err::OK) => {
                                // Only reports from now on say where the carriage is.
                                self.carriage_seen = false;
                                return Ok(Some(err::OK));
                            }
                            Some(err::WRONG_MACHINE_STATE) => {
                                tracing::debug!("cnfInit EF: the board has not left its state yet");
                                break;
                            }
                            Some(err) => return Ok(Some(err)),
                            None => {
                                tracing::debug!("reqInit not answered (lost?): sent again");
                                break;
                            }
                        }
                    }
                    Input::Command(cmd) => self.command_during_init(cmd).await?,
                    Input::Timeout => {
                        if started.elapsed() >= within {
                            return Ok(None);
                        }
                        // No marker yet: ask again without touching the board's state.
                        link.send(&HostMessage::ReqInfo).await.map_err(Stop::Lost)?;
                        retry = Instant::now() + self.t.handshake_retry;
                    }
                    Input::Device(_) | Input::Nothing => {}
                }
            }
            if started.elapsed() >= within {
                return Ok(None);
            }
        }
    }

    /// A command while reqInit is out: a cancel waits until the init is answered.
    async fn command_during_init(&mut self, cmd: OperatorCommand) -> Step<()> {
        if cmd == OperatorCommand::Cancel {
            self.cancel_requested = true;
            return Ok(());
        }
        self.offline_command(cmd).await
    }

    async fn init(&mut self, link: &mut Link) -> Step<()> {
        let machine = self.plan.spec.code;
        let started = Instant::now();
        let answer = self.request_init(link, self.t.init).await?;
        if std::mem::take(&mut self.cancel_requested) {
            return Err(self.cancel(link).await);
        }
        match answer {
            Some(err::OK) => {
                self.link_state(
                    LinkState::WaitingForCarriage,
                    "machine initialised: move the carriage across a turn mark (hall sensor)"
                        .to_string(),
                );
                Ok(())
            }
            Some(err) => Err(Stop::Fatal(DriverError::InitRefused { machine, err })),
            None => Err(Stop::Fatal(DriverError::InitTimeout {
                waited_ms: started.elapsed().as_millis() as u64,
            })),
        }
    }

    /// A report that the board is ready: err 0 while in init or ready, after our cnfInit.
    fn on_ready_report(&mut self, s: &IndState) {
        let init_or_ready =
            s.fsm_state == FirmwareState::Init as u8 || s.fsm_state == FirmwareState::Ready as u8;
        if s.err == err::OK && init_or_ready {
            self.carriage_seen = true;
            self.update_side(s);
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
                    Input::Device(DeviceMessage::IndState(s)) => self.on_ready_report(&s),
                    _ => {}
                }
            }
        }
    }

    async fn wait_for_carriage(&mut self, link: &mut Link) -> Step<()> {
        let deadline = self.t.carriage.map(|d| Instant::now() + d);
        while !self.carriage_seen {
            match self.next_input(link, deadline).await? {
                Input::Device(DeviceMessage::IndState(s)) => self.on_ready_report(&s),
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
                    // Not ready yet (the state change is applied after the firmware's loop).
                    Input::Device(DeviceMessage::CnfStart {
                        err: err::WRONG_MACHINE_STATE,
                    }) => break,
                    Input::Device(DeviceMessage::CnfStart { err }) => {
                        return Err(Stop::Fatal(DriverError::StartRefused { start, stop, err }));
                    }
                    Input::Device(DeviceMessage::IndState(s)) => self.update_side(&s),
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

    /// Cancel: quit (the machine stops selecting), then reqInit until it is accepted so the
    /// board is left initialised.
    async fn cancel(&mut self, link: &mut Link) -> Stop {
        let pass = self.resume_point();
        let within = self.t.init.min(Duration::from_secs(2));
        // Commands during the cancel are not acted on.
        let commands_open = std::mem::replace(&mut self.commands_open, false);
        let init = self.request_init(link, within).await;
        self.commands_open = commands_open;
        match init {
            Ok(Some(err::OK)) => {}
            Ok(Some(e)) => tracing::warn!(err = e, "reqInit after cancel refused"),
            Ok(None) => tracing::warn!("no cnfInit ok after cancel: the board is left as is"),
            Err(_) => tracing::warn!("link lost while cancelling"),
        }
        self.lose_line();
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
        self.lose_line();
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

    /// Which side of the working needles the carriage is on, from a report.
    fn update_side(&mut self, s: &IndState) {
        if let Some(needle) = needle_under_selection(s.position, s.direction, s.carriage) {
            if needle < i32::from(self.plan.start_needle) {
                self.side = Some(Side::Left);
            } else if needle > i32::from(self.plan.stop_needle) {
                self.side = Some(Side::Right);
            }
        }
    }

    /// The direction of the carriage's next traversal, if known.
    fn next_traversal(&self) -> Option<Direction> {
        match self.side? {
            Side::Left => Some(Direction::Right),
            Side::Right => Some(Direction::Left),
        }
    }

    /// Sends one copy of the line out, then the reqInfo whose cnfInfo marks it in the
    /// device's output.
    async fn send_copy(&mut self, link: &mut Link) -> Step<()> {
        let Some(l) = self.line.as_mut() else {
            return Ok(());
        };
        let (abs, row) = (l.abs, l.row);
        l.copies += 1;
        l.markers += 1;
        let line = abs as u8;
        // The marker goes in the same write: the board takes the row and answers the reqInfo
        // in one go, before the carriage can move on.
        let (flags, data) = match row {
            Row::Pass(p) => (0, &self.plan.lines[p as usize]),
            Row::Move => (0, &self.plan.blank),
            Row::Last => (LINE_FLAG_LAST, &self.plan.blank),
        };
        let sent_before = link.infos_sent();
        link.send_line(line, flags, data, true)
            .await
            .map_err(Stop::Lost)?;
        self.markers.push_back((abs, sent_before));
        Ok(())
    }

    /// Answers line `abs`: the next pass if the carriage is on its side, else a carriage-move
    /// row; the lastLine row after the last pass.
    async fn serve(&mut self, link: &mut Link, abs: u64) -> Step<()> {
        let row = if self.next >= self.plan.len() {
            Row::Last
        } else {
            let wanted = self.plan.passes[self.next as usize].direction;
            match self.next_traversal() {
                Some(d) if d != wanted => Row::Move,
                _ => Row::Pass(self.next),
            }
        };
        match row {
            Row::Pass(p) => self.next = p + 1,
            // A second answer is announced once the board shows it took it (`on_marker`).
            Row::Move if self.answered_again.is_none() => self.announce_move(),
            Row::Move => {}
            Row::Last => {
                self.final_wait = true;
            }
        }
        let track = std::mem::take(&mut self.pre);
        self.line = Some(LineOut {
            abs,
            row,
            copies: 0,
            markers: 0,
            track: Track {
                // Carried over: traversals that began before this line was even requested.
                exit_unanswered: false,
                exit_after_row: false,
                ..track
            },
            first_exit: None,
            row_since_report: false,
        });
        self.send_copy(link).await?;
        if row == Row::Last {
            self.save_cursor_now(true).await?;
            let pass = self.plan.len();
            self.question(
                Question::FinalPass,
                pass,
                0,
                format!(
                    "all {} passes are knitted: move the carriage across once more without \
                     knitting (slip/part setting, or the yarn out) so the board ends the job",
                    self.plan.len()
                ),
            );
        }
        Ok(())
    }

    fn announce_move(&self) {
        let to = if self.side == Some(Side::Left) {
            "right"
        } else {
            "left"
        };
        self.link_state(
            LinkState::Knitting,
            format!(
                "{} starts from the other side: move the carriage to the {to} without knitting \
                 (slip/part setting, or the yarn out of the feeder); nothing is selected on \
                 this pass",
                self.describe(self.next)
            ),
        );
    }

    /// The carriage left the needles after the row was on the board (every copy's marker
    /// came before that exit report) and the board did not ask for the next line in the same
    /// breath. Either it never took the row — a corrupted copy, whose data the firmware
    /// copied into its buffer before the CRC check, was knitted — or it took it and its
    /// request got lost on the way. Only the board can tell, and only a cnfLine makes the
    /// firmware speak, so line n — the number it last asked for, nothing else — is answered
    /// again as if newly requested: a carriage-move row when the carriage stands on the far
    /// side of the pass's start, else (the operator is asked first) the pass's own row.
    ///
    /// This cannot replace a row the board is about to knit: a firmware that took the row
    /// asks for the next line in the loop pass of that exit report, so without the request
    /// its request is still out and no row of ours waits in its buffer (a lost request: the
    /// buffer holds the row already knitted). The board's reply tells the case:
    /// - it had taken the original line: it answers the copy's (for it, wrong) number with a
    ///   request for the next line before the copy's marker ([`Session::on_new_request`]);
    /// - it had not: it takes the new answer silently, so the marker comes first
    ///   ([`Session::on_marker`]) and the pass is flagged late.
    async fn answer_again(&mut self, link: &mut Link) -> Step<()> {
        let Some(l) = self.line else {
            return Ok(());
        };
        match l.row {
            Row::Pass(p) => {
                let wanted = self.plan.passes[p as usize].direction;
                let on_its_side = self.next_traversal() == Some(wanted);
                tracing::info!(
                    pass = p,
                    traversals = l.track.traversals(),
                    "no line request after the carriage left the needles: answering line {} \
                     again",
                    l.abs
                );
                self.line = None;
                self.pending = Some(l.abs);
                self.next = p;
                self.pre = Track {
                    inside: l.track.inside,
                    ..Track::default()
                };
                self.answered_again = Some(AnsweredAgain {
                    original: l,
                    flagged: on_its_side,
                });
                if on_its_side {
                    // Back on the pass's side after passes without a request: whichever case
                    // it is, those rows are spoiled, and the row again would have the operator
                    // knit on top of them at the beep. Ask first; the answer serves it.
                    self.flag_late(Late {
                        pass: p,
                        traversals: l.track.traversals(),
                        ours: false,
                    });
                }
                self.serve_pending(link).await
            }
            // Nothing to judge: the same row again (a copy the board has changes nothing).
            Row::Move => self.send_copy(link).await,
            // After lastLine the board asks for nothing.
            Row::Last => Ok(()),
        }
    }

    /// A new line request: judge the line it completes, then answer it (or hold it).
    async fn on_new_request(&mut self, link: &mut Link, abs: u64) -> Step<()> {
        let mut completed = self.line.take();
        let current = completed.map_or(self.pre, |l| l.track);
        self.pre = Track::default();
        if current.inside {
            // The request came before the report showing the carriage out (a report rate
            // above one step): it left on the side it was heading for.
            if let Some((_, dir)) = self.last_report {
                if dir == protocol_direction::RIGHT {
                    self.side = Some(Side::Right);
                } else if dir == protocol_direction::LEFT {
                    self.side = Some(Side::Left);
                }
            }
        }
        let mut track = current;
        let mut judge = true;
        let mut restore_next = false;
        if let Some(again) = self.answered_again.take() {
            // The board asked for the next line before it reported the second answer: it had
            // taken the original line, and this is the request that got lost (or came late).
            let original = again.original;
            let first = original.first_exit.unwrap_or(original.track);
            let extra_entries = original.track.entries - first.entries + current.entries;
            if extra_entries > 0 || current.inside {
                // Passes after the first exit were made without the next line's row.
                self.pre = Track {
                    inside: current.inside,
                    entries: extra_entries,
                    exits: original.track.exits - first.exits + current.exits,
                    entered_early: true,
                    exit_unanswered: false,
                    exit_after_row: false,
                };
            }
            track = first;
            completed = Some(original);
            judge = !again.flagged;
            restore_next = true;
            if let (true, Row::Pass(p)) = (again.flagged, original.row) {
                // Already flagged and being ripped back: knitted again on this line.
                self.next = p;
            }
        }
        let late_traversals = |t: &Track| {
            (t.entered_early || t.entries >= 2 || t.traversals() >= 2)
                .then_some(t.traversals().max(1))
        };
        match completed.map(|l| l.row) {
            Some(Row::Pass(p)) if judge => {
                if track.entries == 0 && !track.inside {
                    // Asked for the next line without a traversal: the board had taken an
                    // earlier copy and knitted nothing of this one (it only replaced the row).
                    tracing::warn!(pass = p, "a line was passed over without a traversal");
                    if self.next == p + 1 {
                        self.next = p;
                    }
                } else {
                    match late_traversals(&track) {
                        None => {
                            if restore_next {
                                self.next = p + 1;
                            }
                            self.confirm(p)?;
                        }
                        Some(traversals) => self.flag_late(Late {
                            pass: p,
                            traversals,
                            ours: true,
                        }),
                    }
                }
            }
            Some(_) => {}
            // The carriage ran before the first request: those rows were not ours.
            None if track.entries > 0 => self.flag_late(Late {
                pass: self.next,
                traversals: track.traversals().max(1),
                ours: false,
            }),
            None => {}
        }
        if let Some(p) = self.pending.replace(abs) {
            tracing::debug!(held = p, now = abs, "the board moved on from a held line");
        }
        self.save_cursor(false)?;
        self.serve_pending(link).await
    }

    /// Serves the held request unless paused or a question is open.
    async fn serve_pending(&mut self, link: &mut Link) -> Step<()> {
        if self.paused || self.late.is_some() {
            return Ok(());
        }
        if let Some(abs) = self.pending.take() {
            self.serve(link, abs).await?;
        }
        Ok(())
    }

    fn confirm(&mut self, pass: u32) -> Step<()> {
        self.save_cursor(false)?;
        self.emit(KnitEvent::PassDone {
            pass,
            course: self.plan.course_of(pass),
        });
        Ok(())
    }

    /// The cursor stays on the pass; the operator is asked (with `--yes`: re-knit).
    fn flag_late(&mut self, late: Late) {
        self.next = late.pass;
        let what = if late.ours {
            "its row reached the board after the carriage had entered the needles"
        } else {
            "the board did not take its row before the carriage ran (a corrupted or late \
             copy, or the carriage moved before the beep)"
        };
        let text = format!(
            "{}: {what} ({} carriage pass{} without the right row). Rip back {}, then answer \
             reknit{}",
            self.describe(late.pass),
            late.traversals,
            if late.traversals == 1 { "" } else { "es" },
            if late.traversals == 1 {
                "that row".to_string()
            } else {
                format!("those {} rows", late.traversals)
            },
            if late.ours && late.traversals == 1 {
                " (or keep to leave it as knitted)"
            } else {
                ""
            }
        );
        tracing::warn!("{text}");
        self.question(Question::LatePass, late.pass, late.traversals, text);
        if self.auto_confirm {
            self.link_state(
                LinkState::Knitting,
                format!("{} is knitted again (--yes)", self.describe(late.pass)),
            );
        } else {
            self.late = Some(late);
        }
    }

    /// The carriage's passes over the needles, from a report.
    fn on_report(&mut self, s: &IndState) {
        if self.last_report != Some((s.position, s.direction)) {
            self.last_report = Some((s.position, s.direction));
            self.last_motion = Instant::now();
        }
        if s.err != err::OK {
            tracing::warn!(err = s.err, state = s.fsm_state, "device reports an error");
        }
        self.update_side(s);
        // The row is on the board once the marker of any copy came back. A later copy still
        // in flight (a re-send racing the carriage's start, a doubled request) changes
        // nothing then: it carries the same row, and a copy the board did not take shows as
        // a pass without a line request after it (`exit_unexplained`).
        let (row_pending, row_since_report) = match self.line.as_mut() {
            Some(l) => (
                l.copies == 0 || l.markers == l.copies,
                std::mem::take(&mut l.row_since_report),
            ),
            None => (true, false),
        };
        let track = match self.line.as_mut() {
            Some(l) => &mut l.track,
            None => &mut self.pre,
        };
        track.exit_unanswered = false;
        let Some(needle) = needle_under_selection(s.position, s.direction, s.carriage) else {
            return;
        };
        let (lo, hi) = (
            i32::from(self.plan.start_needle),
            i32::from(self.plan.stop_needle),
        );
        let margin = i32::from(self.plan.spec.end_of_line_margin);
        let inside = needle >= lo && needle <= hi;
        let beyond = needle < lo - margin || needle > hi + margin;
        if inside && !track.inside {
            track.inside = true;
            track.entries += 1;
            // How far in the carriage already is: with one report per step the first report
            // inside is at the edge; deeper means it entered between two reports, and if the
            // row arrived between them too, it may have entered first.
            let depth = if s.direction == protocol_direction::RIGHT {
                needle - lo
            } else {
                hi - needle
            };
            if row_pending || (row_since_report && depth > 0) {
                track.entered_early = true;
            }
        } else if beyond && track.inside {
            track.inside = false;
            track.exits += 1;
            track.exit_unanswered = true;
            track.exit_after_row = !row_pending;
            let snapshot = *track;
            if let Some(l) = self.line.as_mut() {
                l.first_exit.get_or_insert(snapshot);
            }
        }
    }

    /// A cnfInfo: the markers it proves (the board has processed everything sent before their
    /// reqInfo). Counting answers, not popping one per cnfInfo, keeps a stale answer (to a
    /// handshake or init reqInfo) from passing for a line's marker.
    fn on_info(&mut self, infos_taken: u64) {
        while let Some(&(abs, sent_before)) = self.markers.front() {
            if sent_before >= infos_taken {
                break;
            }
            self.markers.pop_front();
            self.on_marker(abs);
        }
    }

    /// The marker of a copy of line `abs`: the board has taken (or refused) that copy.
    fn on_marker(&mut self, abs: u64) {
        let Some(l) = self.line.as_mut().filter(|l| l.abs == abs) else {
            return;
        };
        l.markers = l.markers.saturating_sub(1);
        if l.copies - l.markers == 1 {
            // The first copy's marker: the row is on the board from here.
            l.row_since_report = true;
        }
        let row = l.row;
        if let Some(again) = self.answered_again.take() {
            // No request for the next line came first: the board took the second answer, so
            // it had not taken the original row, and the carriage's passes knitted whatever
            // its buffer held.
            if let (false, Row::Pass(p)) = (again.flagged, again.original.row) {
                self.flag_late(Late {
                    pass: p,
                    traversals: again.original.track.traversals().max(1),
                    ours: false,
                });
            }
            if row == Row::Move {
                self.announce_move();
            }
        }
    }

    /// An exit report after the row was on the board, with no line request after it.
    fn exit_unexplained(&self) -> bool {
        self.line.is_some_and(|l| {
            l.row != Row::Last && l.track.exit_unanswered && l.track.exit_after_row
        })
    }

    /// Is an identical copy of the line out due when the re-send timer fires? Before the
    /// carriage entered (a lost copy), and when it left before the row reached the board and
    /// waits outside with nothing asked for since (the copy may have been lost too). A copy
    /// of the line last requested never harms: a board that has it copies the same row again.
    fn resend_due(&self) -> bool {
        self.line.is_some_and(|l| {
            l.track.entries == 0
                || (l.markers == 0
                    && !l.track.inside
                    && l.track.exits > 0
                    && !l.track.exit_after_row
                    && l.row != Row::Last)
        })
    }

    /// The final blank pass is done when the board's reports show it (or left knit).
    fn final_pass_done(&self, s: &IndState) -> bool {
        let left_knit =
            s.fsm_state == FirmwareState::Init as u8 || s.fsm_state == FirmwareState::Ready as u8;
        let traversed = self
            .line
            .is_some_and(|l| l.row == Row::Last && l.track.exits >= 1 && !l.track.entered_early);
        left_knit || traversed
    }

    async fn finish(&mut self, how: &str) -> Step<KnitOutcome> {
        self.line = None;
        self.final_wait = false;
        self.emit(KnitEvent::Finished);
        self.link_state(
            LinkState::Disconnected,
            format!("job finished: {} passes knitted; {how}", self.plan.len()),
        );
        Ok(KnitOutcome::Finished)
    }

    async fn knit(&mut self, link: &mut Link) -> Step<KnitOutcome> {
        let mut tracker = LineTracker::new();
        let mut resend_gap = self.t.line_resend;
        let mut resend_at = Instant::now() + resend_gap;
        let mut bad_requests = 0u32;
        let started = Instant::now();
        let final_deadline = |s: &Session| {
            s.t.final_pass
                .filter(|_| s.final_wait)
                .map(|d| Instant::now() + d)
        };
        let mut final_by: Option<Instant> = None;
        self.last_motion = Instant::now();

        loop {
            if self.final_wait && final_by.is_none() {
                final_by = final_deadline(self);
            }
            let waiting_answer = self.late.is_some() || self.paused;
            let mut deadline: Option<Instant> = None;
            let mut at = |t: Instant| deadline = Some(deadline.map_or(t, |d: Instant| d.min(t)));
            if (self.resend_due() || self.exit_unexplained()) && !waiting_answer {
                at(resend_at);
            }
            if self.line.is_some() && !waiting_answer && !self.final_wait {
                at(self.last_motion + self.t.stall);
            }
            if tracker.last().is_none() && self.pre.entries == 0 {
                at(started + self.t.first_request);
            }
            if let Some(f) = final_by {
                at(f);
            }
            match self.next_input(link, deadline).await? {
                Input::Device(DeviceMessage::ReqLine { line, .. }) => {
                    match tracker.classify(line) {
                        Request::New { abs } => {
                            bad_requests = 0;
                            self.last_motion = Instant::now();
                            resend_gap = self.t.line_resend;
                            resend_at = Instant::now() + resend_gap;
                            // Everything the device said before this request was handled
                            // already (messages come in the device's order).
                            self.on_new_request(link, abs).await?;
                        }
                        Request::Repeat { abs } => match self.line {
                            // The board asks again before the carriage went in (it got a
                            // copy with a wrong number, or the request was doubled): a copy
                            // of the line it asks for. After the carriage went in, a repeat
                            // is a stale duplicate: the exit reports tell what happened.
                            Some(l) if l.abs == abs && l.track.entries == 0 => {
                                self.send_copy(link).await?
                            }
                            _ => tracing::debug!(line, "repeated line request ignored"),
                        },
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
                            // Device messages carry no CRC: a mangled request. Re-sending the
                            // line last validly requested (the board still holds it) makes the
                            // firmware repeat its request with the number it really wants.
                            link.drain().map_err(Stop::Lost)?;
                            if !link.has_queued() && self.line.is_some() {
                                self.send_copy(link).await?;
                            }
                        }
                    }
                }
                Input::Device(DeviceMessage::IndState(s)) => {
                    // The firmware requests the next line in the loop pass of the report that
                    // shows the carriage past the margin; another report first means it did
                    // not.
                    let unexplained = self.exit_unexplained();
                    self.on_report(&s);
                    if self.final_wait && self.final_pass_done(&s) {
                        return self.finish("the board ended the job").await;
                    }
                    if unexplained && !waiting_answer {
                        self.answer_again(link).await?;
                        resend_gap = self.t.line_resend;
                        resend_at = Instant::now() + resend_gap;
                    } else if self.exit_unexplained() {
                        // The carriage may stop right there: decide on the timer.
                        resend_gap = self.t.line_resend;
                        resend_at = Instant::now() + resend_gap;
                    }
                }
                Input::Device(DeviceMessage::CnfInfo { .. }) => self.on_info(link.infos_taken()),
                Input::Device(_) | Input::Nothing => {}
                Input::Command(cmd) => {
                    if let Some(outcome) = self.knit_command(link, cmd).await? {
                        return Ok(outcome);
                    }
                }
                Input::Timeout => {
                    let now = Instant::now();
                    if final_by.is_some_and(|f| now >= f) {
                        tracing::warn!("no final blank pass reported in time");
                        return self
                            .finish("the final blank pass was not reported in time")
                            .await;
                    }
                    if tracker.last().is_none()
                        && self.pre.entries == 0
                        && now >= started + self.t.first_request
                    {
                        let _ = link.send(&HostMessage::Quit).await;
                        return Err(Stop::PowerCycle(format!(
                            "the board did not ask for the first row within {} s after start: \
                             it was not reset (a board that does not reset on DTR, or reset = \
                             none). Switch it off and on (unplug and replug its USB cable), \
                             then confirm",
                            self.t.first_request.as_secs_f32()
                        )));
                    }
                    let waiting_answer = self.late.is_some() || self.paused;
                    if self.line.is_some()
                        && !waiting_answer
                        && !self.final_wait
                        && now >= self.last_motion + self.t.stall
                    {
                        let pass = self.resume_point();
                        let reason = format!(
                            "the carriage has not moved for {} s during {}: jammed? Clear it, \
                             rip back the row if needed, and resume",
                            self.t.stall.as_secs_f32(),
                            self.describe(pass)
                        );
                        return Err(self.stop_safely(link, reason).await);
                    }
                    if now >= resend_at && !waiting_answer {
                        // Drain and judge everything readable before any re-send.
                        link.drain().map_err(Stop::Lost)?;
                        if link.has_queued() {
                            // Judge those first; the timer fires again right after.
                            resend_at = now;
                        } else {
                            if self.exit_unexplained() {
                                self.answer_again(link).await?;
                            } else if self.resend_due() {
                                self.send_copy(link).await?;
                            }
                            resend_gap = (resend_gap * 2).min(self.t.line_resend_max);
                            resend_at = now + resend_gap;
                        }
                    }
                }
            }
        }
    }

    /// An operator command while knitting.
    async fn knit_command(
        &mut self,
        link: &mut Link,
        cmd: OperatorCommand,
    ) -> Step<Option<KnitOutcome>> {
        match cmd {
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
            OperatorCommand::Resume => {
                if self.paused {
                    self.paused = false;
                    self.emit(KnitEvent::Resumed {
                        pass: self.resume_point(),
                    });
                    self.link_state(LinkState::Knitting, "resumed".to_string());
                }
                self.serve_pending(link).await?;
            }
            OperatorCommand::Reknit | OperatorCommand::ConfirmResume => {
                if let Some(late) = self.late.take() {
                    self.link_state(
                        self.current_state(),
                        format!("{} is knitted again", self.describe(late.pass)),
                    );
                }
                self.serve_pending(link).await?;
            }
            OperatorCommand::KeepPass => match self.late {
                Some(late) if late.ours && late.traversals == 1 => {
                    self.late = None;
                    self.next = late.pass + 1;
                    self.confirm(late.pass)?;
                    self.link_state(
                        self.current_state(),
                        format!("{} kept as knitted", self.describe(late.pass)),
                    );
                    self.serve_pending(link).await?;
                }
                Some(late) => self.link_state(
                    LinkState::WaitingForOperator,
                    format!(
                        "{} cannot be kept ({} carriage passes without its row): rip back and \
                         answer reknit",
                        self.describe(late.pass),
                        late.traversals
                    ),
                ),
                None => {}
            },
            OperatorCommand::Back { .. } | OperatorCommand::Jump { .. } => {
                self.navigate(&cmd).await?;
                self.serve_pending(link).await?;
            }
            OperatorCommand::Step => {
                if self.final_wait {
                    return self
                        .finish("the operator reported the final pass")
                        .await
                        .map(Some);
                }
            }
        }
        Ok(None)
    }
}
