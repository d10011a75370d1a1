//! The one error type of the Brother driver, session and assist mode.

use std::path::PathBuf;

/// Why a knitting job could not run (a job that ran and stopped is a `KnitOutcome::Stopped`).
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum DriverError {
    #[error("cannot open serial port {port}: {detail}")]
    #[diagnostic(help(
        "check the device path (ls /dev/serial/by-id/), that the board is plugged in, that no \
         other program holds the port, and that this user is in the `dialout` group"
    ))]
    Open { port: String, detail: String },

    #[error("cannot pulse DTR on {port} to reset the board: {detail}")]
    #[diagnostic(help(
        "set the machine's `reset` to `power-cycle` (the operator is asked to unplug and replug \
         the board before each job) or `none`"
    ))]
    Reset { port: String, detail: String },

    #[error("no answer to reqInfo on {port} within {waited_ms} ms")]
    #[diagnostic(help(
        "the device on this port does not speak the AYAB protocol, or its firmware is not \
         running: check the port, re-flash the board, or unplug and replug it"
    ))]
    HandshakeTimeout { port: String, waited_ms: u64 },

    #[error("the firmware on {port} speaks AYAB API {api}; this driver speaks API 6 only")]
    #[diagnostic(help(
        "the frames of other API versions differ (an older firmware lacks them, a newer one may \
         change them), so knitting would select wrong needles: flash the board with AYAB \
         firmware 1.0.x (API 6)"
    ))]
    UnsupportedApi { port: String, api: u8 },

    #[error("the firmware refused reqInit for machine code {machine}: error 0x{err:02X}")]
    #[diagnostic(help(
        "the machine code comes from the stream's `machine` field (kh868 → 1); check that the \
         board was built for this machine"
    ))]
    InitRefused { machine: u8, err: u8 },

    #[error("no cnfInit from the firmware within {waited_ms} ms")]
    #[diagnostic(help("unplug and replug the board, then run the job again"))]
    InitTimeout { waited_ms: u64 },

    #[error("the firmware refused reqStart(needles {start}..{stop}): error 0x{err:02X}")]
    #[diagnostic(help(
        "the job's needle range must satisfy start < stop < needle count; check the stream's \
         working ranges"
    ))]
    StartRefused { start: u8, stop: u8, err: u8 },

    #[error("no cnfStart from the firmware within {waited_ms} ms")]
    #[diagnostic(help("unplug and replug the board, then run the job again"))]
    StartTimeout { waited_ms: u64 },

    #[error("machine `{name}` is not driven over the AYAB protocol")]
    #[diagnostic(help(
        "the stream header's `machine` must be one of kh868, kh900, kh910, kh930, kh940, \
         kh950i, kh965i, kh270"
    ))]
    UnknownMachine { name: String },

    #[error("needle stream pass {pass}: {reason}")]
    #[diagnostic(help("re-plan the job; the stream does not match the machine"))]
    InvalidStream { pass: u32, reason: String },

    #[error("needle stream {path}: {reason}")]
    #[diagnostic(help("the plan's needles.jsonl is damaged; re-plan the job"))]
    StreamFile { path: PathBuf, reason: String },

    #[error("the needle stream has no passes")]
    #[diagnostic(help("re-plan the job; an empty stream knits nothing"))]
    EmptyStream,

    #[error("cursor file {path}: {detail}")]
    #[diagnostic(help(
        "the cursor records the last knitted course; check the folder is writable, or remove \
         the file to start the job from the first pass"
    ))]
    CursorIo { path: PathBuf, detail: String },

    #[error("cursor file {path} belongs to job `{found}`, not `{expected}`")]
    #[diagnostic(help(
        "each job needs its own cursor file; remove it (or pick another path) to start afresh"
    ))]
    CursorMismatch {
        path: PathBuf,
        found: String,
        expected: String,
    },
}
