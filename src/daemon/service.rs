//! The running service: start-up (folders, store, recovery, API socket, first inbox scan,
//! READY), the main loop (inbox → claims → planning workers → DAT deliveries → status), and an
//! orderly stop.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::{broadcast, oneshot, Notify, Semaphore};
use tokio::task::JoinHandle;

use super::api::{self, ApiState};
use super::client::ApiClient;
use super::config::{Config, WatchMode};
use super::error::DaemonError;
use super::http::{self, HttpLimits};
use super::inbox::{Claimer, Inbox};
use super::knitting::{DaemonEvent, Knitter, MachineHub};
use super::planning::{self, Planner, PlanningCancels, PlanningDirs};
use super::spool::{self, Backoff};
use super::store::{JobState, Store};
use super::systemd::{self, Heartbeat};

/// The pipeline and the machine driver the service uses.
#[derive(Clone)]
pub struct Backends {
    pub planner: Arc<dyn Planner>,
    pub knitter: Arc<dyn Knitter>,
}

/// A started service. Dropping it without [`RunningService::stop`] leaves it running until the
/// runtime ends (like a crash: the store is consistent either way).
pub struct RunningService {
    /// Where the control API listens (the real port when the config said port 0).
    pub addr: SocketAddr,
    pub store: Arc<Store>,
    pub hub: Arc<MachineHub>,
    pub events: broadcast::Sender<DaemonEvent>,
    pub config: Config,
    stop: Option<oneshot::Sender<()>>,
    main: JoinHandle<()>,
    api: JoinHandle<()>,
    api_stop: Option<oneshot::Sender<()>>,
    watchdog: Option<JoinHandle<()>>,
    heartbeat: Arc<Heartbeat>,
}

impl RunningService {
    /// Passes the main loop has made (an idle service makes one per poll interval).
    pub fn main_loop_passes(&self) -> u64 {
        self.heartbeat.count()
    }

    /// A client for this service's API.
    pub fn client(&self) -> ApiClient {
        ApiClient::new(self.addr, self.config.api.token.clone())
    }

    /// Orderly stop (SIGTERM): the main loop ends after finishing any DAT delivery in progress,
    /// knitting sessions are dropped (ports released, jobs interrupted at their saved cursor),
    /// the API closes. Planning threads cannot be interrupted: a job still planning stays
    /// `planning` and is planned again at the next start.
    pub async fn stop(mut self) {
        systemd::stopping();
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        let _ = (&mut self.main).await;
        self.hub.shutdown().await;
        if let Some(stop) = self.api_stop.take() {
            let _ = stop.send(());
        }
        // Event streams never end on their own; give plain requests a moment, then close.
        if tokio::time::timeout(Duration::from_secs(2), &mut self.api)
            .await
            .is_err()
        {
            self.api.abort();
        }
        if let Some(w) = self.watchdog.take() {
            w.abort();
        }
        tracing::info!("knitd stopped");
    }
}

fn create_dir(path: &Path) -> Result<(), DaemonError> {
    std::fs::create_dir_all(path).map_err(|e| DaemonError::io("create", path, e))
}

/// Starts the service. Returns once the store is recovered, the API socket is bound and the
/// inbox has been scanned once (this is when systemd gets READY=1).
pub async fn start(config: Config, backends: Backends) -> Result<RunningService, DaemonError> {
    for dir in [
        &config.paths.inbox,
        &config.paths.state,
        &config.jobs_dir(),
        &config.spool_dir(),
        &config.paths.output,
        &config.paths.failed,
    ] {
        create_dir(dir)?;
    }
    let store = Arc::new(Store::open(&config.store_path())?);
    let recovery = store.recover(config.planning.max_attempts)?;
    if recovery != Default::default() {
        tracing::warn!(
            replan = ?recovery.replan,
            interrupted = ?recovery.interrupted,
            gave_up = ?recovery.gave_up,
            "recovered jobs cut short by the last stop"
        );
    }
    planning::retire_given_up(&recovery.gave_up, &store, &config.paths.failed)?;
    let claimer = Claimer::new(
        &config.paths.inbox,
        &config.jobs_dir(),
        &config.paths.output,
    );
    claimer.recover(&store)?;

    let (events, _) = broadcast::channel(1024);
    let hub = MachineHub::new(
        &config.machines,
        Arc::clone(&store),
        Arc::clone(&backends.knitter),
        events.clone(),
        config.jobs_dir(),
    );
    let listener = tokio::net::TcpListener::bind(config.api.listen)
        .await
        .map_err(|source| DaemonError::Bind {
            listen: config.api.listen,
            source,
        })?;
    let addr = listener.local_addr().map_err(|source| DaemonError::Bind {
        listen: config.api.listen,
        source,
    })?;
    let addr_file = config.api_addr_file();
    crate::atomic::write_atomic(&addr_file, format!("{addr}\n").as_bytes())
        .map_err(|e| DaemonError::io("write", &addr_file, e))?;
    let cancels = Arc::new(PlanningCancels::default());
    let router = api::router(ApiState {
        store: Arc::clone(&store),
        hub: Arc::clone(&hub),
        events: events.clone(),
        token: config.api.token.clone(),
        cancels: Arc::clone(&cancels),
        paths: config.paths.clone(),
    });
    let (api_stop, api_stopped) = oneshot::channel::<()>();
    let limits = HttpLimits {
        max_connections: config.api.max_connections,
        header_timeout: Duration::from_secs_f64(config.api.header_timeout_seconds),
    };
    let api = tokio::spawn(http::serve(listener, router, limits, api_stopped));

    let mut main = MainLoop {
        inbox: Inbox::new(
            &config.paths.inbox,
            Duration::from_secs_f64(config.inbox.settle_seconds),
        ),
        claimer,
        store: Arc::clone(&store),
        hub: Arc::clone(&hub),
        events: events.clone(),
        planner: backends.planner,
        workers: Arc::new(Semaphore::new(config.planning.workers)),
        cancels,
        planning_backoff: Arc::new(Mutex::new(PlanningBackoff::default())),
        dirs: PlanningDirs {
            failed: config.paths.failed.clone(),
            spool: config.spool_dir(),
            share: config.share.dir.clone(),
            settle: Duration::from_secs_f64(config.inbox.settle_seconds),
        },
        backoff: Backoff {
            initial: Duration::from_secs_f64(config.share.retry_initial_seconds),
            max: Duration::from_secs_f64(config.share.retry_max_seconds),
        },
        delivering: None,
        wake: Arc::new(Notify::new()),
        heartbeat: Arc::new(Heartbeat::default()),
        last_status: String::new(),
    };
    main.iteration();
    let status = main.status_line();
    tracing::info!(api = %addr, inbox = %config.paths.inbox.display(), "knitd ready");
    systemd::ready(&status);
    main.last_status = status;
    let watchdog = systemd::spawn_watchdog(Arc::clone(&main.heartbeat));
    let heartbeat = Arc::clone(&main.heartbeat);
    let (stop, stopped) = oneshot::channel();
    let poll = Duration::from_secs_f64(config.inbox.poll_seconds);
    let watch = config.inbox.watch;
    let main = tokio::spawn(main.run(poll, watch, stopped));
    Ok(RunningService {
        addr,
        store,
        hub,
        events,
        config,
        stop: Some(stop),
        main,
        api,
        api_stop: Some(api_stop),
        watchdog,
        heartbeat,
    })
}

/// Whether an inbox event can mean a design arrived or changed. Reads are not: the loop's
/// own scan opens every folder of the inbox, and waking on those events made an empty inbox
/// spin a core (one scan, its events, the next scan, …).
fn wakes_the_loop(kind: &notify::EventKind) -> bool {
    use notify::event::{AccessKind, AccessMode, EventKind, MetadataKind, ModifyKind};
    match kind {
        EventKind::Access(AccessKind::Close(AccessMode::Write)) => true,
        EventKind::Access(_)
        | EventKind::Other
        | EventKind::Modify(ModifyKind::Metadata(MetadataKind::AccessTime)) => false,
        EventKind::Any | EventKind::Create(_) | EventKind::Modify(_) | EventKind::Remove(_) => true,
    }
}

/// The pause before planning is tried again after the service's own IO failed.
#[derive(Debug, Default)]
struct PlanningBackoff {
    failures: u32,
    until: Option<Instant>,
}

impl PlanningBackoff {
    fn waiting(&self) -> bool {
        self.until.is_some_and(|t| Instant::now() < t)
    }

    /// One more failure: the next delay (the share's retry delays, doubling).
    fn failed(&mut self, delays: Backoff) -> Duration {
        self.failures = self.failures.saturating_add(1);
        let delay = delays.delay(self.failures);
        self.until = Some(Instant::now() + delay);
        delay
    }

    fn succeeded(&mut self) {
        *self = PlanningBackoff::default();
    }
}

/// How long the loop waits after a wake-up before it scans, so a burst of events (a design
/// being copied in, planning workers finishing) costs one pass.
const EVENT_GATHER: Duration = Duration::from_millis(200);

struct MainLoop {
    inbox: Inbox,
    claimer: Claimer,
    store: Arc<Store>,
    hub: Arc<MachineHub>,
    events: broadcast::Sender<DaemonEvent>,
    planner: Arc<dyn Planner>,
    workers: Arc<Semaphore>,
    cancels: Arc<PlanningCancels>,
    /// Set when planning hit a problem of the service's own (an output folder it cannot write):
    /// no job is started before it passes.
    planning_backoff: Arc<Mutex<PlanningBackoff>>,
    dirs: PlanningDirs,
    backoff: Backoff,
    delivering: Option<JoinHandle<()>>,
    wake: Arc<Notify>,
    heartbeat: Arc<Heartbeat>,
    last_status: String,
}

impl MainLoop {
    async fn run(mut self, poll: Duration, watch: WatchMode, mut stop: oneshot::Receiver<()>) {
        // The watcher only wakes the loop early; the periodic scan is what decides, so a missed
        // event (or polling mode) costs at most one poll interval.
        let _watcher = match watch {
            WatchMode::Poll => None,
            WatchMode::Notify => self.watch_inbox(),
        };
        loop {
            tokio::select! {
                _ = &mut stop => break,
                _ = self.wake.notified() => {
                    // A copy into the inbox is a burst of events: gather it into one scan.
                    tokio::select! {
                        _ = &mut stop => break,
                        _ = tokio::time::sleep(EVENT_GATHER) => {}
                    }
                }
                _ = tokio::time::sleep(poll) => {}
            }
            self.iteration();
            let status = self.status_line();
            if status != self.last_status {
                systemd::status(&status);
                self.last_status = status;
            }
        }
        if let Some(delivery) = self.delivering.take() {
            // Finish the write in progress: the share never keeps a stray temporary file.
            let _ = delivery.await;
        }
    }

    fn watch_inbox(&self) -> Option<notify::RecommendedWatcher> {
        use notify::Watcher;
        let wake = Arc::clone(&self.wake);
        let watcher = notify::recommended_watcher(move |res: notify::Result<notify::Event>| {
            if res.is_ok_and(|event| wakes_the_loop(&event.kind)) {
                wake.notify_one();
            }
        });
        match watcher {
            Ok(mut w) => match w.watch(self.inbox.dir(), notify::RecursiveMode::Recursive) {
                Ok(()) => Some(w),
                Err(e) => {
                    tracing::warn!(error = %e, "cannot watch the inbox; polling only");
                    None
                }
            },
            Err(e) => {
                tracing::warn!(error = %e, "no file watcher available; polling only");
                None
            }
        }
    }

    fn publish(&self, event: DaemonEvent) {
        let _ = self.events.send(event);
    }

    /// One pass of the main loop. Errors are logged, never fatal: the next pass retries.
    fn iteration(&mut self) {
        if let Err(e) = self.take_inbox() {
            tracing::error!(error = %e, "inbox scan failed");
        }
        if let Err(e) = self.dispatch_planning() {
            tracing::error!(error = %e, "cannot start planning");
        }
        self.dispatch_delivery();
        self.heartbeat.beat();
    }

    fn take_inbox(&mut self) -> Result<(), DaemonError> {
        for design in self.inbox.scan(Instant::now())? {
            self.inbox.forget(&design.name);
            match self.claimer.claim(&design, &self.store) {
                Ok(Some(job)) => self.publish(DaemonEvent::Job {
                    job_id: job.id,
                    state: JobState::Queued,
                }),
                Ok(None) => tracing::info!(design = %design.name, "taken by another daemon"),
                Err(e) => tracing::error!(design = %design.name, error = %e, "cannot claim"),
            }
        }
        Ok(())
    }

    fn dispatch_planning(&mut self) -> Result<(), DaemonError> {
        if self.planning_backoff().waiting() {
            return Ok(());
        }
        while let Ok(permit) = Arc::clone(&self.workers).try_acquire_owned() {
            let Some(job) = self.store.take_queued()? else {
                break;
            };
            self.publish(DaemonEvent::Job {
                job_id: job.id.clone(),
                state: JobState::Planning,
            });
            let (planner, store, dirs, cancels) = (
                Arc::clone(&self.planner),
                Arc::clone(&self.store),
                self.dirs.clone(),
                Arc::clone(&self.cancels),
            );
            let (events, wake) = (self.events.clone(), Arc::clone(&self.wake));
            let backoff = Arc::clone(&self.planning_backoff);
            let delays = self.backoff;
            tokio::task::spawn_blocking(move || {
                let _permit = permit;
                let span = tracing::info_span!("plan", job = %job.id);
                let _guard = span.enter();
                let result = planning::run_planning(
                    &job,
                    planner.as_ref(),
                    &store,
                    &dirs,
                    &cancels,
                    Some(events.clone()),
                );
                let mut backoff = backoff.lock().unwrap_or_else(|p| p.into_inner());
                match result {
                    Ok(()) => backoff.succeeded(),
                    Err(e) => {
                        // Nothing about the design is decided: plan it again once the
                        // service's own trouble (a folder, the disk) may have passed.
                        let delay = backoff.failed(delays);
                        tracing::error!(
                            error = %e,
                            retry_in_seconds = delay.as_secs_f64(),
                            "planning could not run; the job waits in the queue"
                        );
                        let reason = format!(
                            "waiting to be planned: {e} (retrying in {:.0} s)",
                            delay.as_secs_f64()
                        );
                        if let Err(e) = store.requeue(&job.id, &reason) {
                            tracing::error!(error = %e, "cannot put the job back in the queue");
                        }
                    }
                }
                drop(backoff);
                if let Ok(done) = store.job(&job.id) {
                    let _ = events.send(DaemonEvent::Job {
                        job_id: done.id,
                        state: done.state,
                    });
                }
                wake.notify_one();
            });
        }
        Ok(())
    }

    fn planning_backoff(&self) -> std::sync::MutexGuard<'_, PlanningBackoff> {
        self.planning_backoff
            .lock()
            .unwrap_or_else(|p| p.into_inner())
    }

    fn dispatch_delivery(&mut self) {
        let Some(share) = self.dirs.share.clone() else {
            return;
        };
        if self.delivering.as_ref().is_some_and(|h| !h.is_finished()) {
            return;
        }
        let now = super::fsutil::now_ms();
        match self.store.pending_deliveries(Some(now)) {
            Ok(due) if due.is_empty() => return,
            Ok(_) => {}
            Err(e) => {
                tracing::error!(error = %e, "cannot read the spool");
                return;
            }
        }
        let (store, events, backoff) = (Arc::clone(&self.store), self.events.clone(), self.backoff);
        // Off the runtime: a hung network share must not stall the loop (or the watchdog).
        self.delivering = Some(tokio::task::spawn_blocking(
            move || match spool::deliver_due(&store, &share, backoff, now) {
                Ok(report) => {
                    let job_of = |name: &str| name.strip_suffix(".dat").unwrap_or(name).to_string();
                    for name in report.delivered {
                        let _ = events.send(DaemonEvent::Delivery {
                            job_id: job_of(&name),
                            file_name: name,
                            delivered: true,
                            error: None,
                        });
                    }
                    for (name, error) in report.failed {
                        let _ = events.send(DaemonEvent::Delivery {
                            job_id: job_of(&name),
                            file_name: name,
                            delivered: false,
                            error: Some(error),
                        });
                    }
                }
                Err(e) => tracing::error!(error = %e, "DAT delivery bookkeeping failed"),
            },
        ));
    }

    /// The one-line status for systemd (`systemctl status knitd`).
    fn status_line(&self) -> String {
        let mut parts = Vec::new();
        if let Ok(counts) = self.store.counts() {
            let active: Vec<String> = counts
                .iter()
                .filter(|(s, _)| {
                    !matches!(s, JobState::Done | JobState::Failed | JobState::Cancelled)
                })
                .map(|(s, n)| format!("{n} {s}"))
                .collect();
            parts.push(if active.is_empty() {
                "idle".to_string()
            } else {
                active.join(", ")
            });
        }
        if let Ok(backlog) = self.store.pending_deliveries(None) {
            if !backlog.is_empty() {
                parts.push(format!("{} DAT waiting for the share", backlog.len()));
            }
        }
        for m in self.hub.machines() {
            let link = serde_json::to_value(m.link)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default();
            parts.push(format!("{}: {link}", m.name));
        }
        parts.join("; ")
    }
}
