//! `knitd knit`: knit a planned job on a Brother machine over serial, or step it by hand
//! (`--assist`). Operator commands are read from the terminal, one per line.

use std::io::BufRead;
use std::path::PathBuf;

use miette::IntoDiagnostic;
use tokio::sync::{broadcast, mpsc};

use crate::machine::brother::stream_file::read_needle_stream;
use crate::machine::brother::{
    run_assist, run_job, BoardOptions, KnitJob, KnitOutcome, ResetMethod, Timeouts,
};
use crate::machine::control::{KnitEvent, OperatorCommand, Question};

/// Options of `knitd knit`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Plan folder (with needles.jsonl) or a needles.jsonl file.
    pub plan: PathBuf,
    /// Serial device of the AYAB board, e.g. /dev/ttyUSB0 or /dev/kh868.
    #[arg(long, required_unless_present = "assist")]
    pub port: Option<String>,
    /// Machine the stream must be planned for (checked against the stream's header).
    #[arg(long)]
    pub machine: Option<String>,
    /// Answer every confirmation with yes (resume at the saved course without asking).
    #[arg(long)]
    pub yes: bool,
    /// Operator-assisted mode: no board; show each course and wait for Enter.
    #[arg(long, conflicts_with = "port")]
    pub assist: bool,
    /// Cursor file (default: <plan>/knit-cursor.json).
    #[arg(long)]
    pub cursor: Option<PathBuf>,
    /// Forget the saved cursor and start from the first pass.
    #[arg(long)]
    pub restart: bool,
    /// Job id stored in the cursor (default: the plan folder's name).
    #[arg(long)]
    pub job_id: Option<String>,
    /// Seconds without carriage movement while a line is out before the job stops (jam).
    #[arg(long, default_value_t = 600)]
    pub stall_seconds: u64,
    /// How the board is reset before the job: dtr (pulse DTR: an Arduino Uno resets),
    /// power-cycle (for boards that do not reset on DTR: you are asked to unplug and replug
    /// it), none.
    #[arg(long, default_value_t = ResetMethod::Dtr)]
    pub reset: ResetMethod,
    /// Milliseconds the board needs after a reset before it answers.
    #[arg(long, default_value_t = 2000)]
    pub boot_ms: u64,
}

const HELP: &str = "commands: p pause · r resume · b N back N courses · j N jump to course N · \
                    y confirm resume / re-knit a late pass · k keep a late pass · d done (power \
                    cycle, final pass) · Enter next course (assist) · c cancel";

/// Parses one line typed by the operator.
pub fn parse_command(line: &str, assist: bool) -> Option<OperatorCommand> {
    let mut words = line.split_whitespace();
    let word = words.next().unwrap_or("");
    let number = words.next().and_then(|n| n.parse::<u32>().ok());
    Some(match word {
        "" if assist => OperatorCommand::Step,
        "s" | "step" | "n" | "next" => OperatorCommand::Step,
        "p" | "pause" => OperatorCommand::Pause,
        "r" | "resume" => OperatorCommand::Resume,
        "y" | "yes" | "confirm" => OperatorCommand::ConfirmResume,
        "rk" | "reknit" => OperatorCommand::Reknit,
        "k" | "keep" => OperatorCommand::KeepPass,
        "d" | "done" => OperatorCommand::Step,
        "b" | "back" => OperatorCommand::Back {
            courses: number.unwrap_or(1),
        },
        "j" | "jump" => OperatorCommand::Jump { course: number? },
        "c" | "cancel" | "q" | "quit" => OperatorCommand::Cancel,
        _ => return None,
    })
}

fn print_event(event: &KnitEvent, total: usize, yes: bool) {
    match event {
        KnitEvent::Link { state, detail } => eprintln!("[{state:?}] {detail}"),
        KnitEvent::PassDone { pass, course } => match course {
            Some(c) => eprintln!("knitted pass {}/{total} (course {c})", pass + 1),
            None => eprintln!("knitted pass {}/{total}", pass + 1),
        },
        KnitEvent::NeedsConfirmation { pass, course } => {
            let at = course.map_or_else(
                || format!("pass {pass}"),
                |c| format!("course {c} (pass {pass})"),
            );
            if yes {
                eprintln!("resuming at {at} (--yes)");
            } else {
                eprintln!(
                    "Resume at {at}? Rip back to it first; type y to confirm, b N / j N to move."
                );
            }
        }
        KnitEvent::Question { question, text, .. } => match question {
            Question::LatePass if yes => eprintln!("{text} (--yes: knitted again)"),
            Question::LatePass => eprintln!("{text}. Type y to re-knit, k to keep."),
            Question::FinalPass => eprintln!("{text} (or type d when done)."),
            Question::PowerCycle if yes => eprintln!("{text} (--yes: going on)"),
            Question::PowerCycle => eprintln!("{text}: type d when done."),
        },
        KnitEvent::Instruction { text, .. } => eprintln!("{text}(Enter when done)"),
        KnitEvent::Moved { pass, course, .. } => match course {
            Some(c) => eprintln!("moved: course {c} (pass {pass}) is knitted next"),
            None => eprintln!("moved: pass {pass} is knitted next"),
        },
        KnitEvent::Paused { pass } => eprintln!("paused before pass {pass}"),
        KnitEvent::Resumed { pass } => eprintln!("resumed at pass {pass}"),
        KnitEvent::Finished => eprintln!("finished"),
        KnitEvent::Cancelled { pass } => eprintln!("cancelled; the cursor keeps pass {pass}"),
        KnitEvent::Failed { message } => eprintln!("stopped: {message}"),
    }
}

pub fn run(args: Args) -> miette::Result<()> {
    let stream = read_needle_stream(&args.plan)?;
    if let Some(machine) = &args.machine {
        if !machine.eq_ignore_ascii_case(&stream.header.machine) {
            return Err(miette::miette!(
                help = "re-plan the design for this machine, or pass the right --machine",
                "the plan is for `{}`, not `{machine}`",
                stream.header.machine
            ));
        }
    }
    let plan_dir = if args.plan.is_dir() {
        args.plan.clone()
    } else {
        args.plan
            .parent()
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from("."))
    };
    let cursor_path = args
        .cursor
        .clone()
        .unwrap_or_else(|| plan_dir.join("knit-cursor.json"));
    if args.restart {
        match std::fs::remove_file(&cursor_path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).into_diagnostic(),
        }
    }
    let job_id = args.job_id.clone().unwrap_or_else(|| {
        std::fs::canonicalize(&plan_dir)
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "job".to_string())
    });
    let total = stream.passes.len();
    let job = KnitJob {
        job_id,
        stream,
        cursor_path,
        auto_confirm: args.yes,
        timeouts: Timeouts {
            stall: std::time::Duration::from_secs(args.stall_seconds),
            ..Timeouts::default()
        },
        board: BoardOptions {
            reset: args.reset,
            boot: std::time::Duration::from_millis(args.boot_ms),
            ..BoardOptions::default()
        },
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .into_diagnostic()?;
    let outcome = runtime.block_on(async move {
        let (cmd_tx, cmd_rx) = mpsc::channel(32);
        let (ev_tx, mut ev_rx) = broadcast::channel(1024);
        let yes = args.yes;
        let printer = tokio::spawn(async move {
            loop {
                match ev_rx.recv().await {
                    Ok(e) => print_event(&e, total, yes),
                    Err(broadcast::error::RecvError::Lagged(n)) => {
                        eprintln!("({n} events not shown)")
                    }
                    Err(broadcast::error::RecvError::Closed) => break,
                }
            }
        });
        eprintln!("{HELP}");
        let assist = args.assist;
        let stdin_tx = cmd_tx.clone();
        // Blocking stdin reader on its own thread; it ends with stdin.
        std::thread::spawn(move || {
            for line in std::io::stdin().lock().lines() {
                let Ok(line) = line else { break };
                match parse_command(&line, assist) {
                    Some(cmd) => {
                        if stdin_tx.blocking_send(cmd).is_err() {
                            break;
                        }
                    }
                    None => eprintln!("{HELP}"),
                }
            }
        });
        let ctrl_c_tx = cmd_tx.clone();
        tokio::spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                eprintln!("cancelling…");
                let _ = ctrl_c_tx.send(OperatorCommand::Cancel).await;
            }
        });
        drop(cmd_tx);
        let outcome = match (&args.port, assist) {
            (Some(port), false) => run_job(port, job, cmd_rx, ev_tx).await,
            _ => run_assist(job, cmd_rx, ev_tx).await,
        };
        let _ = printer.await;
        outcome
    })?;
    match outcome {
        KnitOutcome::Finished => Ok(()),
        KnitOutcome::Cancelled { pass } => {
            eprintln!("cancelled at pass {pass}; run again to resume there");
            Ok(())
        }
        KnitOutcome::Stopped { pass, reason } => Err(miette::miette!(
            help = "fix the cause, then run the same command again: it resumes at the saved pass after confirmation",
            "the job stopped at pass {pass}: {reason}"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn operator_lines() {
        assert_eq!(parse_command("", true), Some(OperatorCommand::Step));
        assert_eq!(parse_command("", false), None);
        assert_eq!(
            parse_command("b 3", false),
            Some(OperatorCommand::Back { courses: 3 })
        );
        assert_eq!(
            parse_command("back", false),
            Some(OperatorCommand::Back { courses: 1 })
        );
        assert_eq!(
            parse_command("j 12", false),
            Some(OperatorCommand::Jump { course: 12 })
        );
        assert_eq!(parse_command("j", false), None);
        assert_eq!(
            parse_command("y", false),
            Some(OperatorCommand::ConfirmResume)
        );
        assert_eq!(
            parse_command("cancel", false),
            Some(OperatorCommand::Cancel)
        );
    }
}
