//! The daemon's error type.

use std::net::SocketAddr;
use std::path::PathBuf;

use miette::Diagnostic;
use thiserror::Error;

/// Everything that can go wrong in the service (the pipeline's own errors travel as
/// [`super::planning::PlanFailure`] and end up in `error.txt`, not here).
#[derive(Debug, Error, Diagnostic)]
pub enum DaemonError {
    #[error("cannot read the config file {path}")]
    #[diagnostic(
        code(knitd::daemon::config_read),
        help("pass an existing file with `knitd serve --config <file>`; config/knitd.toml is a documented template")
    )]
    ConfigRead {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("{path}{}: {message}", line.map(|l| format!(" line {l}")).unwrap_or_default())]
    #[diagnostic(
        code(knitd::daemon::config_parse),
        help("compare with config/knitd.toml, which lists every option with its default")
    )]
    ConfigParse {
        path: PathBuf,
        line: Option<usize>,
        message: String,
    },

    #[error("{path}: {message}")]
    #[diagnostic(
        code(knitd::daemon::config_invalid),
        help("fix the value in the config file")
    )]
    ConfigInvalid { path: PathBuf, message: String },

    #[error("the control API would listen on {listen}, which is not a loopback address, without a token")]
    #[diagnostic(
        code(knitd::daemon::token_required),
        help("set [api] token = \"...\" (clients send it as `Authorization: Bearer ...`), or listen on 127.0.0.1")
    )]
    TokenRequired { listen: SocketAddr },

    #[error("cannot {action} {path}: {source}")]
    #[diagnostic(
        code(knitd::daemon::io),
        help(
            "check that the folder exists, is on a mounted disk, and is writable by the knitd user"
        )
    )]
    Io {
        action: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("job store {path}: {source}")]
    #[diagnostic(
        code(knitd::daemon::store),
        help("the SQLite store lives in the state folder; check disk space and permissions, or move a damaged jobs.sqlite aside")
    )]
    Store {
        path: PathBuf,
        #[source]
        source: rusqlite::Error,
    },

    #[error("job {id} not found")]
    #[diagnostic(code(knitd::daemon::no_job), help("`knitd ctl jobs` lists the jobs"))]
    NoSuchJob { id: String },

    #[error("machine {name:?} is not configured")]
    #[diagnostic(
        code(knitd::daemon::no_machine),
        help("`knitd ctl machines` lists the machines; add a [[machine]] table to the config")
    )]
    NoSuchMachine { name: String },

    #[error("job {id} is {state}; {action} needs it to be {expected}")]
    #[diagnostic(
        code(knitd::daemon::wrong_state),
        help("`knitd ctl job <id>` shows the job's state")
    )]
    WrongState {
        id: String,
        state: String,
        action: &'static str,
        expected: &'static str,
    },

    #[error("machine {machine} is configured as profile `{profile}`, {problem}")]
    #[diagnostic(
        code(knitd::daemon::machine_profile),
        help("set [[machine]] profile to a Brother profile of the machine catalogue ([planning] machines, or the bundled config/machines.toml: kh868, kh930, …)")
    )]
    BadMachineProfile {
        machine: String,
        profile: String,
        problem: String,
    },

    #[error("job {job} was planned for `{planned}`, but machine {machine} is a `{profile}`")]
    #[diagnostic(
        code(knitd::daemon::planned_for_other),
        help("knit it on a machine of that profile, or re-plan the design with [machine] targets = [\"{profile}\"]")
    )]
    PlannedForOther {
        job: String,
        planned: String,
        machine: String,
        profile: String,
    },

    #[error("machine {name} is busy with job {job}")]
    #[diagnostic(
        code(knitd::daemon::machine_busy),
        help("wait for the job to finish, or cancel it with `knitd ctl cancel <job>`")
    )]
    MachineBusy { name: String, job: String },

    #[error("job {id} is not running on a machine")]
    #[diagnostic(
        code(knitd::daemon::not_running),
        help("start it with `knitd ctl knit <job> --machine <name>` first")
    )]
    NotRunning { id: String },

    #[error("job {id} has no {file}: {reason}")]
    #[diagnostic(
        code(knitd::daemon::no_plan_file),
        help("only planned jobs have one; a design that does not target a Brother machine has no needle stream")
    )]
    NoPlanFile {
        id: String,
        file: &'static str,
        reason: String,
    },

    #[error("job {id}: {path} cannot be used: {reason}")]
    #[diagnostic(
        code(knitd::daemon::bad_plan_file),
        help("the plan folder was changed or damaged after planning; plan the design again")
    )]
    BadPlanFile {
        id: String,
        path: PathBuf,
        reason: String,
    },

    #[error("cannot bind the control API on {listen}")]
    #[diagnostic(
        code(knitd::daemon::bind),
        help("another knitd (or another program) may use this port; change [api] listen")
    )]
    Bind {
        listen: SocketAddr,
        #[source]
        source: std::io::Error,
    },

    #[error("cannot watch the inbox {path}: {message}")]
    #[diagnostic(
        code(knitd::daemon::watch),
        help("set [inbox] watch = \"poll\" (needed anyway on network shares)")
    )]
    Watch { path: PathBuf, message: String },

    #[error("control API request failed: {message}")]
    #[diagnostic(
        code(knitd::daemon::client),
        help(
            "is `knitd serve` running, and are --url / --token (or KNITD_URL / KNITD_TOKEN) right?"
        )
    )]
    Client { message: String },

    #[error("control API answered {status}: {message}")]
    #[diagnostic(code(knitd::daemon::api), help("{hint}"))]
    Api {
        status: u16,
        message: String,
        hint: String,
    },
}

impl DaemonError {
    pub(crate) fn io(
        action: &'static str,
        path: impl Into<PathBuf>,
        source: std::io::Error,
    ) -> Self {
        DaemonError::Io {
            action,
            path: path.into(),
            source,
        }
    }
}
