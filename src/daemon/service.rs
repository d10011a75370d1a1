//! The running service: start-up (folders, store, recovery, API socket, first inbox scan,
//! READY), the main loop (inbox → claims → planning workers → DAT deliveries → status), and an
//! orderly stop.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{broadcast, oneshot, Notify, Semaphore};
use tokio::task::JoinHandle;

use super::api::{self, ApiState};
use super::client::ApiClient;
use super::config::{Config, WatchMode};
use super::error::DaemonError;
use super::inbox::{Claimer, Inbox};
use super::knitting::{DaemonEvent, Knitter, MachineHub};
use super::planning::{self, Planner, PlanningDirs};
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
}

impl RunningService {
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
    let router = api::router(ApiState {
        store: Arc::clone(&store),
        hub: Arc::clone(&hub),
        events: events.clone(),
        token: config.api.token.clone(),
    });
    let (api_stop, api_stopped) = oneshot::channel::<()>();
    let api = tokio::spawn(async move {
        let served = axum::serve(listener, router)
            .with_graceful_shutdown(async {
                let _ = api_stopped.await;
            })
            .await;
        if let Err(e) = served {
            tracing::error!(error = %e, "control API stopped");
        }
    });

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
        dirs: PlanningDirs {
            failed: config.paths.failed.clone(),
            spool: config.spool_dir(),
            share: config.share.dir.clone(),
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
    })
}

struct MainLoop {
    inbox: Inbox,
    claimer: Claimer,
    store: Arc<Store>,
    hub: Arc<MachineHub>,
    events: broadcast::Sender<DaemonEvent>,
    planner: Arc<dyn Planner>,
    workers: Arc<Semaphore>,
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
                _ = self.wake.notified() => {}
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
            if res.is_ok() {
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
        while let Ok(permit) = Arc::clone(&self.workers).try_acquire_owned() {
            let Some(job) = self.store.take_queued()? else {
                break;
            };
            self.publish(DaemonEvent::Job {
                job_id: job.id.clone(),
                state: JobState::Planning,
            });
            let (planner, store, dirs) = (
                Arc::clone(&self.planner),
                Arc::clone(&self.store),
                self.dirs.clone(),
            );
            let (events, wake) = (self.events.clone(), Arc::clone(&self.wake));
            tokio::task::spawn_blocking(move || {
                let _permit = permit;
                let span = tracing::info_span!("plan", job = %job.id);
                let _guard = span.enter();
                let progress_events = Some(events.clone());
                if let Err(e) = planning::run_planning_with_events(
                    &job,
                    planner.as_ref(),
                    &store,
                    &dirs,
                    progress_events,
                ) {
                    tracing::error!(error = %e, "planning could not be recorded");
                }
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
