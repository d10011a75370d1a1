//! Planning one claimed design: run the planner into a scratch folder, publish the outputs with
//! a rename, spool the DAT, or move the design to the failed folder with an `error.txt`.
//!
//! Runs on a blocking worker thread (never on the async runtime): planning is CPU-bound and may
//! take minutes.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::broadcast;

use crate::progress::Progress;

use super::error::DaemonError;
use super::knitting::DaemonEvent;
use super::spool;
use super::store::{Job, JobState, Store};

/// What a successful plan produced (paths inside the output folder it was given).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlanOutcome {
    pub outputs: Vec<PathBuf>,
    /// The Shima DAT file, if the design targets a V-bed.
    pub dat: Option<PathBuf>,
}

/// Why a design could not be planned, in words for the designer.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanFailure {
    /// What is wrong (with the chain of causes).
    pub message: String,
    /// How to fix it.
    pub help: Option<String>,
}

impl PlanFailure {
    /// From any diagnostic error (the pipeline's `PlanError`): the message with its causes, and
    /// the `help` hint.
    pub fn from_diagnostic(err: &(dyn miette::Diagnostic + 'static)) -> PlanFailure {
        let mut message = err.to_string();
        let mut source = err.source();
        while let Some(cause) = source {
            message.push_str(&format!("\n  caused by: {cause}"));
            source = cause.source();
        }
        PlanFailure {
            message,
            help: err.help().map(|h| h.to_string()),
        }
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

/// Writes pipeline progress into the job store and onto the event stream (throttled: `advance`
/// is called very often), and tells the pipeline when the job was cancelled.
pub struct StoreProgress {
    store: Arc<Store>,
    job_id: String,
    last_write: Mutex<Option<Instant>>,
    events: Option<broadcast::Sender<DaemonEvent>>,
    /// The current stage's name and total, for the events.
    stage: Mutex<(String, u64)>,
    /// When the store was last asked whether the job was cancelled, and the answer.
    cancel_check: Mutex<(Option<Instant>, bool)>,
}

impl StoreProgress {
    const EVERY: Duration = Duration::from_millis(250);

    pub fn new(store: Arc<Store>, job_id: &str) -> StoreProgress {
        StoreProgress {
            store,
            job_id: job_id.to_string(),
            last_write: Mutex::new(None),
            events: None,
            stage: Mutex::new((String::new(), 0)),
            cancel_check: Mutex::new((None, false)),
        }
    }

    /// Also publishes `DaemonEvent::Progress` on `events`.
    pub fn with_events(mut self, events: broadcast::Sender<DaemonEvent>) -> StoreProgress {
        self.events = Some(events);
        self
    }

    fn publish(&self, done: u64) {
        if let Some(events) = &self.events {
            let (stage, total) = self.stage.lock().unwrap_or_else(|p| p.into_inner()).clone();
            // No subscriber is normal.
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

    fn cancelled(&self) -> bool {
        let mut check = self.cancel_check.lock().unwrap_or_else(|p| p.into_inner());
        if check.1 || check.0.is_some_and(|t| t.elapsed() < Self::EVERY) {
            return check.1;
        }
        check.0 = Some(Instant::now());
        check.1 = self
            .store
            .job(&self.job_id)
            .is_ok_and(|job| job.state == JobState::Cancelled);
        check.1
    }

    fn finish_stage(&self, name: &str, seconds: f64) {
        tracing::info!(job = %self.job_id, stage = name, seconds, "stage finished");
        self.log_err(self.store.finish_stage(&self.job_id, name, seconds));
    }
}

/// Folders planning needs.
#[derive(Debug, Clone)]
pub struct PlanningDirs {
    pub failed: PathBuf,
    pub spool: PathBuf,
    /// `None`: no share configured, DAT files are not delivered.
    pub share: Option<PathBuf>,
}

/// Plans one job (already in state `planning`) to the end: planned, or failed — or nothing
/// when it was cancelled meanwhile (`knitd ctl cancel`): the scratch folder is removed, the design
/// stays in the job folder.
pub fn run_planning(
    job: &Job,
    planner: &dyn Planner,
    store: &Arc<Store>,
    dirs: &PlanningDirs,
) -> Result<(), DaemonError> {
    run_planning_with_events(job, planner, store, dirs, None)
}

/// [`run_planning`], publishing the planner's progress on `events`.
pub fn run_planning_with_events(
    job: &Job,
    planner: &dyn Planner,
    store: &Arc<Store>,
    dirs: &PlanningDirs,
    events: Option<broadcast::Sender<DaemonEvent>>,
) -> Result<(), DaemonError> {
    let scratch = job.out_dir.with_extension("partial");
    if scratch.exists() {
        fs::remove_dir_all(&scratch)
            .map_err(|e| DaemonError::io("clear the old scratch folder", &scratch, e))?;
    }
    fs::create_dir_all(&scratch)
        .map_err(|e| DaemonError::io("create the scratch folder", &scratch, e))?;
    let mut progress = StoreProgress::new(Arc::clone(store), &job.id);
    if let Some(events) = events {
        progress = progress.with_events(events);
    }
    let started = Instant::now();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        planner.plan(&job.design_dir, &scratch, &progress)
    }))
    .unwrap_or_else(|panic| {
        let what = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into());
        Err(PlanFailure {
            message: format!("the planner crashed: {what}"),
            help: Some("this is a bug in knitd, not in the design; please report it with the design attached".into()),
        })
    });
    if store.job(&job.id)?.state == JobState::Cancelled {
        let _ = fs::remove_dir_all(&scratch);
        tracing::info!(job = %job.id, seconds = started.elapsed().as_secs_f64(), "cancelled while planning");
        return Ok(());
    }
    match result {
        Ok(outcome) => {
            publish(job, &scratch, outcome, store, dirs)?;
            tracing::info!(job = %job.id, seconds = started.elapsed().as_secs_f64(), "planned");
            Ok(())
        }
        Err(failure) => {
            let _ = fs::remove_dir_all(&scratch);
            fail_job(job, &failure, store, &dirs.failed)
        }
    }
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
    tracing::warn!(job = %job.id, error = %failure.message, "design failed");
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
    store.set_failed(
        &job.id,
        &failure.message,
        failure.help.as_deref(),
        moved.as_deref(),
    )
}

/// The `error.txt` a designer reads.
pub fn error_text(job: &Job, failure: &PlanFailure) -> String {
    let mut text = format!(
        "knitd could not plan the design \"{}\" (job {}).\n\nWhat is wrong:\n  {}\n",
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
                Err(msg) => Err(PlanFailure {
                    message: msg.into(),
                    help: Some("fix line 3".into()),
                }),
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
        };
        (tmp, store, job, dirs)
    }

    #[test]
    fn success_publishes_outputs_and_spools_the_dat() {
        let (_tmp, store, job, dirs) = setup(true);
        run_planning(&job, &FakePlanner(Ok(())), &store, &dirs).unwrap();
        let job = store.job(&job.id).unwrap();
        assert_eq!(job.state, super::super::store::JobState::Planned);
        assert!(job.out_dir.join("knitting_map.json").is_file());
        assert!(!job.out_dir.with_extension("partial").exists());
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
        let failure = PlanFailure {
            message,
            help: None,
        };
        fail_job(&job, &failure, &store, &dirs.failed).unwrap();
        let text = fs::read_to_string(tmp.path().join("failed/vest/error.txt")).unwrap();
        let expected = format!(
            "{}/design.toml:5:19",
            tmp.path().join("failed/vest").display()
        );
        assert!(text.contains(&expected), "{text}");
    }

    /// Cancels its own job (as `knitd ctl cancel` would) and waits for the progress to say so,
    /// like the inverse design does between two simulation steps.
    struct CancelledWhilePlanning(Arc<Store>);

    impl Planner for CancelledWhilePlanning {
        fn plan(
            &self,
            _design_dir: &Path,
            out_dir: &Path,
            progress: &dyn Progress,
        ) -> Result<PlanOutcome, PlanFailure> {
            progress.stage("simulate all-firm", 10);
            fs::write(out_dir.join("half-done.txt"), b"x").unwrap();
            let job = self.0.job("vest-1").unwrap();
            assert!(!progress.cancelled());
            assert!(self
                .0
                .transition(&job.id, &[JobState::Planning], JobState::Cancelled)
                .unwrap());
            let start = Instant::now();
            while !progress.cancelled() {
                assert!(start.elapsed() < Duration::from_secs(10), "never cancelled");
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(PlanFailure {
                message: "the inverse design was cancelled".into(),
                help: None,
            })
        }
    }

    #[test]
    fn a_job_cancelled_while_planning_stops_and_publishes_nothing() {
        let (tmp, store, job, dirs) = setup(false);
        let (events, mut rx) = broadcast::channel(16);
        run_planning_with_events(
            &job,
            &CancelledWhilePlanning(Arc::clone(&store)),
            &store,
            &dirs,
            Some(events),
        )
        .unwrap();
        let after = store.job(&job.id).unwrap();
        assert_eq!(after.state, JobState::Cancelled);
        assert!(!job.out_dir.exists());
        assert!(!job.out_dir.with_extension("partial").exists());
        assert!(
            !tmp.path().join("failed").exists(),
            "a cancelled design is not failed"
        );
        assert!(job.design_dir.join("design.toml").is_file());
        match rx.try_recv().unwrap() {
            DaemonEvent::Progress {
                stage, done, total, ..
            } => assert_eq!((stage.as_str(), done, total), ("simulate all-firm", 0, 10)),
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn a_planner_panic_fails_the_job_instead_of_the_daemon() {
        let (tmp, store, job, dirs) = setup(false);
        run_planning(&job, &FakePlanner(Err("panic")), &store, &dirs).unwrap();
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
