//! Integration tests: daemon.
//!
//! `inproc::` runs the service in this process with fake planner and knitter (real SQLite, real
//! HTTP on loopback, real files); a crash is a runtime torn down without the stop sequence.
//! `process::` runs the real `knitd` binary. `full::` needs the design pipeline and the Brother
//! driver merged in (ignored until then).

use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Generous bound for "eventually"; tests fail by timing out, never by measuring speed.
const PATIENCE: Duration = Duration::from_secs(60);

pub(crate) fn eventually<T>(what: &str, mut probe: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + PATIENCE;
    loop {
        if let Some(v) = probe() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Writes a design folder atomically (hidden name, then rename) with a `.ready` marker.
pub(crate) fn drop_design(inbox: &Path, name: &str, toml: &str) -> PathBuf {
    let staging = inbox.join(format!(".{name}.tmp"));
    fs::create_dir_all(&staging).unwrap();
    fs::write(staging.join("design.toml"), toml).unwrap();
    fs::write(
        staging.join("garment.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    )
    .unwrap();
    fs::write(staging.join(".ready"), "").unwrap();
    let dest = inbox.join(name);
    fs::rename(&staging, &dest).unwrap();
    dest
}

pub(crate) mod inproc {
    use super::*;
    use std::sync::atomic::{AtomicU32, Ordering};
    use std::sync::Arc;

    use futures::future::BoxFuture;
    use knitd::daemon::api::{JobDetail, KnitBody, StatusView};
    use knitd::daemon::client::ApiClient;
    use knitd::daemon::config::{Config, MachineConfig};
    use knitd::daemon::{
        self, Backends, DaemonError, DaemonEvent, Job, JobState, KnitRequest, KnitResult, Knitter,
        PlanFailure, PlanOutcome, Planner, RunningService,
    };
    use knitd::machine::control::{KnitEvent, LinkState, OperatorCommand};
    use knitd::progress::Progress;
    use tokio::sync::{broadcast, mpsc};

    /// Plans by writing a few files derived from design.toml; `fail: <msg>` in the TOML fails.
    pub(crate) struct FakePlanner;

    impl Planner for FakePlanner {
        fn plan(
            &self,
            design: &Path,
            out: &Path,
            progress: &dyn Progress,
        ) -> Result<PlanOutcome, PlanFailure> {
            let toml = fs::read_to_string(design.join("design.toml")).map_err(|e| {
                PlanFailure::new(
                    format!("design.toml: {e}"),
                    Some("put a design.toml in the design folder".into()),
                )
            })?;
            if let Some(msg) = toml.lines().find_map(|l| l.strip_prefix("fail: ")) {
                return Err(PlanFailure::new(msg, Some(format!("fix: {msg}"))));
            }
            for (stage, total) in [("load", 1u64), ("field", 100), ("courses", 10)] {
                progress.stage(stage, total);
                for i in 0..=total {
                    progress.advance(i);
                }
                progress.finish_stage(stage, 0.0);
            }
            let dat: Vec<u8> = toml.bytes().cycle().take(200_000).collect();
            let files = [
                ("knitting_map.json", b"{}".to_vec()),
                ("report.json", br#"{"courses": 5}"#.to_vec()),
                ("needles.jsonl", b"{}\n".to_vec()),
                ("program.dat", dat),
            ];
            let mut outputs = Vec::new();
            for (name, bytes) in files {
                fs::write(out.join(name), bytes).unwrap();
                outputs.push(out.join(name));
            }
            Ok(PlanOutcome {
                outputs,
                dat: Some(out.join("program.dat")),
            })
        }
    }

    /// Never returns (a planner still running when the daemon dies).
    struct HangingPlanner(Arc<AtomicU32>);

    impl Planner for HangingPlanner {
        fn plan(
            &self,
            _: &Path,
            _: &Path,
            progress: &dyn Progress,
        ) -> Result<PlanOutcome, PlanFailure> {
            progress.stage("field", 10);
            self.0.fetch_add(1, Ordering::SeqCst);
            loop {
                std::thread::park();
            }
        }
    }

    /// Knits `passes` passes; `stepped` waits for a `step` command before each pass. The cursor
    /// file holds the last pass done; resuming from it needs `confirm_resume` unless auto.
    pub(crate) struct FakeKnitter {
        pub(crate) passes: u32,
        pub(crate) stepped: bool,
    }

    impl Knitter for FakeKnitter {
        fn knit(
            &self,
            req: KnitRequest,
            mut commands: mpsc::Receiver<OperatorCommand>,
            events: broadcast::Sender<KnitEvent>,
        ) -> BoxFuture<'static, Result<KnitResult, String>> {
            let (passes, stepped) = (self.passes, self.stepped);
            Box::pin(async move {
                let start = fs::read_to_string(&req.cursor_path)
                    .ok()
                    .and_then(|s| s.trim().parse::<u32>().ok())
                    .map_or(0, |p| p + 1);
                let _ = events.send(KnitEvent::Link {
                    state: LinkState::Knitting,
                    detail: req.machine.port.clone(),
                });
                if start > 0 && !req.auto_confirm {
                    // Like the real driver: commands sent before it asks are not kept.
                    while commands.try_recv().is_ok() {}
                    let _ = events.send(KnitEvent::NeedsConfirmation {
                        pass: start,
                        course: Some(start),
                    });
                    loop {
                        match commands.recv().await {
                            Some(OperatorCommand::ConfirmResume) => break,
                            Some(OperatorCommand::Cancel) | None => {
                                return Ok(KnitResult::Cancelled { pass: start })
                            }
                            Some(_) => {}
                        }
                    }
                }
                for pass in start..passes {
                    if stepped {
                        loop {
                            match commands.recv().await {
                                Some(OperatorCommand::Step) => break,
                                Some(OperatorCommand::Cancel) | None => {
                                    return Ok(KnitResult::Cancelled { pass })
                                }
                                Some(_) => {}
                            }
                        }
                    } else {
                        tokio::task::yield_now().await;
                    }
                    knitd::atomic::write_atomic(&req.cursor_path, pass.to_string().as_bytes())
                        .map_err(|e| e.to_string())?;
                    let _ = events.send(KnitEvent::PassDone {
                        pass,
                        course: Some(pass),
                    });
                }
                let _ = events.send(KnitEvent::Finished);
                Ok(KnitResult::Finished)
            })
        }
    }

    pub(crate) fn backends(planner: Arc<dyn Planner>, knitter: FakeKnitter) -> Backends {
        Backends {
            planner,
            knitter: Arc::new(knitter),
        }
    }

    pub(crate) fn config(root: &Path, share: bool) -> Config {
        let mut c = Config::default();
        c.paths.inbox = root.join("inbox");
        c.paths.state = root.join("state");
        c.paths.output = root.join("output");
        c.paths.failed = root.join("failed");
        c.inbox.poll_seconds = 0.05;
        c.inbox.settle_seconds = 0.3;
        c.share.retry_initial_seconds = 0.05;
        c.share.retry_max_seconds = 0.2;
        c.planning.workers = 2;
        if share {
            c.share.dir = Some(root.join("share"));
        }
        c.api.listen = "127.0.0.1:0".parse().unwrap();
        c.machines.push(MachineConfig {
            name: "m1".into(),
            profile: "kh868".into(),
            port: "mock".into(),
            mock_speed: 150.0,
            reset: Default::default(),
            boot_ms: 2000,
        });
        c
    }

    /// One service on its own runtime.
    pub(crate) struct Daemon {
        rt: tokio::runtime::Runtime,
        svc: Option<RunningService>,
        paths: knitd::daemon::config::PathsConfig,
    }

    impl Daemon {
        pub(crate) fn start(config: Config, backends: Backends) -> Daemon {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
                .unwrap();
            let paths = config.paths.clone();
            let svc = rt.block_on(daemon::start(config, backends)).unwrap();
            Daemon {
                rt,
                svc: Some(svc),
                paths,
            }
        }

        pub(crate) fn svc(&self) -> &RunningService {
            self.svc.as_ref().unwrap()
        }

        pub(crate) fn client(&self) -> ApiClient {
            self.svc().client()
        }

        pub(crate) fn get<T: serde::de::DeserializeOwned>(
            &self,
            path: &str,
        ) -> Result<T, DaemonError> {
            self.rt.block_on(self.client().get(path))
        }

        pub(crate) fn post<T: serde::de::DeserializeOwned>(
            &self,
            path: &str,
            body: &impl serde::Serialize,
        ) -> Result<T, DaemonError> {
            self.rt
                .block_on(self.client().request("POST", path, Some(body)))
        }

        pub(crate) fn command(&self, id: &str, cmd: OperatorCommand) {
            let _: Job = self.post(&format!("/v1/jobs/{id}/command"), &cmd).unwrap();
        }

        /// Every job as the API gives it, its paths (relative to the configured folders in
        /// the API, which this checks) joined back onto those folders for the test to read.
        pub(crate) fn jobs(&self) -> Vec<Job> {
            let jobs: Vec<Job> = self.get("/v1/jobs").unwrap();
            jobs.into_iter().map(|j| self.on_disk(j)).collect()
        }

        pub(crate) fn on_disk(&self, mut job: Job) -> Job {
            let relative = |p: &Path| {
                assert!(
                    p.is_relative(),
                    "the API gave {job_id}'s path {p:?} whole",
                    job_id = job.id
                );
            };
            relative(&job.design_dir);
            relative(&job.out_dir);
            job.design_dir = self.paths.state.join(&job.design_dir);
            job.out_dir = self.paths.output.join(&job.out_dir);
            if let Some(f) = &job.failed_dir {
                relative(f);
                job.failed_dir = Some(self.paths.failed.join(f));
            }
            for o in job.outputs.iter().chain(job.dat.iter()) {
                relative(o);
            }
            job.outputs = job.outputs.iter().map(|o| job.out_dir.join(o)).collect();
            job.dat = job.dat.as_ref().map(|d| job.out_dir.join(d));
            job
        }

        pub(crate) fn wait_for(&self, what: &str, pick: impl Fn(&Job) -> bool) -> Job {
            eventually(what, || self.jobs().into_iter().find(|j| pick(j)))
        }

        pub(crate) fn events(&self) -> broadcast::Receiver<DaemonEvent> {
            self.svc().events.subscribe()
        }

        /// Orderly stop (SIGTERM path).
        pub(crate) fn stop(mut self) {
            let svc = self.svc.take().unwrap();
            self.rt.block_on(svc.stop());
        }

        /// Like `kill -9`: every task dropped where it stands, no stop sequence.
        pub(crate) fn crash(mut self) {
            drop(self.svc.take());
            self.rt.shutdown_background();
        }
    }

    knitd_test!(
        drop_a_design_get_it_planned_knitted_and_the_dat_on_the_share,
        |dir| {
            fs::create_dir(dir.join("share")).unwrap();
            let d = Daemon::start(
                config(dir, true),
                backends(
                    Arc::new(FakePlanner),
                    FakeKnitter {
                        passes: 6,
                        stepped: false,
                    },
                ),
            );
            drop_design(&dir.join("inbox"), "vest", "name = 'vest'\n");
            let job = d.wait_for("planned", |j| {
                j.name == "vest" && j.state == JobState::Planned
            });
            let detail: JobDetail = d.get(&format!("/v1/jobs/{}", job.id)).unwrap();
            assert_eq!(detail.report, Some(serde_json::json!({"courses": 5})));
            assert_eq!(detail.job.stages.len(), 3, "stage progress recorded");
            assert!(job.out_dir.join("needles.jsonl").is_file());
            let started: Job = d
                .post(
                    &format!("/v1/jobs/{}/knit", job.id),
                    &KnitBody {
                        machine: "m1".into(),
                        auto_confirm: false,
                    },
                )
                .unwrap();
            assert_eq!(started.machine.as_deref(), Some("m1"));
            let done = d.wait_for("done", |j| j.id == job.id && j.state == JobState::Done);
            assert_eq!(done.cursor_pass, Some(5));
            let share_file = dir.join("share").join(format!("{}.dat", job.id));
            eventually("DAT on the share", || share_file.is_file().then_some(()));
            assert_eq!(
                fs::read(&share_file).unwrap(),
                fs::read(job.out_dir.join("program.dat")).unwrap()
            );
            // The file is renamed onto the share before the store records the delivery.
            let status: StatusView = eventually("the delivery recorded", || {
                let status: StatusView = d.get("/v1/status").unwrap();
                status.spool_backlog.is_empty().then_some(status)
            });
            assert_eq!(status.jobs.get("done"), Some(&1));
            d.stop();
        }
    );

    knitd_test!(
        the_share_missing_then_back_gets_the_dat_once_intact,
        |dir| {
            let d = Daemon::start(
                config(dir, true),
                backends(
                    Arc::new(FakePlanner),
                    FakeKnitter {
                        passes: 1,
                        stepped: false,
                    },
                ),
            );
            let mut events = d.events();
            drop_design(&dir.join("inbox"), "coat", "name = 'coat'\n");
            let job = d.wait_for("planned", |j| j.state == JobState::Planned);
            let status: StatusView = eventually("a failed delivery attempt", || {
                let s: StatusView = d.get("/v1/status").unwrap();
                (s.spool_backlog.len() == 1 && s.spool_backlog[0].attempts >= 2).then_some(s)
            });
            assert!(status.spool_backlog[0]
                .last_error
                .as_deref()
                .unwrap()
                .contains("missing"));
            fs::create_dir(dir.join("share")).unwrap();
            let name = format!("{}.dat", job.id);
            eventually("delivery", || {
                let s: StatusView = d.get("/v1/status").unwrap();
                s.spool_backlog.is_empty().then_some(())
            });
            let names: Vec<_> = fs::read_dir(dir.join("share"))
                .unwrap()
                .map(|e| e.unwrap().file_name())
                .collect();
            assert_eq!(
                names,
                vec![std::ffi::OsString::from(&name)],
                "one file, no temporary left"
            );
            assert_eq!(
                fs::read(dir.join("share").join(&name)).unwrap(),
                fs::read(job.out_dir.join("program.dat")).unwrap()
            );
            // Restart: nothing is delivered again.
            d.stop();
            let before = fs::metadata(dir.join("share").join(&name))
                .unwrap()
                .modified()
                .unwrap();
            let d = Daemon::start(
                config(dir, true),
                backends(
                    Arc::new(FakePlanner),
                    FakeKnitter {
                        passes: 1,
                        stepped: false,
                    },
                ),
            );
            let detail: JobDetail = d.get(&format!("/v1/jobs/{}", job.id)).unwrap();
            assert_eq!(detail.deliveries.len(), 1);
            assert!(detail.deliveries[0].delivered);
            let mut delivered = 0;
            while let Ok(ev) = events.try_recv() {
                delivered += matches!(
                    ev,
                    DaemonEvent::Delivery {
                        delivered: true,
                        ..
                    }
                ) as u32;
            }
            assert_eq!(delivered, 1);
            assert_eq!(
                before,
                fs::metadata(dir.join("share").join(&name))
                    .unwrap()
                    .modified()
                    .unwrap()
            );
            d.stop();
        }
    );

    knitd_test!(
        malformed_designs_fail_with_their_message_while_a_good_job_knits,
        |dir| {
            let d = Daemon::start(
                config(dir, false),
                backends(
                    Arc::new(FakePlanner),
                    FakeKnitter {
                        passes: 4,
                        stepped: true,
                    },
                ),
            );
            drop_design(&dir.join("inbox"), "good", "name = 'good'\n");
            let good = d.wait_for("planned", |j| {
                j.name == "good" && j.state == JobState::Planned
            });
            let _: Job = d
                .post(
                    &format!("/v1/jobs/{}/knit", good.id),
                    &KnitBody {
                        machine: "m1".into(),
                        auto_confirm: false,
                    },
                )
                .unwrap();
            d.command(&good.id, OperatorCommand::Step);
            let bad = [
                ("bad-toml", "fail: design.toml line 2: expected `=`"),
                ("no-mesh", "fail: garment.obj not found"),
                (
                    "not-disk",
                    "fail: the garment mesh is not a disk (2 boundary loops)",
                ),
                (
                    "too-wide",
                    "fail: the map is 240 wales wide; the kh868 has 200 needles",
                ),
            ];
            for (name, toml) in bad {
                drop_design(&dir.join("inbox"), name, toml);
            }
            // A folder with only a .ready marker and no design.toml fails too.
            fs::create_dir(dir.join("inbox/empty")).unwrap();
            fs::write(dir.join("inbox/empty/.ready"), "").unwrap();
            for (name, toml) in bad {
                let job = d.wait_for(name, |j| j.name == name && j.state == JobState::Failed);
                let text =
                    fs::read_to_string(dir.join("failed").join(name).join("error.txt")).unwrap();
                let msg = toml.strip_prefix("fail: ").unwrap();
                assert!(
                    text.contains(msg) && text.contains(&format!("fix: {msg}")),
                    "{text}"
                );
                assert_eq!(
                    fs::read_to_string(dir.join("failed").join(name).join("design.toml")).unwrap(),
                    toml,
                    "untouched"
                );
                assert_eq!(job.error.as_deref(), Some(msg));
            }
            d.wait_for("empty failed", |j| {
                j.name == "empty" && j.state == JobState::Failed
            });
            assert!(fs::read_to_string(dir.join("failed/empty/error.txt"))
                .unwrap()
                .contains("design.toml"));
            let j = d.wait_for("good still knitting", |j| j.id == good.id);
            assert_eq!(j.state, JobState::Knitting);
            for _ in 0..3 {
                d.command(&good.id, OperatorCommand::Step);
            }
            let done = d.wait_for("good done", |j| {
                j.id == good.id && j.state == JobState::Done
            });
            assert_eq!(done.cursor_pass, Some(3));
            d.stop();
        }
    );

    knitd_test!(same_names_and_slow_copies, |dir| {
        let mut c = config(dir, false);
        c.inbox.settle_seconds = 2.0;
        let d = Daemon::start(
            c,
            backends(
                Arc::new(FakePlanner),
                FakeKnitter {
                    passes: 1,
                    stepped: false,
                },
            ),
        );
        let inbox = dir.join("inbox");
        drop_design(&inbox, "twin", "name = 'twin'\n");
        d.wait_for("first twin", |j| {
            j.name == "twin" && j.state == JobState::Planned
        });
        drop_design(&inbox, "twin", "name = 'twin'\n");
        eventually("second twin", || {
            (d.jobs()
                .iter()
                .filter(|j| j.name == "twin" && j.state == JobState::Planned)
                .count()
                == 2)
                .then_some(())
        });
        // A slow copy without marker: design.toml first, the mesh in pieces.
        let slow = inbox.join("slow");
        fs::create_dir(&slow).unwrap();
        fs::write(slow.join("design.toml"), "name = 'slow'\n").unwrap();
        let mut mesh = String::new();
        for i in 0..8 {
            mesh.push_str(&format!("v {i} 0 0\n"));
            fs::write(slow.join("garment.obj"), &mesh).unwrap();
            assert!(
                !d.jobs().iter().any(|j| j.name == "slow"),
                "taken while still being copied"
            );
            std::thread::sleep(Duration::from_millis(150));
        }
        let job = d.wait_for("slow planned", |j| {
            j.name == "slow" && j.state == JobState::Planned
        });
        assert_eq!(
            fs::read_to_string(job.design_dir.join("garment.obj")).unwrap(),
            mesh
        );
        let ids: std::collections::HashSet<_> = d.jobs().into_iter().map(|j| j.id).collect();
        assert_eq!(ids.len(), 3);
        d.stop();
    });

    knitd_test!(crash_while_planning_and_knitting_then_restart, |dir| {
        let hung = Arc::new(AtomicU32::new(0));
        fs::create_dir(dir.join("share")).unwrap();
        // First life: killed while knitting, after pass 1.
        let d = Daemon::start(
            config(dir, true),
            backends(
                Arc::new(FakePlanner),
                FakeKnitter {
                    passes: 5,
                    stepped: true,
                },
            ),
        );
        drop_design(&dir.join("inbox"), "knit-me", "name = 'k'\n");
        let knit = d.wait_for("planned", |j| j.state == JobState::Planned);
        let _: Job = d
            .post(
                &format!("/v1/jobs/{}/knit", knit.id),
                &KnitBody {
                    machine: "m1".into(),
                    auto_confirm: false,
                },
            )
            .unwrap();
        d.command(&knit.id, OperatorCommand::Step);
        d.command(&knit.id, OperatorCommand::Step);
        d.wait_for("cursor at pass 1", |j| {
            j.id == knit.id && j.cursor_pass == Some(1)
        });
        d.crash();
        // Second life with a planner that never finishes: crash while planning.
        let d = Daemon::start(
            config(dir, true),
            backends(
                Arc::new(HangingPlanner(Arc::clone(&hung))),
                FakeKnitter {
                    passes: 5,
                    stepped: true,
                },
            ),
        );
        drop_design(&dir.join("inbox"), "plan-me", "name = 'p'\n");
        let plan = d.wait_for("planning", |j| {
            j.name == "plan-me" && j.state == JobState::Planning
        });
        eventually("planner running", || {
            (hung.load(Ordering::SeqCst) == 1).then_some(())
        });
        d.crash();
        // Third life: planning is redone, knitting waits for the operator at its saved course.
        let d = Daemon::start(
            config(dir, true),
            backends(
                Arc::new(FakePlanner),
                FakeKnitter {
                    passes: 5,
                    stepped: true,
                },
            ),
        );
        let replanned = d.wait_for("replanned", |j| {
            j.id == plan.id && j.state == JobState::Planned
        });
        assert_eq!(replanned.plan_attempts, 2);
        let k = d.wait_for("interrupted", |j| j.id == knit.id);
        assert_eq!((k.state, k.cursor_pass), (JobState::Interrupted, Some(1)));
        assert_eq!(d.jobs().len(), 2, "nothing lost, nothing duplicated");
        let mut events = d.events();
        d.command(&knit.id, OperatorCommand::ConfirmResume);
        // The session asks to confirm pass 2; the daemon answers with the operator's yes.
        let asked = eventually("confirmation asked", || match events.try_recv() {
            Ok(DaemonEvent::Knit {
                event: KnitEvent::NeedsConfirmation { pass, .. },
                ..
            }) => Some(pass),
            _ => None,
        });
        assert_eq!(asked, 2);
        for _ in 0..3 {
            d.command(&knit.id, OperatorCommand::Step);
        }
        d.wait_for("done", |j| j.id == knit.id && j.state == JobState::Done);
        let mut passes = Vec::new();
        while let Ok(ev) = events.try_recv() {
            if let DaemonEvent::Knit {
                event: KnitEvent::PassDone { pass, .. },
                ..
            } = ev
            {
                passes.push(pass);
            }
        }
        assert_eq!(
            passes,
            vec![2, 3, 4],
            "resumed at the saved course, no pass twice"
        );
        // Each DAT once on the share.
        eventually("both DATs", || {
            (fs::read_dir(dir.join("share")).unwrap().count() == 2).then_some(())
        });
        d.stop();
    });

    knitd_test!(api_errors_and_token, |dir| {
        let mut c = config(dir, false);
        c.api.token = Some("s3cret".into());
        let d = Daemon::start(
            c,
            backends(
                Arc::new(FakePlanner),
                FakeKnitter {
                    passes: 1,
                    stepped: false,
                },
            ),
        );
        let addr = d.svc().addr;
        for token in [None, Some("wrong".to_string())] {
            let client = ApiClient::new(addr, token);
            match d.rt.block_on(client.get::<StatusView>("/v1/status")) {
                Err(DaemonError::Api { status, .. }) => assert_eq!(status, 401),
                other => panic!("expected 401, got {other:?}"),
            }
        }
        let status: StatusView = d.get("/v1/status").unwrap();
        assert_eq!(status.machines.len(), 1);
        match d.get::<JobDetail>("/v1/jobs/nope") {
            Err(DaemonError::Api { status, .. }) => assert_eq!(status, 404),
            other => panic!("expected 404, got {other:?}"),
        }
        drop_design(&dir.join("inbox"), "x", "name = 'x'\n");
        let job = d.wait_for("planned", |j| j.state == JobState::Planned);
        match d.post::<Job>(
            &format!("/v1/jobs/{}/knit", job.id),
            &KnitBody {
                machine: "nope".into(),
                auto_confirm: false,
            },
        ) {
            Err(DaemonError::Api { status, .. }) => assert_eq!(status, 404),
            other => panic!("expected 404, got {other:?}"),
        }
        match d.post::<Job>(
            &format!("/v1/jobs/{}/command", job.id),
            &OperatorCommand::Pause,
        ) {
            Err(DaemonError::Api { status, hint, .. }) => {
                assert_eq!(status, 409);
                assert!(hint.contains("knitd ctl knit"));
            }
            other => panic!("expected 409, got {other:?}"),
        }
        d.stop();
    });
}

/// Helpers for tests that run the real binary.
pub(crate) mod proc_util {
    use super::*;
    use std::process::{Child, Stdio};

    pub fn write_config(dir: &Path, extra: &str) -> PathBuf {
        let path = dir.join("knitd.toml");
        let text = format!(
            "[paths]\ninbox = \"inbox\"\nstate = \"state\"\noutput = \"output\"\nfailed = \"failed\"\n\
             [inbox]\npoll_seconds = 0.1\nsettle_seconds = 3.0\n\
             [share]\ndir = \"share\"\nretry_initial_seconds = 0.1\nretry_max_seconds = 0.5\n\
             [api]\nlisten = \"127.0.0.1:0\"\n\
             [[machine]]\nname = \"mock\"\nport = \"mock\"\nmock_speed = 1500.0\n{extra}"
        );
        fs::write(&path, text).unwrap();
        path
    }

    /// A `knitd serve` child, killed when dropped.
    pub struct Serve {
        pub child: Child,
        pub config: PathBuf,
    }

    impl Serve {
        pub fn start(config: &Path) -> Serve {
            let addr_file = config.parent().unwrap().join("state/api.addr");
            let _ = fs::remove_file(&addr_file);
            // Each life logs to its own file, kept with the test folder when a test fails.
            let dir = config.parent().unwrap();
            let n = (0..)
                .find(|n| !dir.join(format!("serve-{n}.log")).exists())
                .unwrap();
            let log = fs::File::create(dir.join(format!("serve-{n}.log"))).unwrap();
            let child = crate::util::knitd()
                .env("RUST_LOG", "info")
                .args(["serve", "--config"])
                .arg(config)
                .stdout(Stdio::null())
                .stderr(log)
                .spawn()
                .unwrap();
            let serve = Serve {
                child,
                config: config.to_path_buf(),
            };
            // READY is when the address file exists and the API answers.
            eventually("knitd serve ready", || serve.ctl_ok(&["status"]).map(drop));
            serve
        }

        pub fn ctl(&self, args: &[&str]) -> std::process::Output {
            crate::util::knitd()
                .arg("ctl")
                .arg("--config")
                .arg(&self.config)
                .arg("--json")
                .args(args)
                .output()
                .unwrap()
        }

        pub fn ctl_ok(&self, args: &[&str]) -> Option<serde_json::Value> {
            let out = self.ctl(args);
            if !out.status.success() {
                return None;
            }
            serde_json::from_slice(&out.stdout).ok()
        }

        pub fn jobs(&self) -> Vec<serde_json::Value> {
            self.ctl_ok(&["jobs"])
                .and_then(|v| v.as_array().cloned())
                .expect("ctl jobs")
        }

        pub fn signal(&mut self, sig: nix::sys::signal::Signal) -> std::process::ExitStatus {
            let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
            nix::sys::signal::kill(pid, sig).unwrap();
            self.child.wait().unwrap()
        }
    }

    impl Drop for Serve {
        fn drop(&mut self) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }

    pub fn state_of(job: &serde_json::Value) -> &str {
        job["state"].as_str().unwrap_or("")
    }

    pub fn terminal(job: &serde_json::Value) -> bool {
        matches!(state_of(job), "planned" | "failed" | "done")
    }
}

mod process {
    use super::proc_util::*;
    use super::*;
    use nix::sys::signal::Signal;

    knitd_test!(serve_and_ctl_same_names_slow_copy_and_sigterm, |dir| {
        let config = write_config(dir, "");
        let mut serve = Serve::start(&config);
        let status = serve.ctl_ok(&["status"]).unwrap();
        assert_eq!(status["machines"][0]["name"], "mock");
        let inbox = dir.join("inbox");
        drop_design(&inbox, "twin", "name = 'twin'\n");
        eventually("first twin taken", || {
            (!inbox.join("twin").exists()).then_some(())
        });
        drop_design(&inbox, "twin", "name = 'twin'\n");
        // A slow copy without a marker: design.toml first, then the mesh in pieces.
        let slow = inbox.join("slow");
        fs::create_dir(&slow).unwrap();
        fs::write(slow.join("design.toml"), "name = 'slow'\n").unwrap();
        let mut mesh = String::new();
        for i in 0..8 {
            mesh.push_str(&format!("v {i} 0 0\n"));
            fs::write(slow.join("garment.obj"), &mesh).unwrap();
            assert!(
                slow.join("design.toml").exists(),
                "taken while still being copied"
            );
            std::thread::sleep(Duration::from_millis(200));
        }
        let jobs = eventually("three jobs settled", || {
            let jobs = serve.jobs();
            (jobs.len() == 3 && jobs.iter().all(terminal)).then_some(jobs)
        });
        let twins: Vec<_> = jobs.iter().filter(|j| j["name"] == "twin").collect();
        assert_eq!(twins.len(), 2);
        assert_ne!(twins[0]["id"], twins[1]["id"]);
        let slow_job = jobs.iter().find(|j| j["name"] == "slow").unwrap();
        // The API's paths are relative to the configured folders.
        let where_ = match slow_job["failed_dir"].as_str() {
            Some(failed) => dir.join("failed").join(failed),
            None => dir
                .join("state")
                .join(slow_job["design_dir"].as_str().unwrap()),
        };
        assert_eq!(
            fs::read_to_string(where_.join("garment.obj")).unwrap(),
            mesh,
            "taken whole"
        );
        let addr = fs::read_to_string(dir.join("state/api.addr")).unwrap();
        let status = serve.signal(Signal::SIGTERM);
        assert!(status.success(), "clean exit on SIGTERM: {status:?}");
        std::net::TcpListener::bind(addr.trim()).expect("port released");
    });

    knitd_test!(kill_9_and_restart_keeps_every_job_once, |dir| {
        let config = write_config(dir, "");
        let mut serve = Serve::start(&config);
        for name in ["a", "b", "c"] {
            drop_design(&dir.join("inbox"), name, &format!("name = '{name}'\n"));
        }
        eventually("all claimed", || (serve.jobs().len() == 3).then_some(()));
        serve.signal(Signal::SIGKILL);
        drop(serve);
        let serve = Serve::start(&config);
        let jobs = eventually("all settled after restart", || {
            let jobs = serve.jobs();
            jobs.iter().all(terminal).then_some(jobs)
        });
        let mut names: Vec<_> = jobs
            .iter()
            .map(|j| j["name"].as_str().unwrap().to_string())
            .collect();
        names.sort();
        assert_eq!(names, ["a", "b", "c"], "nothing lost, nothing twice");
        assert_eq!(
            fs::read_dir(dir.join("inbox"))
                .unwrap()
                .filter(|e| !e
                    .as_ref()
                    .unwrap()
                    .file_name()
                    .to_string_lossy()
                    .starts_with('.'))
                .count(),
            0
        );
    });

    knitd_test!(bad_config_is_reported_with_its_line, |dir| {
        let path = dir.join("knitd.toml");
        fs::write(&path, "[inbox]\nsettle_secs = 2\n").unwrap();
        let out = crate::util::knitd()
            .args(["serve", "--config"])
            .arg(&path)
            .output()
            .unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("line 2") && err.contains("settle_secs"),
            "{err}"
        );
        fs::write(&path, "[api]\nlisten = \"0.0.0.0:7878\"\n").unwrap();
        let out = crate::util::knitd()
            .args(["serve", "--config"])
            .arg(&path)
            .output()
            .unwrap();
        assert!(!out.status.success());
        assert!(String::from_utf8_lossy(&out.stderr).contains("token"));
    });

    knitd_test!(ctl_without_a_daemon_says_so, |dir| {
        let _ = dir;
        // Port 9 (discard) on loopback: nothing listens there in a test environment.
        let out = crate::util::knitd()
            .args(["ctl", "--url", "127.0.0.1:9", "status"])
            .output()
            .unwrap();
        assert!(!out.status.success());
        assert!(String::from_utf8_lossy(&out.stderr).contains("cannot connect"));
    });
}

/// The real pipeline, the Brother driver and the mock machine on a pseudo-terminal, on the
/// bundled `examples/default`.
mod full {
    use super::proc_util::*;
    use super::*;
    use nix::sys::signal::Signal;

    #[test]
    fn demo_runs_end_to_end() {
        let test_dir = crate::util::TestDir::new("demo_runs_end_to_end");
        let dir = test_dir.path();
        {
            let out = crate::util::knitd()
                .args(["demo", "--dir"])
                .arg(dir)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let text = String::from_utf8_lossy(&out.stdout);
            assert!(text.contains("knitted"), "{text}");
            let outputs: Vec<_> = fs::read_dir(dir.join("output")).unwrap().collect();
            assert_eq!(outputs.len(), 1);
        }
    }

    #[test]
    fn kill_9_while_planning_and_while_knitting_real_pipeline() {
        let test_dir = crate::util::TestDir::new("kill_9_real_pipeline");
        let dir = test_dir.path();
        {
            let config = write_config(dir, "");
            fs::create_dir(dir.join("share")).unwrap();
            let mut serve = Serve::start(&config);
            let design = crate::util::repo_root().join("examples/default");
            let staging = dir.join("inbox/.default.tmp");
            fs::create_dir_all(dir.join("inbox")).unwrap();
            copy_tree(&design, &staging);
            fs::write(staging.join(".ready"), "").unwrap();
            fs::rename(&staging, dir.join("inbox/default")).unwrap();
            // Kill as soon as the design is claimed: usually while planning; if planning was
            // quicker than that, the restart must still find exactly one planned job.
            eventually("claimed", || (!serve.jobs().is_empty()).then_some(()));
            serve.signal(Signal::SIGKILL);
            drop(serve);
            let mut serve = Serve::start(&config);
            let job = eventually("planned after restart", || {
                serve.jobs().into_iter().find(|j| state_of(j) == "planned")
            });
            let id = job["id"].as_str().unwrap().to_string();
            assert!(serve.ctl_ok(&["knit", &id, "--machine", "mock"]).is_some());
            eventually("two passes knitted", || {
                let job = find(&serve, &id);
                if state_of(&job) == "interrupted" {
                    // The mock's carriage stalled before the first pass: start again.
                    serve.ctl_ok(&["knit", &id, "--machine", "mock", "--auto-confirm"]);
                }
                (job["cursor_pass"].as_u64() >= Some(2)).then_some(())
            });
            serve.signal(Signal::SIGKILL);
            drop(serve);
            let serve = Serve::start(&config);
            let job = serve
                .jobs()
                .into_iter()
                .find(|j| j["id"] == id.as_str())
                .unwrap();
            assert_eq!(state_of(&job), "interrupted");
            let saved = job["cursor_pass"].as_u64().unwrap();
            assert!(serve.ctl_ok(&["resume", &id]).is_some());
            let done = eventually("done", || {
                let job = find(&serve, &id);
                match state_of(&job) {
                    "done" => Some(job),
                    "interrupted" => {
                        // Resumed session stalled on the mock: the operator resumes again.
                        serve.ctl_ok(&["resume", &id]);
                        None
                    }
                    _ => None,
                }
            });
            assert!(done["cursor_pass"].as_u64().unwrap() > saved);
            assert_eq!(serve.jobs().len(), 1);
            if done["dat"].is_string() {
                eventually("DAT on the share", || {
                    (fs::read_dir(dir.join("share")).unwrap().count() == 1).then_some(())
                });
            }
        }
    }

    /// Drops `examples/default` into the inbox (hidden copy, marker, rename).
    fn drop_default(inbox: &Path, name: &str) {
        let staging = inbox.join(format!(".{name}.tmp"));
        fs::create_dir_all(inbox).unwrap();
        copy_tree(&crate::util::repo_root().join("examples/default"), &staging);
        fs::write(staging.join(".ready"), "").unwrap();
        fs::rename(&staging, inbox.join(name)).unwrap();
    }

    fn find(serve: &Serve, id: &str) -> serde_json::Value {
        serve
            .jobs()
            .into_iter()
            .find(|j| j["id"] == id)
            .expect("job listed")
    }

    #[test]
    fn real_malformed_designs_fail_while_a_good_job_knits() {
        let test_dir = crate::util::TestDir::new("real_malformed_designs");
        let dir = test_dir.path();
        let config = write_config(dir, "");
        let serve = Serve::start(&config);
        let inbox = dir.join("inbox");
        drop_default(&inbox, "good");
        let good = eventually("good planned", || {
            serve.jobs().into_iter().find(|j| state_of(j) == "planned")
        });
        let id = good["id"].as_str().unwrap().to_string();
        assert!(serve
            .ctl_ok(&["knit", &id, "--machine", "mock", "--auto-confirm"])
            .is_some());
        let sheet = "v 0 0 0\nv 20 0 0\nv 0 20 0\nv 20 20 0\nf 1 2 4\nf 1 4 3\n";
        let mut tube = String::new();
        for z in [0.0, 30.0] {
            for (x, y) in [(0.0, 0.0), (30.0, 0.0), (30.0, 30.0), (0.0, 30.0)] {
                tube.push_str(&format!("v {x} {y} {z}\n"));
            }
        }
        for i in 0..4 {
            let (a, b) = (i + 1, (i + 1) % 4 + 1);
            tube.push_str(&format!("f {a} {b} {}\nf {a} {} {}\n", b + 4, b + 4, a + 4));
        }
        let body = |knitting: &str| {
            format!(
                "name = \"t\"\n[garment]\nmesh = \"garment.obj\"\n[knitting]\n{knitting}\n\
                 [knitting.source]\nboundary = true\n"
            )
        };
        let ok_knitting = "stitch_width_mm = 3.0\nstitch_height_mm = 2.0";
        let bad: Vec<(&str, String, Option<&str>, &str)> = vec![
            (
                "bad-toml",
                "name = \"t\"\n[garment]\nshape = \"sheet\"\n[knitting]\nstitch_width_mm = = 3\n"
                    .into(),
                None,
                "design.toml:5",
            ),
            ("no-mesh", body(ok_knitting), None, "garment.obj"),
            (
                "not-a-disk",
                body(ok_knitting),
                Some(tube.as_str()),
                "not a topological disk",
            ),
            (
                "absurd",
                body("stitch_width_mm = 30.0\nstitch_height_mm = 2.0"),
                Some(sheet),
                "stitch_width_mm",
            ),
        ];
        for (name, toml, mesh, _) in &bad {
            let staging = inbox.join(format!(".{name}.tmp"));
            fs::create_dir_all(&staging).unwrap();
            fs::write(staging.join("design.toml"), toml).unwrap();
            if let Some(mesh) = mesh {
                fs::write(staging.join("garment.obj"), mesh).unwrap();
            }
            fs::write(staging.join(".ready"), "").unwrap();
            fs::rename(&staging, inbox.join(name)).unwrap();
        }
        for (name, toml, _, expect) in &bad {
            let failed = dir.join("failed").join(name);
            eventually(name, || failed.join("error.txt").is_file().then_some(()));
            let text = fs::read_to_string(failed.join("error.txt")).unwrap();
            assert!(
                text.contains(expect) && text.contains("How to fix it"),
                "{name}: {text}"
            );
            assert_eq!(
                &fs::read_to_string(failed.join("design.toml")).unwrap(),
                toml,
                "untouched"
            );
        }
        // The good job is unaffected: still knitting (or already done), never failed.
        let done = eventually("good done", || {
            let job = find(&serve, &id);
            match state_of(&job) {
                "done" => Some(job),
                // A mock session whose carriage stalled (see the mock's known issue) stops the
                // job safely; resume it at the saved course like an operator.
                "interrupted" => {
                    serve.ctl_ok(&["knit", &id, "--machine", "mock", "--auto-confirm"]);
                    None
                }
                "knitting" | "paused" => None,
                other => panic!("good job became {other}: {job}"),
            }
        });
        assert!(done["cursor_pass"].as_u64().unwrap() > 0);
        let states: Vec<String> = serve
            .jobs()
            .iter()
            .map(|j| state_of(j).to_string())
            .collect();
        assert_eq!(states.iter().filter(|s| *s == "failed").count(), bad.len());
    }

    /// The daemon plans a design with `[elastic]` by simulation and says which simulation and
    /// which pose it is at, in the job's progress and as `progress` events on the event stream;
    /// a job cancelled while it is being simulated stops there: nothing is published, its
    /// scratch folder goes and the design is kept in failed/ as cancelled.
    #[test]
    fn an_elastic_design_shows_its_simulation_and_can_be_cancelled_while_simulating() {
        use std::io::{BufRead, BufReader};
        use std::process::Stdio;
        let test_dir = crate::util::TestDir::new("elastic_cancel");
        let dir = test_dir.path();
        let config = write_config(dir, "");
        let serve = Serve::start(&config);
        // Follow the event stream from before the design arrives.
        let mut follow = crate::util::knitd()
            .arg("ctl")
            .arg("--config")
            .arg(&config)
            .args(["--json", "events"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let stdout = follow.stdout.take().unwrap();
        let (lines, events) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if lines.send(line).is_err() {
                    break;
                }
            }
        });
        // A leg tube whose levels are chosen by simulating a squat of 12 poses.
        let poses = 12;
        drop_design(
            &dir.join("inbox"),
            "leggings",
            &format!(
                "name = \"leggings\"\n\
                 [garment]\nshape = \"fitted\"\ntop_mm = -60.0\nbottom_mm = -640.0\nedge_mm = 24.0\ncut = \"auto\"\n\
                 [knitting]\nstitch_width_mm = 3.2\nstitch_height_mm = 2.0\n\
                 [knitting.source]\nplane = {{ point = [0.0, 0.0, -640.0], normal = [0.0, 0.0, 1.0] }}\n\
                 [elastic]\nmax_sliding_mm = 15.0\nease_mm = -1.0\n\
                 [elastic.body]\nbuiltin = \"leg-squat\"\nposes = {poses}\nknee_flexion_deg = 60.0\n"
            ),
        );
        let deadline = Instant::now() + PATIENCE;
        let event = loop {
            let line = events
                .recv_timeout(deadline.saturating_duration_since(Instant::now()))
                .expect("a progress event of a simulation");
            let event: serde_json::Value = serde_json::from_str(&line).unwrap_or_default();
            if event["type"] == "progress"
                && event["stage"]
                    .as_str()
                    .is_some_and(|s| s.starts_with("simulate "))
            {
                break event;
            }
        };
        assert_eq!(event["total"].as_u64(), Some(poses), "{event}");
        assert!(event["done"].as_u64().unwrap() <= poses, "{event}");
        let id = event["job_id"].as_str().unwrap().to_string();
        let job = eventually("the job's stage is a simulation", || {
            let job = find(&serve, &id);
            job["stage"]
                .as_str()
                .is_some_and(|s| s.starts_with("simulate "))
                .then_some(job)
        });
        let stage = job["stage"].as_str().unwrap();
        assert!(
            stage == "simulate all-firm"
                || stage == "simulate all-soft"
                || stage.starts_with("simulate iteration "),
            "{stage}"
        );
        assert_eq!(job["stage_total"].as_u64(), Some(poses), "{job}");
        assert_eq!(state_of(&job), "planning");
        assert!(serve.ctl_ok(&["cancel", &id]).is_some());
        let job = eventually("cancelled", || {
            let job = find(&serve, &id);
            (state_of(&job) == "cancelled").then_some(job)
        });
        // Nothing published; the scratch folder goes; the design is kept in failed/.
        eventually("scratch removed", || {
            let left: Vec<_> = fs::read_dir(dir.join("output"))
                .map(|d| d.flatten().collect())
                .unwrap_or_default();
            left.is_empty().then_some(())
        });
        assert!(job["failed_dir"].is_string(), "{job}");
        assert!(dir.join("failed/leggings/design.toml").exists());
        assert_eq!(state_of(&find(&serve, &id)), "cancelled");
        let _ = follow.kill();
        let _ = follow.wait();
    }

    fn copy_tree(from: &Path, to: &Path) {
        fs::create_dir_all(to).unwrap();
        for e in fs::read_dir(from).unwrap() {
            let e = e.unwrap();
            if e.file_type().unwrap().is_dir() {
                copy_tree(&e.path(), &to.join(e.file_name()));
            } else {
                fs::copy(e.path(), to.join(e.file_name())).unwrap();
            }
        }
    }
}
