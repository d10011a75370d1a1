//! Operator commands and knitting events shared by the serial driver, the assist mode, the
//! daemon's control API and `knitd ctl`.

use serde::{Deserialize, Serialize};

/// What an operator can ask of a running knitting job.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "command", rename_all = "snake_case")]
pub enum OperatorCommand {
    /// Stop serving new lines after the current pass; the carriage may be parked.
    Pause,
    /// Continue after a pause.
    Resume,
    /// Go back `courses` courses (after ripping back) and knit them again.
    Back { courses: u32 },
    /// Continue at knitting-map course `course`.
    Jump { course: u32 },
    /// Assist mode: the operator has done the current course; show the next. Serial mode: the
    /// operator did what the open question asked (power-cycled the board, made the final
    /// blank pass).
    Step,
    /// The operator confirms resuming at the saved course after a restart or reconnect.
    ConfirmResume,
    /// Answer to a late pass: it was ripped back; knit it again (in the plan's direction: an
    /// empty carriage-move pass comes first when the carriage is on the wrong side).
    Reknit,
    /// Answer to a late pass: keep it as knitted and go on with the next one.
    KeepPass,
    /// Abort the job (the machine stops selecting: quit + re-init).
    Cancel,
}

/// A question the knitting session asks the operator (see [`KnitEvent::Question`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Question {
    /// The pass's row reached the board after the carriage entered the working needles (or
    /// not at all): the cursor stays on it. Answer `reknit` (after ripping back the spoiled
    /// traversals), `keep_pass` (only when one traversal was made), `back`/`jump`, or
    /// `cancel`.
    LatePass,
    /// The last row is knitted; the board needs one more carriage pass with nothing selected
    /// before it finishes the job. The session ends when the board reports the pass (or on
    /// `step`).
    FinalPass,
    /// The board could not be reset from the host (or did not start as a fresh board):
    /// switch it off and on (unplug and replug its USB cable), then answer `step`.
    PowerCycle,
}

/// State of the link to a machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkState {
    Disconnected,
    Connecting,
    /// reqInfo / reqInit exchanged, waiting for the carriage to pass a hall sensor.
    WaitingForCarriage,
    Knitting,
    Paused,
    /// Waiting for the operator (confirmation, assist step).
    WaitingForOperator,
}

/// What a knitting job reports while it runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum KnitEvent {
    Link {
        state: LinkState,
        detail: String,
    },
    /// A pass was confirmed knitted (its line was taken and the next one requested).
    PassDone {
        pass: u32,
        course: Option<u32>,
    },
    /// The job waits for the operator to confirm resuming at `course` (pass `pass`).
    NeedsConfirmation {
        pass: u32,
        course: Option<u32>,
    },
    /// The session asks the operator something and waits for the answer (`text` says what to
    /// do). `traversals`: for a late pass, how many carriage passes were made without the row.
    Question {
        question: Question,
        pass: u32,
        course: Option<u32>,
        traversals: u32,
        text: String,
    },
    /// Assist mode: instructions for the next pass.
    Instruction {
        pass: u32,
        course: Option<u32>,
        text: String,
    },
    /// The operator moved the job (back N courses, jump): pass `pass` (course `course`) is
    /// knitted next, after `on_machine`, the pass whose line the machine already has (it is
    /// knitted anyway), if any.
    Moved {
        pass: u32,
        course: Option<u32>,
        on_machine: Option<u32>,
    },
    Paused {
        pass: u32,
    },
    Resumed {
        pass: u32,
    },
    Finished,
    Cancelled {
        pass: u32,
    },
    Failed {
        message: String,
    },
}
