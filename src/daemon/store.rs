//! The durable job store (SQLite): every job with its state, timestamps, stage progress, machine
//! cursor and error text, and the DAT deliveries waiting for the share.
//!
//! Every state change is one committed transaction (WAL, `synchronous=FULL`), so a `kill -9` at
//! any moment leaves a consistent store; [`Store::recover`] turns what was in flight into work
//! to redo (planning) or to confirm (knitting).

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use rusqlite::{params, Connection, OptionalExtension, Row};
use serde::{Deserialize, Serialize};

use super::error::DaemonError;
use crate::text::bounded;

/// Where a job is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    /// Claimed from the inbox, waiting for a planning worker.
    Queued,
    Planning,
    /// Plan written; waits for an operator to start knitting (or is done with if DAT only).
    Planned,
    Knitting,
    Paused,
    Done,
    /// The design could not be planned; it is in the failed folder with `error.txt`.
    Failed,
    /// Knitting stopped (daemon restart, disconnect, jam); resumes at the saved course once the
    /// operator confirms.
    Interrupted,
    Cancelled,
}

impl JobState {
    pub const ALL: [JobState; 9] = [
        JobState::Queued,
        JobState::Planning,
        JobState::Planned,
        JobState::Knitting,
        JobState::Paused,
        JobState::Done,
        JobState::Failed,
        JobState::Interrupted,
        JobState::Cancelled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Planning => "planning",
            JobState::Planned => "planned",
            JobState::Knitting => "knitting",
            JobState::Paused => "paused",
            JobState::Done => "done",
            JobState::Failed => "failed",
            JobState::Interrupted => "interrupted",
            JobState::Cancelled => "cancelled",
        }
    }

    pub fn parse(text: &str) -> Option<JobState> {
        JobState::ALL.into_iter().find(|s| s.as_str() == text)
    }

    /// Knitting can be started (or restarted) from this state.
    pub fn can_knit(self) -> bool {
        matches!(
            self,
            JobState::Planned | JobState::Interrupted | JobState::Cancelled | JobState::Done
        )
    }
}

impl std::fmt::Display for JobState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One finished pipeline stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageTime {
    pub stage: String,
    pub seconds: f64,
}

/// A job as the store knows it (this is also the API's JSON shape).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    pub id: String,
    /// The design folder's name in the inbox.
    pub name: String,
    pub state: JobState,
    /// The claimed design (under the state folder).
    pub design_dir: PathBuf,
    /// The plan outputs.
    pub out_dir: PathBuf,
    pub created_at: String,
    pub updated_at: String,
    pub planned_at: Option<String>,
    pub finished_at: Option<String>,
    /// Pipeline stage running now, with its progress.
    pub stage: Option<String>,
    pub stage_done: u64,
    pub stage_total: u64,
    /// Stages already finished, with their durations.
    pub stages: Vec<StageTime>,
    /// Planning attempts started (a crash during planning counts).
    pub plan_attempts: u32,
    /// Machine the job is (or was last) knitting on.
    pub machine: Option<String>,
    /// Last pass confirmed knitted, and its knitting-map course.
    pub cursor_pass: Option<u32>,
    pub cursor_course: Option<u32>,
    pub error: Option<String>,
    pub error_help: Option<String>,
    /// Where the design went when it failed.
    pub failed_dir: Option<PathBuf>,
    /// Output files of the plan.
    pub outputs: Vec<PathBuf>,
    /// The plan's DAT file, if the design targets a Shima machine.
    pub dat: Option<PathBuf>,
}

/// State of one DAT delivery to the share.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Delivery {
    pub id: i64,
    pub job_id: String,
    /// Final name on the share.
    pub file_name: String,
    /// The spooled copy.
    pub spool_path: PathBuf,
    pub size: u64,
    /// CRC-64 (XZ) of the content, lowercase hex.
    pub checksum: String,
    pub delivered: bool,
    pub attempts: u32,
    /// Unix milliseconds of the next attempt.
    pub next_attempt_ms: i64,
    pub last_error: Option<String>,
    pub delivered_at: Option<String>,
}

/// What start-up recovery changed.
#[derive(Debug, Default, Clone, PartialEq, Eq, Serialize)]
pub struct Recovery {
    /// Jobs cut short while planning, queued to plan again.
    pub replan: Vec<String>,
    /// Jobs cut short while planning too many times, now failed.
    pub gave_up: Vec<String>,
    /// Jobs cut short while knitting (or paused), now interrupted.
    pub interrupted: Vec<String>,
}

/// The SQLite job store. Cheap operations under one mutex: callers on the async runtime hold it
/// for a single short statement or transaction.
pub struct Store {
    conn: Mutex<Connection>,
    path: PathBuf,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS jobs (
    seq            INTEGER PRIMARY KEY AUTOINCREMENT,
    id             TEXT NOT NULL UNIQUE,
    name           TEXT NOT NULL,
    state          TEXT NOT NULL,
    design_dir     TEXT NOT NULL,
    out_dir        TEXT NOT NULL,
    created_at     TEXT NOT NULL,
    updated_at     TEXT NOT NULL,
    planned_at     TEXT,
    finished_at    TEXT,
    stage          TEXT,
    stage_done     INTEGER NOT NULL DEFAULT 0,
    stage_total    INTEGER NOT NULL DEFAULT 0,
    stages         TEXT NOT NULL DEFAULT '[]',
    plan_attempts  INTEGER NOT NULL DEFAULT 0,
    machine        TEXT,
    cursor_pass    INTEGER,
    cursor_course  INTEGER,
    error          TEXT,
    error_help     TEXT,
    failed_dir     TEXT,
    outputs        TEXT NOT NULL DEFAULT '[]',
    dat            TEXT
);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state);
CREATE TABLE IF NOT EXISTS deliveries (
    id              INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id          TEXT NOT NULL,
    file_name       TEXT NOT NULL UNIQUE,
    spool_path      TEXT NOT NULL,
    size            INTEGER NOT NULL,
    checksum        TEXT NOT NULL,
    delivered       INTEGER NOT NULL DEFAULT 0,
    attempts        INTEGER NOT NULL DEFAULT 0,
    next_attempt_ms INTEGER NOT NULL DEFAULT 0,
    last_error      TEXT,
    delivered_at    TEXT
);
";

/// The longest error or help text the store keeps (the API returns it in every job listing).
pub const MAX_STORED_TEXT: usize = 4096;

/// SQLite's clock, ISO 8601 UTC with milliseconds.
const NOW: &str = "strftime('%Y-%m-%dT%H:%M:%fZ','now')";

const JOB_COLUMNS: &str = "id, name, state, design_dir, out_dir, created_at, updated_at, \
    planned_at, finished_at, stage, stage_done, stage_total, stages, plan_attempts, machine, \
    cursor_pass, cursor_course, error, error_help, failed_dir, outputs, dat";

impl Store {
    /// Opens (creating if needed) the store at `path`.
    pub fn open(path: &Path) -> Result<Store, DaemonError> {
        let err = |source| DaemonError::Store {
            path: path.to_path_buf(),
            source,
        };
        let conn = Connection::open(path).map_err(err)?;
        conn.busy_timeout(std::time::Duration::from_secs(5))
            .map_err(err)?;
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(err)?;
        conn.pragma_update(None, "synchronous", "FULL")
            .map_err(err)?;
        conn.execute_batch(SCHEMA).map_err(err)?;
        Ok(Store {
            conn: Mutex::new(conn),
            path: path.to_path_buf(),
        })
    }

    fn conn(&self) -> MutexGuard<'_, Connection> {
        // A panic while holding the lock cannot leave SQLite inconsistent (every change is a
        // transaction), so a poisoned lock is still safe to use.
        self.conn.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn err(&self, source: rusqlite::Error) -> DaemonError {
        DaemonError::Store {
            path: self.path.clone(),
            source,
        }
    }

    /// Start-up recovery: planning → queued again (or failed after `max_attempts` cut-short
    /// attempts); knitting/paused → interrupted, keeping the saved cursor.
    pub fn recover(&self, max_attempts: u32) -> Result<Recovery, DaemonError> {
        let mut conn = self.conn();
        let tx = conn.transaction().map_err(|e| self.err(e))?;
        let ids = |state: &str| -> rusqlite::Result<Vec<(String, u32)>> {
            let mut stmt =
                tx.prepare("SELECT id, plan_attempts FROM jobs WHERE state = ?1 ORDER BY seq")?;
            let rows = stmt.query_map([state], |r| Ok((r.get(0)?, r.get(1)?)))?;
            rows.collect()
        };
        let planning = ids("planning").map_err(|e| self.err(e))?;
        let mut knitting = ids("knitting").map_err(|e| self.err(e))?;
        knitting.extend(ids("paused").map_err(|e| self.err(e))?);
        let mut recovery = Recovery::default();
        for (id, attempts) in planning {
            if attempts >= max_attempts {
                tx.execute(
                    &format!(
                        "UPDATE jobs SET state='failed', stage=NULL, updated_at={NOW}, \
                         finished_at={NOW}, error=?2, error_help=?3 WHERE id=?1"
                    ),
                    params![
                        id,
                        format!("planning was cut short {attempts} times (the daemon stopped or was killed while planning)"),
                        "the design may make the planner run out of memory or crash; try a smaller or simpler design, and look at the service log",
                    ],
                )
                .map_err(|e| self.err(e))?;
                recovery.gave_up.push(id);
            } else {
                tx.execute(
                    &format!(
                        "UPDATE jobs SET state='queued', stage=NULL, stage_done=0, \
                         stage_total=0, stages='[]', updated_at={NOW} WHERE id=?1"
                    ),
                    [&id],
                )
                .map_err(|e| self.err(e))?;
                recovery.replan.push(id);
            }
        }
        for (id, _) in knitting {
            tx.execute(
                &format!("UPDATE jobs SET state='interrupted', updated_at={NOW} WHERE id=?1"),
                [&id],
            )
            .map_err(|e| self.err(e))?;
            recovery.interrupted.push(id);
        }
        tx.commit().map_err(|e| self.err(e))?;
        Ok(recovery)
    }

    /// Registers a new queued job `id` for a claimed design called `name`.
    pub fn insert_job(
        &self,
        id: &str,
        name: &str,
        design_dir: &Path,
        out_dir: &Path,
    ) -> Result<Job, DaemonError> {
        self.update(
            &format!(
                "INSERT INTO jobs (id, name, state, design_dir, out_dir, created_at, updated_at) \
                 VALUES (?1, ?2, 'queued', ?3, ?4, {NOW}, {NOW})"
            ),
            params![
                id,
                name,
                design_dir.to_string_lossy(),
                out_dir.to_string_lossy()
            ],
        )?;
        self.job(id)
    }

    /// Whether a job with this id exists.
    pub fn has_job(&self, id: &str) -> Result<bool, DaemonError> {
        self.conn()
            .query_row("SELECT 1 FROM jobs WHERE id=?1", [id], |_| Ok(()))
            .optional()
            .map(|found| found.is_some())
            .map_err(|e| self.err(e))
    }

    /// Takes the oldest queued job for planning (queued → planning, one more attempt).
    pub fn take_queued(&self) -> Result<Option<Job>, DaemonError> {
        let id: Option<String> = {
            let mut conn = self.conn();
            let tx = conn.transaction().map_err(|e| self.err(e))?;
            let id: Option<String> = tx
                .query_row(
                    "SELECT id FROM jobs WHERE state='queued' ORDER BY seq LIMIT 1",
                    [],
                    |r| r.get(0),
                )
                .optional()
                .map_err(|e| self.err(e))?;
            if let Some(id) = &id {
                tx.execute(
                    &format!(
                        "UPDATE jobs SET state='planning', plan_attempts=plan_attempts+1, \
                         error=NULL, error_help=NULL, updated_at={NOW} WHERE id=?1"
                    ),
                    [id],
                )
                .map_err(|e| self.err(e))?;
            }
            tx.commit().map_err(|e| self.err(e))?;
            id
        };
        id.map(|id| self.job(&id)).transpose()
    }

    /// One job.
    pub fn job(&self, id: &str) -> Result<Job, DaemonError> {
        self.conn()
            .query_row(
                &format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id=?1"),
                [id],
                job_from_row,
            )
            .optional()
            .map_err(|e| self.err(e))?
            .ok_or_else(|| DaemonError::NoSuchJob { id: id.to_string() })
    }

    /// Every job, oldest first.
    pub fn jobs(&self) -> Result<Vec<Job>, DaemonError> {
        let conn = self.conn();
        let mut stmt = conn
            .prepare(&format!("SELECT {JOB_COLUMNS} FROM jobs ORDER BY seq"))
            .map_err(|e| self.err(e))?;
        let rows = stmt.query_map([], job_from_row).map_err(|e| self.err(e))?;
        rows.collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))
    }

    /// At most `limit` jobs, oldest first, after skipping `offset`.
    pub fn jobs_page(&self, offset: u64, limit: u64) -> Result<Vec<Job>, DaemonError> {
        let conn = self.conn();
        let mut stmt = conn
            .prepare(&format!(
                "SELECT {JOB_COLUMNS} FROM jobs ORDER BY seq LIMIT ?1 OFFSET ?2"
            ))
            .map_err(|e| self.err(e))?;
        let clamp = |v: u64| i64::try_from(v).unwrap_or(i64::MAX);
        let rows = stmt
            .query_map(params![clamp(limit), clamp(offset)], job_from_row)
            .map_err(|e| self.err(e))?;
        rows.collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))
    }

    /// Number of jobs in each state (states without jobs are left out).
    pub fn counts(&self) -> Result<Vec<(JobState, u64)>, DaemonError> {
        let conn = self.conn();
        let mut stmt = conn
            .prepare("SELECT state, COUNT(*) FROM jobs GROUP BY state")
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, u64>(1)?)))
            .map_err(|e| self.err(e))?;
        let mut counts = Vec::new();
        for row in rows {
            let (state, n) = row.map_err(|e| self.err(e))?;
            if let Some(state) = JobState::parse(&state) {
                counts.push((state, n));
            }
        }
        counts.sort_by_key(|(s, _)| JobState::ALL.iter().position(|x| x == s));
        Ok(counts)
    }

    fn update(&self, sql: &str, params: impl rusqlite::Params) -> Result<usize, DaemonError> {
        self.conn().execute(sql, params).map_err(|e| self.err(e))
    }

    /// Moves a job to `state` (with `finished_at` for the end states).
    pub fn set_state(&self, id: &str, state: JobState) -> Result<(), DaemonError> {
        let finished = matches!(
            state,
            JobState::Done | JobState::Failed | JobState::Cancelled
        );
        let sql = if finished {
            format!("UPDATE jobs SET state=?2, updated_at={NOW}, finished_at={NOW} WHERE id=?1")
        } else {
            format!("UPDATE jobs SET state=?2, updated_at={NOW} WHERE id=?1")
        };
        match self.update(&sql, params![id, state.as_str()])? {
            0 => Err(DaemonError::NoSuchJob { id: id.to_string() }),
            _ => Ok(()),
        }
    }

    /// Moves a job from `from` to `to` only if it is still in `from` (so a late event cannot
    /// undo an operator's decision). Returns whether it moved.
    pub fn transition(
        &self,
        id: &str,
        from: &[JobState],
        to: JobState,
    ) -> Result<bool, DaemonError> {
        let job = self.job(id)?;
        if !from.contains(&job.state) {
            return Ok(false);
        }
        let n = self.update(
            &format!("UPDATE jobs SET state=?3, updated_at={NOW} WHERE id=?1 AND state=?2"),
            params![id, job.state.as_str(), to.as_str()],
        )?;
        Ok(n == 1)
    }

    /// The running stage and its progress.
    pub fn set_stage(
        &self,
        id: &str,
        stage: &str,
        done: u64,
        total: u64,
    ) -> Result<(), DaemonError> {
        self.update(
            &format!(
                "UPDATE jobs SET stage=?2, stage_done=?3, stage_total=?4, updated_at={NOW} WHERE id=?1"
            ),
            params![id, stage, done as i64, total as i64],
        )
        .map(drop)
    }

    /// Progress within the running stage.
    pub fn set_stage_done(&self, id: &str, done: u64) -> Result<(), DaemonError> {
        self.update(
            "UPDATE jobs SET stage_done=?2 WHERE id=?1",
            params![id, done as i64],
        )
        .map(drop)
    }

    /// Records a finished stage with its duration.
    pub fn finish_stage(&self, id: &str, stage: &str, seconds: f64) -> Result<(), DaemonError> {
        let mut stages = self.job(id)?.stages;
        stages.push(StageTime {
            stage: stage.to_string(),
            seconds,
        });
        let json = serde_json::to_string(&stages).unwrap_or_else(|_| "[]".into());
        self.update(
            &format!("UPDATE jobs SET stages=?2, updated_at={NOW} WHERE id=?1"),
            params![id, json],
        )
        .map(drop)
    }

    /// Planning succeeded.
    pub fn set_planned(
        &self,
        id: &str,
        outputs: &[PathBuf],
        dat: Option<&Path>,
    ) -> Result<(), DaemonError> {
        let outputs = serde_json::to_string(outputs).unwrap_or_else(|_| "[]".into());
        self.update(
            &format!(
                "UPDATE jobs SET state='planned', stage=NULL, outputs=?2, dat=?3, \
                 planned_at={NOW}, updated_at={NOW} WHERE id=?1"
            ),
            params![id, outputs, dat.map(|d| d.to_string_lossy().into_owned())],
        )
        .map(drop)
    }

    /// Planning failed; the design went to `failed_dir`.
    pub fn set_failed(
        &self,
        id: &str,
        error: &str,
        help: Option<&str>,
        failed_dir: Option<&Path>,
    ) -> Result<(), DaemonError> {
        self.set_ended_unplanned(id, JobState::Failed, error, help, failed_dir)
    }

    /// The job ends without a plan (`state` failed or cancelled) for the reason `error`; the
    /// design went to `failed_dir`. Reasons are stored bounded.
    pub fn set_ended_unplanned(
        &self,
        id: &str,
        state: JobState,
        error: &str,
        help: Option<&str>,
        failed_dir: Option<&Path>,
    ) -> Result<(), DaemonError> {
        self.update(
            &format!(
                "UPDATE jobs SET state=?5, stage=NULL, error=?2, error_help=?3, \
                 failed_dir=?4, updated_at={NOW}, finished_at={NOW} WHERE id=?1"
            ),
            params![
                id,
                bounded(error, MAX_STORED_TEXT),
                help.map(|h| bounded(h, MAX_STORED_TEXT)),
                failed_dir.map(|d| d.to_string_lossy().into_owned()),
                state.as_str(),
            ],
        )
        .map(drop)
    }

    /// Planning could not run for a reason of the service's own (a folder it cannot write):
    /// the job goes back to the queue, the attempt does not count, and `reason` says why it
    /// waits.
    pub fn requeue(&self, id: &str, reason: &str) -> Result<(), DaemonError> {
        self.update(
            &format!(
                "UPDATE jobs SET state='queued', stage=NULL, stage_done=0, stage_total=0, \
                 stages='[]', plan_attempts=MAX(plan_attempts-1, 0), error=?2, error_help=NULL, \
                 updated_at={NOW} WHERE id=?1 AND state='planning'"
            ),
            params![id, bounded(reason, MAX_STORED_TEXT)],
        )
        .map(drop)
    }

    /// Knitting starts on `machine`.
    pub fn set_knitting(&self, id: &str, machine: &str) -> Result<(), DaemonError> {
        self.update(
            &format!(
                "UPDATE jobs SET state='knitting', machine=?2, error=NULL, error_help=NULL, \
                 finished_at=NULL, updated_at={NOW} WHERE id=?1"
            ),
            params![id, machine],
        )
        .map(drop)
    }

    /// The machine confirmed pass `pass` (course `course`).
    pub fn set_cursor(&self, id: &str, pass: u32, course: Option<u32>) -> Result<(), DaemonError> {
        self.update(
            &format!(
                "UPDATE jobs SET cursor_pass=?2, cursor_course=?3, updated_at={NOW} WHERE id=?1"
            ),
            params![id, pass, course],
        )
        .map(drop)
    }

    /// Knitting stopped before the end (kept resumable).
    pub fn set_interrupted(&self, id: &str, reason: &str) -> Result<(), DaemonError> {
        self.update(
            &format!("UPDATE jobs SET state='interrupted', error=?2, updated_at={NOW} WHERE id=?1"),
            params![id, reason],
        )
        .map(drop)
    }

    /// Spools a DAT delivery (once per file name: a second call is a no-op).
    pub fn add_delivery(
        &self,
        job_id: &str,
        file_name: &str,
        spool_path: &Path,
        size: u64,
        checksum: &str,
    ) -> Result<(), DaemonError> {
        self.update(
            "INSERT OR IGNORE INTO deliveries (job_id, file_name, spool_path, size, checksum) \
             VALUES (?1, ?2, ?3, ?4, ?5)",
            params![
                job_id,
                file_name,
                spool_path.to_string_lossy(),
                size as i64,
                checksum
            ],
        )
        .map(drop)
    }

    /// Deliveries not yet on the share (all of them, or only those due at `now_ms`).
    pub fn pending_deliveries(&self, due_at_ms: Option<i64>) -> Result<Vec<Delivery>, DaemonError> {
        let conn = self.conn();
        let mut stmt = conn
            .prepare(
                "SELECT id, job_id, file_name, spool_path, size, checksum, delivered, attempts, \
                 next_attempt_ms, last_error, delivered_at FROM deliveries \
                 WHERE delivered=0 AND next_attempt_ms <= ?1 ORDER BY id",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([due_at_ms.unwrap_or(i64::MAX)], delivery_from_row)
            .map_err(|e| self.err(e))?;
        rows.collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))
    }

    /// Every delivery, oldest first.
    pub fn deliveries(&self) -> Result<Vec<Delivery>, DaemonError> {
        let conn = self.conn();
        let mut stmt = conn
            .prepare(
                "SELECT id, job_id, file_name, spool_path, size, checksum, delivered, attempts, \
                 next_attempt_ms, last_error, delivered_at FROM deliveries ORDER BY id",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([], delivery_from_row)
            .map_err(|e| self.err(e))?;
        rows.collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))
    }

    /// Every delivery of one job.
    pub fn deliveries_of(&self, job_id: &str) -> Result<Vec<Delivery>, DaemonError> {
        let conn = self.conn();
        let mut stmt = conn
            .prepare(
                "SELECT id, job_id, file_name, spool_path, size, checksum, delivered, attempts, \
                 next_attempt_ms, last_error, delivered_at FROM deliveries \
                 WHERE job_id=?1 ORDER BY id",
            )
            .map_err(|e| self.err(e))?;
        let rows = stmt
            .query_map([job_id], delivery_from_row)
            .map_err(|e| self.err(e))?;
        rows.collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(e))
    }

    pub fn mark_delivered(&self, id: i64) -> Result<(), DaemonError> {
        self.update(
            &format!(
                "UPDATE deliveries SET delivered=1, attempts=attempts+1, last_error=NULL, \
                 delivered_at={NOW} WHERE id=?1"
            ),
            [id],
        )
        .map(drop)
    }

    pub fn mark_delivery_failed(
        &self,
        id: i64,
        error: &str,
        next_attempt_ms: i64,
    ) -> Result<(), DaemonError> {
        self.update(
            "UPDATE deliveries SET attempts=attempts+1, last_error=?2, next_attempt_ms=?3 WHERE id=?1",
            params![id, error, next_attempt_ms],
        )
        .map(drop)
    }
}

fn json_column<T: serde::de::DeserializeOwned + Default>(text: String) -> T {
    // These columns are written only by this module from serialised values; a damaged value
    // degrades to empty rather than hiding the whole job.
    serde_json::from_str(&text).unwrap_or_default()
}

fn job_from_row(r: &Row<'_>) -> rusqlite::Result<Job> {
    let state: String = r.get(2)?;
    Ok(Job {
        id: r.get(0)?,
        name: r.get(1)?,
        state: JobState::parse(&state).ok_or_else(|| {
            rusqlite::Error::FromSqlConversionFailure(
                2,
                rusqlite::types::Type::Text,
                format!("unknown job state {state:?}").into(),
            )
        })?,
        design_dir: PathBuf::from(r.get::<_, String>(3)?),
        out_dir: PathBuf::from(r.get::<_, String>(4)?),
        created_at: r.get(5)?,
        updated_at: r.get(6)?,
        planned_at: r.get(7)?,
        finished_at: r.get(8)?,
        stage: r.get(9)?,
        stage_done: r.get::<_, i64>(10)?.max(0) as u64,
        stage_total: r.get::<_, i64>(11)?.max(0) as u64,
        stages: json_column(r.get(12)?),
        plan_attempts: r.get(13)?,
        machine: r.get(14)?,
        cursor_pass: r.get(15)?,
        cursor_course: r.get(16)?,
        error: r.get(17)?,
        error_help: r.get(18)?,
        failed_dir: r.get::<_, Option<String>>(19)?.map(PathBuf::from),
        outputs: json_column(r.get(20)?),
        dat: r.get::<_, Option<String>>(21)?.map(PathBuf::from),
    })
}

fn delivery_from_row(r: &Row<'_>) -> rusqlite::Result<Delivery> {
    Ok(Delivery {
        id: r.get(0)?,
        job_id: r.get(1)?,
        file_name: r.get(2)?,
        spool_path: PathBuf::from(r.get::<_, String>(3)?),
        size: r.get::<_, i64>(4)?.max(0) as u64,
        checksum: r.get(5)?,
        delivered: r.get::<_, i64>(6)? != 0,
        attempts: r.get(7)?,
        next_attempt_ms: r.get(8)?,
        last_error: r.get(9)?,
        delivered_at: r.get(10)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn new_job(store: &Store, name: &str) -> Job {
        let id = format!("{name}-{}", store.jobs().unwrap().len());
        store
            .insert_job(
                &id,
                name,
                Path::new("/s").join(&id).as_path(),
                Path::new("/o"),
            )
            .unwrap()
    }

    #[test]
    fn jobs_are_listed_oldest_first_and_ids_are_unique() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("j.sqlite")).unwrap();
        let a = new_job(&store, "vest");
        let b = new_job(&store, "vest");
        assert_eq!(a.state, JobState::Queued);
        assert!(store.has_job(&a.id).unwrap());
        assert!(!store.has_job("other").unwrap());
        let ids: Vec<_> = store.jobs().unwrap().into_iter().map(|j| j.id).collect();
        assert_eq!(ids, vec![a.id.clone(), b.id]);
        assert!(store
            .insert_job(&a.id, "vest", Path::new("/x"), Path::new("/y"))
            .is_err());
    }

    #[test]
    fn recovery_replans_planning_and_interrupts_knitting_across_reopen() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j.sqlite");
        let (planning, knitting, done) = {
            let store = Store::open(&path).unwrap();
            let p = new_job(&store, "p");
            let k = new_job(&store, "k");
            let d = new_job(&store, "d");
            assert_eq!(store.take_queued().unwrap().unwrap().id, p.id);
            store.set_knitting(&k.id, "kh868").unwrap();
            store.set_cursor(&k.id, 41, Some(37)).unwrap();
            store.set_state(&d.id, JobState::Done).unwrap();
            (p.id, k.id, d.id)
            // dropped without any shutdown step, like a kill -9
        };
        let store = Store::open(&path).unwrap();
        let rec = store.recover(3).unwrap();
        assert_eq!(rec.replan, vec![planning.clone()]);
        assert_eq!(rec.interrupted, vec![knitting.clone()]);
        assert!(rec.gave_up.is_empty());
        assert_eq!(store.job(&planning).unwrap().state, JobState::Queued);
        let k = store.job(&knitting).unwrap();
        assert_eq!(k.state, JobState::Interrupted);
        assert_eq!((k.cursor_pass, k.cursor_course), (Some(41), Some(37)));
        assert_eq!(k.machine.as_deref(), Some("kh868"));
        assert_eq!(store.job(&done).unwrap().state, JobState::Done);
    }

    #[test]
    fn a_design_that_keeps_killing_the_planner_is_failed() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("j.sqlite")).unwrap();
        let job = new_job(&store, "poison");
        for _ in 0..2 {
            store.take_queued().unwrap().unwrap();
            assert_eq!(store.recover(3).unwrap().replan, vec![job.id.clone()]);
        }
        store.take_queued().unwrap().unwrap();
        assert_eq!(store.recover(3).unwrap().gave_up, vec![job.id.clone()]);
        let job = store.job(&job.id).unwrap();
        assert_eq!(job.state, JobState::Failed);
        assert!(job.error.unwrap().contains("cut short"));
    }

    #[test]
    fn stage_progress_and_plan_results_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("j.sqlite")).unwrap();
        let job = new_job(&store, "g");
        store.take_queued().unwrap();
        store.set_stage(&job.id, "field", 3, 10).unwrap();
        store.set_stage_done(&job.id, 7).unwrap();
        store.finish_stage(&job.id, "field", 1.5).unwrap();
        let j = store.job(&job.id).unwrap();
        assert_eq!(
            (j.stage.as_deref(), j.stage_done, j.stage_total),
            (Some("field"), 7, 10)
        );
        assert_eq!(
            j.stages,
            vec![StageTime {
                stage: "field".into(),
                seconds: 1.5
            }]
        );
        store
            .set_planned(
                &job.id,
                &[PathBuf::from("/o/a.png")],
                Some(Path::new("/o/p.dat")),
            )
            .unwrap();
        let j = store.job(&job.id).unwrap();
        assert_eq!(j.state, JobState::Planned);
        assert_eq!(j.outputs, vec![PathBuf::from("/o/a.png")]);
        assert_eq!(j.dat, Some(PathBuf::from("/o/p.dat")));
        assert_eq!(store.counts().unwrap(), vec![(JobState::Planned, 1)]);
    }

    #[test]
    fn transition_only_moves_from_the_expected_states() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("j.sqlite")).unwrap();
        let job = new_job(&store, "t");
        store.set_state(&job.id, JobState::Cancelled).unwrap();
        assert!(!store
            .transition(&job.id, &[JobState::Knitting], JobState::Paused)
            .unwrap());
        assert_eq!(store.job(&job.id).unwrap().state, JobState::Cancelled);
        assert!(matches!(
            store.set_state("nope", JobState::Done),
            Err(DaemonError::NoSuchJob { .. })
        ));
    }

    #[test]
    fn deliveries_are_spooled_once_and_retried_when_due() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("j.sqlite")).unwrap();
        store
            .add_delivery("j-1", "j-1.dat", Path::new("/sp/j-1.dat"), 10, "ab")
            .unwrap();
        store
            .add_delivery("j-1", "j-1.dat", Path::new("/sp/j-1.dat"), 10, "ab")
            .unwrap();
        let pending = store.pending_deliveries(Some(0)).unwrap();
        assert_eq!(pending.len(), 1);
        store
            .mark_delivery_failed(pending[0].id, "share missing", 5_000)
            .unwrap();
        assert!(store.pending_deliveries(Some(4_999)).unwrap().is_empty());
        assert_eq!(store.pending_deliveries(None).unwrap().len(), 1);
        store.mark_delivered(pending[0].id).unwrap();
        assert!(store.pending_deliveries(None).unwrap().is_empty());
        let d = &store.deliveries_of("j-1").unwrap()[0];
        assert!(d.delivered);
        assert_eq!(
            store.deliveries().unwrap(),
            store.deliveries_of("j-1").unwrap()
        );
        assert_eq!(d.attempts, 2);
    }
}
