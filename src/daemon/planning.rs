//! Planning one claimed design: run the planner into a scratch folder, publish the outputs with
//! a rename, spool the DAT, or move the design to the failed folder with an `error.txt`.
//!
//! Runs on a blocking worker thread (never on the async runtime): planning is CPU-bound and may
//! take minutes.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::progress::Progress;

use tokio::sync::broadcast;

use super::error::DaemonError;
use super::knitting::DaemonEvent;
use super::spool;
use super::store::{Job, JobState, Store};
use crate::text::bounded;

/// What a successful plan produced (paths inside the output folder it was given).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlanOutcome {
    pub outputs: Vec<PathBuf>,
    /// The Shima DAT file, if the design targets a V-bed.
    pub dat: Option<PathBuf>,
}

/// Why a design could not be planned, in words for the designer.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlanFailure {
    /// What is wrong (with the chain of causes).
    pub message: String,
    /// How to fix it.
    pub help: Option<String>,
    /// The operator cancelled the job while it was being planned (not the design's fault).
    pub cancelled: bool,
}

/// The longest message or help text kept from a failure (they end up in `error.txt`, the job
/// store and API responses; the pipeline's own messages are far shorter, and anything quoting
/// a user's file is cut where it quotes).
pub const MAX_FAILURE_TEXT: usize = 4096;

impl PlanFailure {
    /// A failure with a message and a help hint, both bounded.
    pub fn new(message: impl Into<String>, help: Option<String>) -> PlanFailure {
        PlanFailure {
            message: bounded(&message.into(), MAX_FAILURE_TEXT).into_owned(),
            help: help.map(|h| bounded(&h, MAX_FAILURE_TEXT).into_owned()),
            cancelled: false,
        }
    }

    /// From any diagnostic error (the pipeline's `PlanError`): the message with its causes, and
    /// the `help` hint.
    pub fn from_diagnostic(err: &(dyn miette::Diagnostic + 'static)) -> PlanFailure {
        let mut message = err.to_string();
        let mut source = err.source();
        while let Some(cause) = source {
            message.push_str(&format!("\n  caused by: {cause}"));
            source = cause.source();
        }
        PlanFailure::new(message, err.help().map(|h| h.to_string()))
    }

    /// The operator cancelled planning.
    pub fn cancelled() -> PlanFailure {
        PlanFailure {
            message: "cancelled by the operator while it was being planned".into(),
            help: Some("copy the design into the inbox again to plan it".into()),
            cancelled: true,
        }
    }

    /// Refused before planning: the design would need more memory than planning may use.
    pub fn over_budget(estimate_bytes: u64, budget_bytes: u64) -> PlanFailure {
        let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
        PlanFailure::new(
            format!(
                "the design would need about {:.1} GiB of memory to plan, more than the planning budget of {:.1} GiB",
                gib(estimate_bytes),
                gib(budget_bytes)
            ),
            Some(
                "use larger stitches or a smaller garment (memory grows with the stitch count), \
                 or raise [planning] memory_limit_mb in the service config"
                    .into(),
            ),
        )
    }
}

/// Turns a design folder into a plan folder. The real implementation calls
/// `crate::pipeline::plan_to_dir`; tests use fakes.
pub trait Planner: Send + Sync + 'static {
    fn plan(
        &self,
        design_dir: &Path,
        out_dir: &Path,
        progress: &dyn Progress,
    ) -> Result<PlanOutcome, PlanFailure>;
}

/// Jobs whose planning the operator asked to stop (the planner looks between steps; the
/// child-process planner kills its child).
#[derive(Debug, Default)]
pub struct PlanningCancels(Mutex<BTreeSet<String>>);

impl PlanningCancels {
    fn ids(&self) -> std::sync::MutexGuard<'_, BTreeSet<String>> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Asks for job `id`'s planning to stop.
    pub fn request(&self, id: &str) {
        self.ids().insert(id.to_string());
    }

    pub fn is_requested(&self, id: &str) -> bool {
        self.ids().contains(id)
    }

    /// Forgets the request (the job has ended).
    pub fn clear(&self, id: &str) {
        self.ids().remove(id);
    }
}

/// Writes pipeline progress into the job store (throttled: `advance` is called very often).
pub struct StoreProgress {
    store: Arc<Store>,
    job_id: String,
    last_write: Mutex<Option<Instant>>,
    cancels: Arc<PlanningCancels>,
    /// The stage now, for the progress events.
    stage: Mutex<(String, u64)>,
    events: Option<broadcast::Sender<DaemonEvent>>,
}

impl StoreProgress {
    const EVERY: Duration = Duration::from_millis(250);

    pub fn new(store: Arc<Store>, job_id: &str, cancels: Arc<PlanningCancels>) -> StoreProgress {
        StoreProgress {
            store,
            job_id: job_id.to_string(),
            last_write: Mutex::new(None),
            cancels,
            stage: Mutex::new((String::new(), 0)),
            events: None,
        }
    }

    /// Also sends the progress as [`DaemonEvent::Progress`] on the daemon's event stream.
    pub fn with_events(mut self, events: broadcast::Sender<DaemonEvent>) -> StoreProgress {
        self.events = Some(events);
        self
    }

    fn publish(&self, done: u64) {
        if let Some(events) = &self.events {
            let (stage, total) = self.stage.lock().unwrap_or_else(|p| p.into_inner()).clone();
            // No subscriber is not an error.
            let _ = events.send(DaemonEvent::Progress {
                job_id: self.job_id.clone(),
                stage,
                done,
                total,
            });
        }
    }

    fn log_err(&self, result: Result<(), DaemonError>) {
        if let Err(e) = result {
            tracing::warn!(job = %self.job_id, error = %e, "cannot record progress");
        }
    }
}

impl Progress for StoreProgress {
    fn stage(&self, name: &str, total: u64) {
        tracing::info!(job = %self.job_id, stage = name, total, "stage started");
        self.log_err(self.store.set_stage(&self.job_id, name, 0, total));
        *self.last_write.lock().unwrap_or_else(|p| p.into_inner()) = Some(Instant::now());
        *self.stage.lock().unwrap_or_else(|p| p.into_inner()) = (name.to_string(), total);
        self.publish(0);
    }

    fn advance(&self, done: u64) {
        let mut last = self.last_write.lock().unwrap_or_else(|p| p.into_inner());
        if last.is_some_and(|t| t.elapsed() < Self::EVERY) {
            return;
        }
        *last = Some(Instant::now());
        drop(last);
        self.log_err(self.store.set_stage_done(&self.job_id, done));
        self.publish(done);
    }

    fn finish_stage(&self, name: &str, seconds: f64) {
        tracing::info!(job = %self.job_id, stage = name, seconds, "stage finished");
        self.log_err(self.store.finish_stage(&self.job_id, name, seconds));
    }

    fn cancelled(&self) -> bool {
        self.cancels.is_requested(&self.job_id)
    }
}

/// Folders planning needs.
#[derive(Debug, Clone)]
pub struct PlanningDirs {
    pub failed: PathBuf,
    pub spool: PathBuf,
    /// `None`: no share configured, DAT files are not delivered.
    pub share: Option<PathBuf>,
    /// The inbox's settle time: a design claimed without a `.ready` marker must stay
    /// unchanged for twice this long after planning starts before its plan is published.
    pub settle: Duration,
}

/// The folder a job's plan is written into before it is published by a rename: beside the
/// output folder (same file system), named after the whole job id, so no two jobs share one
/// (`coll7.lvl0-…` and `coll7.lvl2-…` once shared `coll7.partial`).
pub fn scratch_dir(out_dir: &Path) -> PathBuf {
    let mut name = out_dir.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    out_dir.with_file_name(name)
}

/// Plans one job (already in state `planning`) to the end: planned, failed or cancelled.
///
/// An `Err` is the service's own trouble (a folder it cannot create or rename into, a full
/// disk): nothing about the design is decided, and the caller puts the job back in the queue
/// to be tried again later.
pub fn run_planning(
    job: &Job,
    planner: &dyn Planner,
    store: &Arc<Store>,
    dirs: &PlanningDirs,
    cancels: &Arc<PlanningCancels>,
    events: Option<broadcast::Sender<DaemonEvent>>,
) -> Result<(), DaemonError> {
    let scratch = scratch_dir(&job.out_dir);
    if scratch.exists() {
        fs::remove_dir_all(&scratch)
            .map_err(|e| DaemonError::io("clear the old scratch folder", &scratch, e))?;
    }
    fs::create_dir_all(&scratch)
        .map_err(|e| DaemonError::io("create the scratch folder", &scratch, e))?;
    let mut progress = StoreProgress::new(Arc::clone(store), &job.id, Arc::clone(cancels));
    if let Some(events) = events {
        progress = progress.with_events(events);
    }
    let started = Instant::now();
    let design_before = super::fsutil::fingerprint(&job.design_dir).ok();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        planner.plan(&job.design_dir, &scratch, &progress)
    }))
    .unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into());
        Err(PlanFailure::new(
            format!("the planner crashed: {what}"),
            Some("this is a bug in knitd, not in the design; please report it with the design attached".into()),
        ))
    });
    let cancelled = cancels.is_requested(&job.id);
    let outcome = match result {
        Ok(_) if cancelled => Err(PlanFailure::cancelled()),
        other => other,
    };
    let recorded = match outcome {
        Ok(_) if !design_stayed_put(job, design_before, started, dirs.settle, cancels) => {
            // A copy into the inbox that stalled past the settle time and then went on
            // writing into the claimed folder: this plan is of a torn design.
            let _ = fs::remove_dir_all(&scratch);
            tracing::warn!(job = %job.id, "the design changed while it was planned; planning it again");
            store.requeue(
                &job.id,
                "the design changed while it was being planned (a copy still in progress?); \
                 planning it again — write a .ready file last to mark a design complete",
            )
        }
        Ok(outcome) => {
            let published = publish(job, &scratch, outcome, store, dirs);
            if published.is_ok() {
                tracing::info!(job = %job.id, seconds = started.elapsed().as_secs_f64(), "planned");
            }
            published
        }
        Err(failure) => {
            let _ = fs::remove_dir_all(&scratch);
            let state = if failure.cancelled {
                JobState::Cancelled
            } else {
                JobState::Failed
            };
            retire_design(job, &failure, store, &dirs.failed, state)
        }
    };
    if recorded.is_err() {
        let _ = fs::remove_dir_all(&scratch);
    }
    cancels.clear(&job.id);
    recorded
}

/// Whether the claimed design is unchanged since planning started. A design that came without
/// a `.ready` marker must also stay unchanged until `2 × settle` after that: the inbox only knew
/// it had been quiet for `settle`, and a copy that stalled longer may still be writing.
fn design_stayed_put(
    job: &Job,
    before: Option<super::fsutil::Fingerprint>,
    started: Instant,
    settle: Duration,
    cancels: &PlanningCancels,
) -> bool {
    let unchanged = || super::fsutil::fingerprint(&job.design_dir).ok() == before;
    if before.is_none() || !unchanged() {
        return false;
    }
    if job.design_dir.join(super::inbox::READY_MARKER).exists() {
        return true;
    }
    let until = started + settle * 2;
    while Instant::now() < until {
        if cancels.is_requested(&job.id) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(100).min(until - Instant::now()));
        if !unchanged() {
            return false;
        }
    }
    true
}

/// Cancels a job that has no plan yet: a queued job ends at once (its design goes to the
/// failed folder with the reason), a job being planned is stopped (its planner is told; the
/// child-process planner kills its child) and ends the same way. Returns `false` when the job
/// is past planning, so the caller hands the command to its knitting session instead.
pub fn cancel_unplanned(
    job_id: &str,
    store: &Store,
    cancels: &PlanningCancels,
    failed_root: &Path,
) -> Result<bool, DaemonError> {
    let job = store.job(job_id)?;
    match job.state {
        JobState::Queued => {
            // Taking it out of the queue first: no worker can start it meanwhile.
            if !store.transition(job_id, &[JobState::Queued], JobState::Planning)? {
                return cancel_unplanned(job_id, store, cancels, failed_root);
            }
            let job = store.job(job_id)?;
            retire_design(
                &job,
                &PlanFailure::cancelled(),
                store,
                failed_root,
                JobState::Cancelled,
            )?;
            Ok(true)
        }
        JobState::Planning => {
            cancels.request(job_id);
            Ok(true)
        }
        _ => Ok(false),
    }
}

/// Start-up: jobs the store gave up on (planning cut short `max_attempts` times) get their
/// design moved to the failed folder with the reason, like every other failed job.
pub fn retire_given_up(
    ids: &[String],
    store: &Store,
    failed_root: &Path,
) -> Result<(), DaemonError> {
    for id in ids {
        let job = store.job(id)?;
        let failure = PlanFailure::new(
            job.error
                .clone()
                .unwrap_or_else(|| "planning was cut short too many times".into()),
            job.error_help.clone(),
        );
        retire_design(&job, &failure, store, failed_root, JobState::Failed)?;
    }
    Ok(())
}

/// Renames the scratch folder into place, spools the DAT, records the job as planned.
fn publish(
    job: &Job,
    scratch: &Path,
    outcome: PlanOutcome,
    store: &Store,
    dirs: &PlanningDirs,
) -> Result<(), DaemonError> {
    if job.out_dir.exists() {
        // Left by an earlier attempt that was cut short after publishing.
        fs::remove_dir_all(&job.out_dir)
            .map_err(|e| DaemonError::io("replace the old output folder", &job.out_dir, e))?;
    }
    crate::atomic::rename_durable(scratch, &job.out_dir)
        .map_err(|e| DaemonError::io("publish the outputs to", &job.out_dir, e))?;
    let rebase = |p: &PathBuf| match p.strip_prefix(scratch) {
        Ok(rel) => job.out_dir.join(rel),
        Err(_) => p.clone(),
    };
    let outputs: Vec<PathBuf> = outcome.outputs.iter().map(rebase).collect();
    let dat = outcome.dat.as_ref().map(rebase);
    if let (Some(dat), Some(_)) = (&dat, &dirs.share) {
        spool::spool_dat(store, &dirs.spool, &job.id, dat)?;
    }
    store.set_planned(&job.id, &outputs, dat.as_deref())
}

/// Moves the design, untouched, to `failed/<name>/` with `error.txt`, and marks the job failed.
pub fn fail_job(
    job: &Job,
    failure: &PlanFailure,
    store: &Store,
    failed_root: &Path,
) -> Result<(), DaemonError> {
    retire_design(job, failure, store, failed_root, JobState::Failed)
}

/// Ends a job that will not be planned (`state` failed or cancelled): the design goes,
/// untouched, to `failed/<name>/` with an `error.txt` giving the reason, and the store records
/// the reason and the folder. Nothing of the design is lost.
pub fn retire_design(
    job: &Job,
    failure: &PlanFailure,
    store: &Store,
    failed_root: &Path,
    state: JobState,
) -> Result<(), DaemonError> {
    tracing::warn!(job = %job.id, error = %failure.message, %state, "design not planned");
    fs::create_dir_all(failed_root)
        .map_err(|e| DaemonError::io("create the failed folder", failed_root, e))?;
    let mut target = failed_root.join(super::fsutil::safe_name(&job.name));
    if target.exists() {
        target = failed_root.join(&job.id);
    }
    // Messages name files by the claimed copy's path; the designer finds them in `failed/`.
    let relocate = |text: &str| {
        text.replace(
            &*job.design_dir.to_string_lossy(),
            &target.to_string_lossy(),
        )
    };
    let failure = &PlanFailure {
        message: relocate(&failure.message),
        help: failure.help.as_deref().map(relocate),
        cancelled: failure.cancelled,
    };
    let moved = if job.design_dir.exists() {
        super::fsutil::move_dir(&job.design_dir, &target)
            .map_err(|e| DaemonError::io("move the failed design to", &target, e))?;
        Some(target.clone())
    } else {
        None
    };
    if let Some(dir) = &moved {
        let name = if dir.join("error.txt").exists() {
            "knitd-error.txt"
        } else {
            "error.txt"
        };
        let path = dir.join(name);
        crate::atomic::write_atomic(&path, error_text(job, failure).as_bytes())
            .map_err(|e| DaemonError::io("write", &path, e))?;
    }
    let _ = fs::remove_dir_all(scratch_dir(&job.out_dir));
    store.set_ended_unplanned(
        &job.id,
        state,
        &failure.message,
        failure.help.as_deref(),
        moved.as_deref(),
    )
}

/// The `error.txt` a designer reads.
pub fn error_text(job: &Job, failure: &PlanFailure) -> String {
    let headline = if failure.cancelled {
        "knitd did not finish planning the design"
    } else {
        "knitd could not plan the design"
    };
    let mut text = format!(
        "{headline} \"{}\" (job {}).\n\nWhat is wrong:\n  {}\n",
        job.name,
        job.id,
        failure.message.replace('\n', "\n  ")
    );
    if let Some(help) = &failure.help {
        text.push_str(&format!(
            "\nHow to fix it:\n  {}\n",
            help.replace('\n', "\n  ")
        ));
    }
    text.push_str(
        "\nThe design folder next to this file is exactly as it was dropped. Fix it and copy it \
         into the inbox again.\n",
    );
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    struct FakePlanner(Result<(), &'static str>);

    impl Planner for FakePlanner {
        fn plan(
            &self,
            design_dir: &Path,
            out_dir: &Path,
            progress: &dyn Progress,
        ) -> Result<PlanOutcome, PlanFailure> {
            progress.stage("load", 1);
            progress.advance(1);
            progress.finish_stage("load", 0.1);
            match self.0 {
                Ok(()) => {
                    let map = out_dir.join("knitting_map.json");
                    fs::write(&map, fs::read(design_dir.join("design.toml")).unwrap()).unwrap();
                    let dat = out_dir.join("program.dat");
                    fs::write(&dat, b"DAT").unwrap();
                    Ok(PlanOutcome {
                        outputs: vec![map, dat.clone()],
                        dat: Some(dat),
                    })
                }
                Err("panic") => panic!("index out of bounds"),
                Err(msg) => Err(PlanFailure::new(msg, Some("fix line 3".into()))),
            }
        }
    }

    fn setup(share: bool) -> (tempfile::TempDir, Arc<Store>, Job, PlanningDirs) {
        let tmp = tempfile::tempdir().unwrap();
        let design = tmp.path().join("jobs/vest-1/design");
        fs::create_dir_all(&design).unwrap();
        fs::write(design.join("design.toml"), b"name = 'vest'").unwrap();
        fs::create_dir_all(tmp.path().join("out")).unwrap();
        let store = Arc::new(Store::open(&tmp.path().join("j.sqlite")).unwrap());
        store
            .insert_job("vest-1", "vest", &design, &tmp.path().join("out/vest-1"))
            .unwrap();
        let job = store.take_queued().unwrap().unwrap();
        let dirs = PlanningDirs {
            failed: tmp.path().join("failed"),
            spool: tmp.path().join("spool"),
            share: share.then(|| tmp.path().join("share")),
            settle: Duration::ZERO,
        };
        (tmp, store, job, dirs)
    }

    #[test]
    fn success_publishes_outputs_and_spools_the_dat() {
        let (_tmp, store, job, dirs) = setup(true);
        run_planning(
            &job,
            &FakePlanner(Ok(())),
            &store,
            &dirs,
            &Default::default(),
            None,
        )
        .unwrap();
        let job = store.job(&job.id).unwrap();
        assert_eq!(job.state, super::super::store::JobState::Planned);
        assert!(job.out_dir.join("knitting_map.json").is_file());
        assert!(!scratch_dir(&job.out_dir).exists());
        assert_eq!(job.dat, Some(job.out_dir.join("program.dat")));
        assert_eq!(job.stages.len(), 1);
        let pending = store.pending_deliveries(None).unwrap();
        assert_eq!(pending.len(), 1);
        assert_eq!(fs::read(&pending[0].spool_path).unwrap(), b"DAT");
    }

    #[test]
    fn failure_moves_the_design_untouched_with_error_txt() {
        let (tmp, store, job, dirs) = setup(false);
        run_planning(
            &job,
            &FakePlanner(Err("design.toml line 3: bad TOML")),
            &store,
            &dirs,
            &Default::default(),
            None,
        )
        .unwrap();
        let failed = tmp.path().join("failed/vest");
        assert_eq!(
            fs::read(failed.join("design.toml")).unwrap(),
            b"name = 'vest'"
        );
        let text = fs::read_to_string(failed.join("error.txt")).unwrap();
        assert!(
            text.contains("line 3: bad TOML") && text.contains("fix line 3"),
            "{text}"
        );
        let job = store.job(&job.id).unwrap();
        assert_eq!(job.state, super::super::store::JobState::Failed);
        assert_eq!(job.failed_dir, Some(failed));
        assert_eq!(job.error_help.as_deref(), Some("fix line 3"));
    }

    #[test]
    fn paths_in_the_message_point_into_the_failed_folder() {
        let (tmp, store, job, dirs) = setup(false);
        let message = format!("{}/design.toml:5:19: extra `=`", job.design_dir.display());
        let failure = PlanFailure::new(message, None);
        fail_job(&job, &failure, &store, &dirs.failed).unwrap();
        let text = fs::read_to_string(tmp.path().join("failed/vest/error.txt")).unwrap();
        let expected = format!(
            "{}/design.toml:5:19",
            tmp.path().join("failed/vest").display()
        );
        assert!(text.contains(&expected), "{text}");
    }

    #[test]
    fn a_planner_panic_fails_the_job_instead_of_the_daemon() {
        let (tmp, store, job, dirs) = setup(false);
        run_planning(
            &job,
            &FakePlanner(Err("panic")),
            &store,
            &dirs,
            &Default::default(),
            None,
        )
        .unwrap();
        let text = fs::read_to_string(tmp.path().join("failed/vest/error.txt")).unwrap();
        assert!(text.contains("crashed: index out of bounds"), "{text}");
    }

    #[test]
    fn failure_text_from_a_diagnostic_has_causes_and_help() {
        #[derive(Debug, thiserror::Error, miette::Diagnostic)]
        #[error("mesh garment.obj is not a disk")]
        #[diagnostic(help("cut the mesh open along a seam"))]
        struct NotDisk {
            #[source]
            cause: std::io::Error,
        }
        let err = NotDisk {
            cause: std::io::Error::other("2 boundary loops"),
        };
        let f = PlanFailure::from_diagnostic(&err);
        assert_eq!(
            f.message,
            "mesh garment.obj is not a disk\n  caused by: 2 boundary loops"
        );
        assert_eq!(f.help.as_deref(), Some("cut the mesh open along a seam"));
    }
}
