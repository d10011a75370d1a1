//! Planning in a child process, so that no design can take the service down.
//!
//! A design is planned by `knitd plan-worker`, a child of the daemon with its own memory and
//! time limits. Whatever happens to it — a panic, an allocation failure (abort), a stack
//! overflow (SIGSEGV), the kernel's OOM killer, a design that runs for ever — only that child
//! dies; the daemon, its other planning jobs and every knitting session go on, and the job fails
//! with a sentence saying what happened. Cancelling a planning job kills its child.
//!
//! The two sides talk over the child's stdout, one JSON object per line ([`WorkerMessage`]):
//! progress while planning, then exactly one `planned` or `failed`. The child's stderr (its
//! log) is forwarded to the daemon's log and its tail kept for the crash message. Both sides
//! live in this module so the protocol has one definition.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::pipeline::{self, PlanConfig};
use crate::progress::Progress;

use super::planning::{PlanFailure, PlanOutcome, Planner};
use crate::text::bounded;

/// The hidden subcommand the daemon runs its planning children with.
pub const WORKER_COMMAND: &str = "plan-worker";

/// The longest line either side accepts on the protocol pipe (a `planned` message lists every
/// output file; nothing legitimate comes near this).
const MAX_LINE_BYTES: usize = 1 << 20;

/// How much of the child's stderr is kept for the message when it crashes.
const STDERR_TAIL_BYTES: usize = 2048;

/// How often the parent looks at the cancel flag and the clock while a child runs.
const TICK: Duration = Duration::from_millis(100);

/// One line on the worker's stdout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum WorkerMessage {
    Stage {
        name: String,
        total: u64,
    },
    Advance {
        done: u64,
    },
    Finish {
        name: String,
        seconds: f64,
    },
    Planned {
        outputs: Vec<PathBuf>,
        dat: Option<PathBuf>,
    },
    Failed {
        message: String,
        help: Option<String>,
    },
}

/// Limits of one planning child.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanLimits {
    /// Address space the child may use (RLIMIT_AS), and the budget a design's estimated memory
    /// is checked against before planning starts.
    pub memory_bytes: u64,
    /// Wall-clock time after which the child is killed.
    pub time: Duration,
}

/// The real planner of the service: one `knitd plan-worker` child per job.
#[derive(Debug, Clone)]
pub struct ChildPlanner {
    /// The knitd binary (the daemon's own executable).
    pub exe: PathBuf,
    /// The site's pattern library and machine profiles (`[planning] patterns/machines`);
    /// `None`: the bundled ones.
    pub patterns: Option<PathBuf>,
    pub machines: Option<PathBuf>,
    pub limits: PlanLimits,
}

/// How a child run ended, before it is put into words.
enum Ending {
    /// The child said `planned` or `failed`.
    Said(Result<PlanOutcome, PlanFailure>),
    Cancelled,
    TimedOut,
    /// The child exited without saying how it went.
    Silent(ExitStatus),
}

impl Planner for ChildPlanner {
    fn plan(
        &self,
        design_dir: &Path,
        out_dir: &Path,
        progress: &dyn Progress,
    ) -> Result<PlanOutcome, PlanFailure> {
        let mut command = Command::new(&self.exe);
        command
            .arg(WORKER_COMMAND)
            .arg(design_dir)
            .arg("--out")
            .arg(out_dir)
            .arg("--memory-limit-bytes")
            .arg(self.limits.memory_bytes.to_string())
            .arg("--parent-pid")
            .arg(std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if let Some(p) = &self.patterns {
            command.arg("--patterns").arg(p);
        }
        if let Some(m) = &self.machines {
            command.arg("--machines").arg(m);
        }
        let mut child = command.spawn().map_err(|e| {
            PlanFailure::new(
                format!(
                    "cannot start the planning process {}: {e}",
                    self.exe.display()
                ),
                Some("check that the knitd binary is installed and executable".into()),
            )
        })?;
        let ending = supervise(&mut child, self.limits.time, progress);
        let stderr_tail = ending.1;
        match ending.0 {
            Ending::Said(result) => result,
            Ending::Cancelled => Err(PlanFailure::cancelled()),
            Ending::TimedOut => Err(PlanFailure::new(
                format!(
                    "planning took longer than its limit of {} s and was stopped",
                    self.limits.time.as_secs()
                ),
                Some(
                    "raise [planning] time_limit_seconds in the service config, or make the design \
                     smaller (fewer triangles, larger stitches, fewer poses)"
                        .into(),
                ),
            )),
            Ending::Silent(status) => Err(crash_failure(status, &stderr_tail, &self.limits)),
        }
    }
}

/// Reads the child's messages until it ends, enforcing the time limit and the cancel flag.
/// Returns how it ended and the tail of its stderr.
///
/// The pipes are read on threads of their own that this function does not wait for: if
/// something the child started kept a pipe open after the child died, planning would
/// otherwise never end.
fn supervise(child: &mut Child, limit: Duration, progress: &dyn Progress) -> (Ending, String) {
    let pid = child.id();
    let (tx, rx) = mpsc::channel::<Option<WorkerMessage>>();
    if let Some(stdout) = child.stdout.take() {
        std::thread::spawn(move || read_messages(stdout, tx));
    }
    let (tail_tx, tail_rx) = mpsc::channel::<String>();
    if let Some(stderr) = child.stderr.take() {
        std::thread::spawn(move || {
            let _ = tail_tx.send(forward_stderr(stderr, pid));
        });
    }
    let started = Instant::now();
    let mut said = None;
    let mut stopped = None;
    // Once the child has exited, what it wrote is read until the pipe ends or this passes.
    let mut exited_at: Option<Instant> = None;
    let status = loop {
        let message = match rx.recv_timeout(TICK) {
            Ok(Some(message)) => Some(message),
            Ok(None) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                // stdout is closed: the child is exiting.
                break child.wait();
            }
            Err(mpsc::RecvTimeoutError::Timeout) => None,
        };
        match message {
            Some(WorkerMessage::Stage { name, total }) => progress.stage(&name, total),
            Some(WorkerMessage::Advance { done }) => progress.advance(done),
            Some(WorkerMessage::Finish { name, seconds }) => progress.finish_stage(&name, seconds),
            Some(WorkerMessage::Planned { outputs, dat }) => {
                said = Some(Ok(PlanOutcome { outputs, dat }))
            }
            Some(WorkerMessage::Failed { message, help }) => {
                said = Some(Err(PlanFailure::new(message, help)))
            }
            None => {}
        }
        if stopped.is_none() {
            if progress.cancelled() {
                stopped = Some(Ending::Cancelled);
            } else if started.elapsed() > limit {
                stopped = Some(Ending::TimedOut);
            }
            if stopped.is_some() {
                // Not reaped yet, so the pid is still this child's.
                let _ = child.kill();
                break child.wait();
            }
        }
        match (exited_at, child.try_wait()) {
            (None, Ok(Some(_))) => exited_at = Some(Instant::now()),
            (Some(at), _) if at.elapsed() > Duration::from_secs(2) => break child.wait(),
            _ => {}
        }
    };
    let tail = tail_rx
        .recv_timeout(Duration::from_secs(2))
        .unwrap_or_default();
    let ending = match (stopped, said, status) {
        (Some(stop), _, _) => stop,
        (None, Some(result), _) => Ending::Said(result),
        (None, None, Ok(status)) => Ending::Silent(status),
        (None, None, Err(e)) => Ending::Said(Err(PlanFailure::new(
            format!("lost track of the planning process: {e}"),
            None,
        ))),
    };
    (ending, tail)
}

/// Decodes the child's stdout line by line; sends `None` at the end.
fn read_messages(stdout: impl Read, tx: mpsc::Sender<Option<WorkerMessage>>) {
    {
        let mut reader = BufReader::new(stdout);
        while let Some(line) = read_bounded_line(&mut reader, MAX_LINE_BYTES) {
            match serde_json::from_slice::<WorkerMessage>(&line) {
                Ok(message) => {
                    if tx.send(Some(message)).is_err() {
                        return;
                    }
                }
                Err(e) => tracing::warn!(
                    line = %bounded(&String::from_utf8_lossy(&line), 200),
                    error = %e,
                    "unreadable line from the planning process"
                ),
            }
        }
    }
    let _ = tx.send(None);
}

/// Forwards the child's log lines to the daemon's log; returns the last bytes for a crash
/// report.
fn forward_stderr(stderr: impl Read, pid: u32) -> String {
    let mut tail = String::new();
    let mut reader = BufReader::new(stderr);
    while let Some(line) = read_bounded_line(&mut reader, 64 * 1024) {
        let line = String::from_utf8_lossy(&line);
        let line = bounded(line.trim_end(), 1000);
        tracing::info!(target: "knitd::plan_worker", pid, "{line}");
        tail.push_str(&line);
        tail.push('\n');
        if tail.len() > 2 * STDERR_TAIL_BYTES {
            let cut = tail.len() - STDERR_TAIL_BYTES;
            let cut = (cut..tail.len())
                .find(|&i| tail.is_char_boundary(i))
                .unwrap_or(tail.len());
            tail.drain(..cut);
        }
    }
    tail
}

/// One line without its newline, at most `max` bytes kept (the rest of an over-long line is
/// read and dropped); `None` at the end of the stream or on a read error.
fn read_bounded_line(reader: &mut impl BufRead, max: usize) -> Option<Vec<u8>> {
    let mut line = Vec::new();
    let mut any = false;
    loop {
        let buf = reader.fill_buf().ok()?;
        if buf.is_empty() {
            return any.then_some(line);
        }
        any = true;
        let (chunk, done) = match buf.iter().position(|&b| b == b'\n') {
            Some(i) => (&buf[..i], Some(i + 1)),
            None => (buf, None),
        };
        let room = max.saturating_sub(line.len());
        line.extend_from_slice(&chunk[..chunk.len().min(room)]);
        let used = done.unwrap_or(buf.len());
        reader.consume(used);
        if done.is_some() {
            return Some(line);
        }
    }
}

/// Words for a child that died without saying how planning went.
fn crash_failure(status: ExitStatus, stderr_tail: &str, limits: &PlanLimits) -> PlanFailure {
    use std::os::unix::process::ExitStatusExt;
    let gib = limits.memory_bytes as f64 / (1u64 << 30) as f64;
    let alloc_failed = stderr_tail.contains("memory allocation of");
    use nix::sys::signal::Signal;
    let signal = status.signal().and_then(|s| Signal::try_from(s).ok());
    let (what, help) = match signal {
        Some(Signal::SIGABRT) if alloc_failed => (
            format!("planning ran out of memory (its limit is {gib:.1} GiB)"),
            "raise [planning] memory_limit_mb in the service config, or make the design smaller \
             (larger stitches, a smaller garment)"
                .to_string(),
        ),
        Some(Signal::SIGKILL) => (
            "the planning process was killed (by the system's out-of-memory killer or an administrator)".to_string(),
            "check the system log (journalctl -k) and the service's MemoryMax; make the design smaller or raise the limits".to_string(),
        ),
        Some(Signal::SIGSEGV) => (
            "the planning process crashed (segmentation fault, most likely a stack overflow)".to_string(),
            "this is a bug in knitd, not in the design; please report it with the design attached".to_string(),
        ),
        Some(sig) => (
            format!("the planning process crashed ({sig})"),
            "this is a bug in knitd, not in the design; please report it with the design attached".to_string(),
        ),
        None => (
            format!(
                "the planning process exited with status {} without a result",
                status.code().unwrap_or(-1)
            ),
            "this is a bug in knitd, not in the design; please report it with the design attached".to_string(),
        ),
    };
    let mut message = what;
    let tail = stderr_tail.trim();
    if !tail.is_empty() {
        message.push_str(&format!(
            "\n  its last output: {}",
            bounded(tail, 600).replace('\n', "\n    ")
        ));
    }
    PlanFailure::new(message, Some(help))
}

// ---------------------------------------------------------------------------------------------
// The child side.

/// Options of `knitd plan-worker` (run by the daemon, not by people).
#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    /// The claimed design folder.
    pub design: PathBuf,
    /// The scratch folder to write the plan into.
    #[arg(long)]
    pub out: PathBuf,
    /// Address-space limit of this process, and the budget for the design's estimated memory.
    #[arg(long)]
    pub memory_limit_bytes: Option<u64>,
    #[arg(long)]
    pub patterns: Option<PathBuf>,
    #[arg(long)]
    pub machines: Option<PathBuf>,
    /// The daemon that started this worker: the worker dies with it (a restarted daemon plans
    /// the job again and must not meet an orphan still writing the old scratch folder).
    #[arg(long)]
    pub parent_pid: Option<u32>,
}

/// Runs one planning job as the child; the outcome goes to stdout as [`WorkerMessage`]s.
/// Returns the process exit code (0 planned, 3 failed with a message).
pub fn run_worker(args: &WorkerArgs) -> i32 {
    let out = std::io::stdout();
    let progress = LineProgress::new(&out);
    let message = match plan_in_worker(args, &progress) {
        Ok(outcome) => WorkerMessage::Planned {
            outputs: outcome.outputs,
            dat: outcome.dat,
        },
        Err(failure) => WorkerMessage::Failed {
            message: failure.message,
            help: failure.help,
        },
    };
    let code = if matches!(message, WorkerMessage::Planned { .. }) {
        0
    } else {
        3
    };
    progress.send(&message);
    code
}

fn plan_in_worker(args: &WorkerArgs, progress: &LineProgress) -> Result<PlanOutcome, PlanFailure> {
    if let Some(parent) = args.parent_pid {
        die_with_parent(parent);
    }
    if let Some(bytes) = args.memory_limit_bytes {
        limit_address_space(bytes)?;
    }
    let config = PlanConfig::load(args.patterns.as_deref(), args.machines.as_deref())
        .map_err(|e| PlanFailure::from_diagnostic(&e))?;
    let design = crate::design::load(&args.design).map_err(|e| PlanFailure::from_diagnostic(&e))?;
    if let Some(budget) = args.memory_limit_bytes {
        let estimate = pipeline::estimate_plan_memory(&design);
        if estimate > budget {
            return Err(PlanFailure::over_budget(estimate, budget));
        }
    }
    let plan =
        pipeline::plan(&design, &config, progress).map_err(|e| PlanFailure::from_diagnostic(&e))?;
    let summary =
        pipeline::write_plan(&plan, &args.out).map_err(|e| PlanFailure::from_diagnostic(&e))?;
    Ok(PlanOutcome {
        outputs: summary.outputs,
        dat: summary.dat,
    })
}

/// Asks the kernel to kill this process when its parent dies; exits at once if the parent is
/// already gone (it died before the request was made).
fn die_with_parent(parent: u32) {
    use nix::sys::signal::Signal;
    if nix::sys::prctl::set_pdeathsig(Signal::SIGKILL).is_err()
        || nix::unistd::getppid().as_raw() as u32 != parent
    {
        std::process::exit(4);
    }
}

/// RLIMIT_AS on this process: past it an allocation fails and the process aborts, which the
/// parent reports as "ran out of memory".
fn limit_address_space(bytes: u64) -> Result<(), PlanFailure> {
    use nix::sys::resource::{setrlimit, Resource};
    setrlimit(Resource::RLIMIT_AS, bytes, bytes).map_err(|e| {
        PlanFailure::new(
            format!("cannot set the planning memory limit: {e}"),
            Some("check the service's LimitAS= and [planning] memory_limit_mb".into()),
        )
    })
}

/// Progress as JSON lines on stdout, `advance` at most every 100 ms.
struct LineProgress<'a> {
    out: &'a std::io::Stdout,
    last_advance: std::sync::Mutex<Option<Instant>>,
}

impl<'a> LineProgress<'a> {
    fn new(out: &'a std::io::Stdout) -> Self {
        LineProgress {
            out,
            last_advance: std::sync::Mutex::new(None),
        }
    }

    fn send(&self, message: &WorkerMessage) {
        if let Ok(mut line) = serde_json::to_vec(message) {
            line.push(b'\n');
            let mut out = self.out.lock();
            // A parent that went away cannot be told anything; planning goes on to its end.
            let _ = out.write_all(&line).and_then(|()| out.flush());
        }
    }
}

impl Progress for LineProgress<'_> {
    fn stage(&self, name: &str, total: u64) {
        self.send(&WorkerMessage::Stage {
            name: name.to_string(),
            total,
        });
    }

    fn advance(&self, done: u64) {
        let mut last = self.last_advance.lock().unwrap_or_else(|p| p.into_inner());
        if last.is_some_and(|t| t.elapsed() < Duration::from_millis(100)) {
            return;
        }
        *last = Some(Instant::now());
        drop(last);
        self.send(&WorkerMessage::Advance { done });
    }

    fn finish_stage(&self, name: &str, seconds: f64) {
        self.send(&WorkerMessage::Finish {
            name: name.to_string(),
            seconds,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_round_trip_as_tagged_json_lines() {
        let m = WorkerMessage::Stage {
            name: "field".into(),
            total: 3,
        };
        let text = serde_json::to_string(&m).unwrap();
        assert_eq!(text, r#"{"event":"stage","name":"field","total":3}"#);
        assert_eq!(serde_json::from_str::<WorkerMessage>(&text).unwrap(), m);
    }

    #[test]
    fn over_long_lines_are_cut_and_the_next_line_is_intact() {
        let mut data = vec![b'x'; 5000];
        data.extend_from_slice(b"\nnext\n");
        let mut reader = BufReader::with_capacity(64, &data[..]);
        assert_eq!(read_bounded_line(&mut reader, 100).unwrap().len(), 100);
        assert_eq!(read_bounded_line(&mut reader, 100).unwrap(), b"next");
        assert_eq!(read_bounded_line(&mut reader, 100), None);
    }
}
