//! Integration tests: the service under attack and careless use (issue 15). One regression test
//! per bug found by hand, named after it.

use std::fs;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use knitd::daemon::worker::{ChildPlanner, PlanLimits};
use knitd::daemon::{JobState, PlanFailure, PlanOutcome, Planner};
use knitd::machine::control::OperatorCommand;
use knitd::progress::{NoProgress, Progress};

use super::daemon::inproc::{backends, config, Daemon, FakeKnitter, FakePlanner};
use super::daemon::{drop_design, eventually};

/// The service in this process with `planner` and a fake knitter of `passes` passes.
fn fake_daemon(config: knitd::daemon::Config, planner: Arc<dyn Planner>, passes: u32) -> Daemon {
    Daemon::start(
        config,
        backends(
            planner,
            FakeKnitter {
                passes,
                stepped: false,
            },
        ),
    )
}

/// A design bundle of the real pipeline: the bundled sheet with a different size and stitch.
fn sheet_design(dir: &Path, name: &str, size_mm: f64, stitch_mm: f64) -> PathBuf {
    let bundle = dir.join(name);
    fs::create_dir_all(&bundle).unwrap();
    fs::write(
        bundle.join("design.toml"),
        format!(
            "name = \"{name}\"\n[garment]\nshape = \"sheet\"\nwidth_mm = {size_mm}\nheight_mm = {size_mm}\n\
             [knitting]\nstitch_width_mm = {stitch_mm}\nstitch_height_mm = {stitch_mm}\n\
             [knitting.source]\nplane = {{ point = [0.0, 0.0, 0.0], normal = [1.0, 0.0, 0.0] }}\n\
             [machine]\ntargets = [\"knitout\"]\n"
        ),
    )
    .unwrap();
    bundle
}

/// A stand-in for `knitd plan-worker`: a shell script speaking the worker protocol.
fn fake_worker(dir: &Path, name: &str, body: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join(name);
    fs::write(&path, format!("#!/bin/sh\n{body}\n")).unwrap();
    fs::set_permissions(&path, fs::Permissions::from_mode(0o755)).unwrap();
    path
}

fn child_planner(exe: PathBuf, memory_mb: u64, seconds: u64) -> ChildPlanner {
    ChildPlanner {
        exe,
        patterns: None,
        machines: None,
        limits: PlanLimits {
            memory_bytes: memory_mb << 20,
            time: Duration::from_secs(seconds),
        },
    }
}

fn plan_with(planner: &ChildPlanner, dir: &Path) -> Result<PlanOutcome, PlanFailure> {
    let out = dir.join("out.partial");
    fs::create_dir_all(&out).unwrap();
    planner.plan(&dir.join("design"), &out, &NoProgress)
}

// Bug 1: `coll7.lvl0-…` and `coll7.lvl2-…` shared `output/coll7.partial`.
knitd_test!(bug1_dotted_job_names_get_their_own_scratch_folders, |dir| {
    let mut c = config(dir, false);
    c.planning.workers = 2;
    let d = fake_daemon(c, Arc::new(FakePlanner), 1);
    let mut names = Vec::new();
    for i in 0..16 {
        for level in [0, 2] {
            let name = format!("coll{i}.lvl{level}");
            drop_design(&dir.join("inbox"), &name, &format!("name = \"{name}\"\n"));
            names.push(name);
        }
    }
    let jobs = eventually("every design planned", || {
        let jobs = d.jobs();
        (jobs.len() == names.len() && jobs.iter().all(|j| j.state == JobState::Planned))
            .then_some(jobs)
    });
    for job in &jobs {
        // The fake planner's DAT repeats the job's own design.toml.
        let dat = fs::read(job.out_dir.join("program.dat")).unwrap();
        let own = format!("name = \"{}\"\n", job.name);
        assert!(
            dat.starts_with(own.as_bytes()),
            "{} published another design's outputs",
            job.id
        );
    }
    assert!(
        fs::read_dir(dir.join("output")).unwrap().all(|e| !e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .ends_with(".partial")),
        "scratch folders left behind"
    );
    d.stop();
});

// Bug 2: a design the service accepted took the whole process down (7.3 GB, abort).
knitd_test!(
    bug2_a_design_over_the_memory_budget_is_refused_before_planning,
    |dir| {
        // 880 × 880 mm at 0.2 mm stitches: about 19 million stitches.
        let bundle = sheet_design(dir, "design", 880.0, 0.2);
        assert_eq!(bundle, dir.join("design"));
        let planner = child_planner(super::util::knitd_bin(), 2048, 600);
        let started = Instant::now();
        let failure = plan_with(&planner, dir).unwrap_err();
        assert!(
            failure.message.contains("would need about") && failure.message.contains("GiB"),
            "{}",
            failure.message
        );
        assert!(failure.help.unwrap_or_default().contains("memory_limit_mb"));
        // Refused from the estimate, not after hours of planning (a generous bound).
        assert!(started.elapsed() < Duration::from_secs(120));
    }
);

knitd_test!(
    bug2_crashes_of_the_planning_process_fail_the_job_alone,
    |dir| {
        fs::create_dir_all(dir.join("design")).unwrap();
        let stage = r#"printf '{"event":"stage","name":"field","total":1}\n'"#;
        let cases = [
        (
            "abort",
            format!("{stage}\necho 'memory allocation of 8589934592 bytes failed' >&2\nkill -ABRT $$"),
            "ran out of memory",
        ),
        ("segv", format!("{stage}\nkill -SEGV $$"), "stack overflow"),
        ("killed", format!("{stage}\nkill -KILL $$"), "was killed"),
        ("silent", format!("{stage}\nexit 0"), "without a result"),
    ];
        for (name, body, expected) in cases {
            let planner = child_planner(fake_worker(dir, name, &body), 1024, 60);
            let failure = plan_with(&planner, dir).unwrap_err();
            assert!(
                failure.message.contains(expected),
                "{name}: {}",
                failure.message
            );
            assert!(!failure.cancelled);
        }
        // And the process running these tests is still here to check it.
    }
);

// Bug 2 in the service: the crash of one design's planning does not touch another job.
knitd_test!(bug2_the_service_survives_a_crashing_planner, |dir| {
    let script = fake_worker(
        dir,
        "worker",
        r#"case "$2" in
  *bad*) echo 'memory allocation of 1 bytes failed' >&2; kill -ABRT $$ ;;
esac
out="$4"
printf '{}' > "$out/knitting_map.json"
printf '{"event":"planned","outputs":["%s/knitting_map.json"],"dat":null}\n' "$out""#,
    );
    let c = config(dir, false);
    let planner = child_planner(script, 1024, 60);
    let d = fake_daemon(c, Arc::new(planner), 1);
    drop_design(&dir.join("inbox"), "bad", "name = \"bad\"\n");
    drop_design(&dir.join("inbox"), "good", "name = \"good\"\n");
    let bad = d.wait_for("bad failed", |j| {
        j.name == "bad" && j.state == JobState::Failed
    });
    assert!(bad.error.unwrap_or_default().contains("ran out of memory"));
    let failed_dir = bad.failed_dir.expect("the design went to failed/");
    assert!(failed_dir.join("error.txt").is_file());
    d.wait_for("good planned", |j| {
        j.name == "good" && j.state == JobState::Planned
    });
    d.stop();
});

// Bug 3: `inbox.watch = "notify"` woke on its own reads of the inbox and spun a core.
knitd_test!(bug3_an_idle_notify_inbox_stays_idle, |dir| {
    let mut c = config(dir, false);
    c.inbox.watch = knitd::daemon::config::WatchMode::Notify;
    c.inbox.poll_seconds = 1.0;
    let d = fake_daemon(c, Arc::new(FakePlanner), 1);
    // A folder with a non-UTF-8 name, and a design folder that is not complete.
    use std::os::unix::ffi::OsStrExt;
    fs::create_dir(
        dir.join("inbox")
            .join(std::ffi::OsStr::from_bytes(b"bad\xffname")),
    )
    .unwrap();
    fs::create_dir(dir.join("inbox/unfinished")).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let before = d.svc().main_loop_passes();
    std::thread::sleep(Duration::from_secs(3));
    let passes = d.svc().main_loop_passes() - before;
    // One pass per poll interval (plus the odd wake-up); the bug made hundreds per second.
    assert!(
        passes <= 6,
        "{passes} main-loop passes in 3 s of an idle inbox"
    );
    d.stop();
});

// Bug 4: a 20 MB all-NUL garment.obj gave a 42 MB error.txt and a 252 MB GET /v1/jobs.
knitd_test!(bug4_error_texts_quoting_input_are_bounded, |dir| {
    let bundle = dir.join("nul");
    fs::create_dir_all(&bundle).unwrap();
    fs::write(
        bundle.join("design.toml"),
        "name = \"nul\"\n[garment]\nmesh = \"garment.obj\"\n[knitting]\nstitch_width_mm = 3.0\n\
         stitch_height_mm = 2.0\n[knitting.source]\nboundary = true\n",
    )
    .unwrap();
    let obj = fs::File::create(bundle.join("garment.obj")).unwrap();
    obj.set_len(20 << 20).unwrap();
    let err = knitd::design::load(&bundle).unwrap_err().to_string();
    assert!(err.len() < 2048, "{} bytes of error", err.len());
    let out = super::util::knitd()
        .args(["plan", "--quiet", "--out"])
        .arg(dir.join("plan"))
        .arg(&bundle)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        out.stderr.len() < 8192,
        "{} bytes on stderr",
        out.stderr.len()
    );
});

knitd_test!(bug4_the_job_list_is_paginated, |dir| {
    let d = fake_daemon(config(dir, false), Arc::new(FakePlanner), 1);
    for i in 0..5 {
        drop_design(&dir.join("inbox"), &format!("p{i}"), "name = \"p\"\n");
    }
    eventually("five jobs", || (d.jobs().len() == 5).then_some(()));
    let page: Vec<knitd::daemon::Job> = d.get("/v1/jobs?offset=1&limit=2").unwrap();
    let all = d.jobs();
    assert_eq!(
        page.iter().map(|j| &j.id).collect::<Vec<_>>(),
        all[1..3].iter().map(|j| &j.id).collect::<Vec<_>>()
    );
    let recent: Vec<knitd::daemon::Job> = d.get("/v1/jobs?recent=2").unwrap();
    assert_eq!(recent[1].id, all[4].id);
    let huge: Vec<knitd::daemon::Job> = d.get("/v1/jobs?limit=999999999").unwrap();
    assert_eq!(huge.len(), 5);
    d.stop();
});

// Bug 5: a FIFO as garment.obj or design.toml blocked the worker (and the queue) for ever.
knitd_test!(bug5_a_fifo_in_a_design_is_refused_without_blocking, |dir| {
    for fifo_name in ["design.toml", "garment.obj"] {
        let bundle = dir.join(format!("fifo-{fifo_name}"));
        fs::create_dir_all(&bundle).unwrap();
        if fifo_name != "design.toml" {
            fs::write(
                bundle.join("design.toml"),
                "name = \"f\"\n[garment]\nmesh = \"garment.obj\"\n[knitting]\nstitch_width_mm = 3.0\n\
                 stitch_height_mm = 2.0\n[knitting.source]\nboundary = true\n",
            )
            .unwrap();
        }
        nix::unistd::mkfifo(&bundle.join(fifo_name), nix::sys::stat::Mode::S_IRWXU).unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        let b = bundle.clone();
        std::thread::spawn(move || {
            let _ = tx.send(knitd::design::load(&b).map(drop).map_err(|e| e.to_string()));
        });
        let err = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("loading a design with a FIFO returned")
            .unwrap_err();
        assert!(err.contains("FIFO"), "{fifo_name}: {err}");
    }
});

// Bug 6 (the part outside compensation): planning has a time limit.
knitd_test!(bug6_planning_is_stopped_at_its_time_limit, |dir| {
    fs::create_dir_all(dir.join("design")).unwrap();
    let planner = child_planner(
        fake_worker(
            dir,
            "slow",
            r#"printf '{"event":"stage","name":"field","total":1}\n'; exec sleep 600"#,
        ),
        1024,
        1,
    );
    let started = Instant::now();
    let failure = plan_with(&planner, dir).unwrap_err();
    assert!(
        failure.message.contains("longer than its limit"),
        "{}",
        failure.message
    );
    assert!(started.elapsed() < Duration::from_secs(60));
});

// Cancelling a job that is being planned kills its planning process.
knitd_test!(
    cancelling_a_job_while_it_is_planned_stops_its_process,
    |dir| {
        let script = fake_worker(
            dir,
            "worker",
            r#"printf '{"event":"stage","name":"simulate","total":10}\n'; exec sleep 600"#,
        );
        let d = fake_daemon(
            config(dir, false),
            Arc::new(child_planner(script, 1024, 600)),
            1,
        );
        drop_design(&dir.join("inbox"), "slow", "name = \"slow\"\n");
        let job = d.wait_for("planning", |j| {
            j.state == JobState::Planning && j.stage.as_deref() == Some("simulate")
        });
        d.command(&job.id, OperatorCommand::Cancel);
        let job = d.wait_for("cancelled", |j| {
            j.id == job.id && j.state == JobState::Cancelled
        });
        let folder = job.failed_dir.expect("the design is kept");
        let text = fs::read_to_string(folder.join("error.txt")).unwrap();
        assert!(text.contains("cancelled by the operator"), "{text}");
        d.stop();
    }
);

// Bug 7: an output folder the service cannot write left the job in `planning` for ever.
knitd_test!(
    bug7_an_unwritable_output_folder_is_retried_until_it_is_fixed,
    |dir| {
        let mut c = config(dir, false);
        c.share.retry_initial_seconds = 0.1;
        c.share.retry_max_seconds = 0.3;
        let output = c.paths.output.clone();
        let d = fake_daemon(c.clone(), Arc::new(FakePlanner), 1);
        // The output folder is replaced by a file: nothing can be created in it (even as root,
        // whom permissions would not stop).
        fs::remove_dir(&output).unwrap();
        fs::write(&output, "").unwrap();
        drop_design(&dir.join("inbox"), "waits", "name = \"waits\"\n");
        let job = d.wait_for("job waiting with its reason", |j| {
            j.state == JobState::Queued
                && j.error
                    .as_deref()
                    .is_some_and(|e| e.contains("Not a directory"))
        });
        // Fixed by the administrator: the job is planned, without a restart.
        fs::remove_file(&output).unwrap();
        fs::create_dir_all(&output).unwrap();
        d.wait_for("planned after the fix", |j| {
            j.id == job.id && j.state == JobState::Planned
        });
        d.stop();
    }
);

knitd_test!(
    bug7_three_kills_while_planning_leave_a_failed_folder_with_its_reason,
    |dir| {
        use knitd::daemon::Store;
        let mut c = config(dir, false);
        c.planning.max_attempts = 3;
        fs::create_dir_all(&c.paths.state).unwrap();
        fs::create_dir_all(c.jobs_dir()).unwrap();
        // The state three kill -9 during planning leave: a job in `planning` with three attempts,
        // its claimed design, and a scratch folder.
        let design = c.jobs_dir().join("doomed-1/design");
        fs::create_dir_all(&design).unwrap();
        fs::write(design.join("design.toml"), "name = \"doomed\"\n").unwrap();
        let out_dir = c.paths.output.join("doomed-1");
        let scratch = knitd::daemon::planning::scratch_dir(&out_dir);
        fs::create_dir_all(&scratch).unwrap();
        {
            let store = Store::open(&c.store_path()).unwrap();
            store
                .insert_job("doomed-1", "doomed", &design, &out_dir)
                .unwrap();
            // Two lives cut short, and the third one in progress when the last kill came.
            for _ in 0..2 {
                let job = store.take_queued().unwrap().unwrap();
                store.set_state(&job.id, JobState::Queued).unwrap();
            }
            assert_eq!(store.take_queued().unwrap().unwrap().plan_attempts, 3);
        }
        let d = fake_daemon(c, Arc::new(FakePlanner), 1);
        let job = d.wait_for("failed", |j| {
            j.id == "doomed-1" && j.state == JobState::Failed
        });
        let folder = job.failed_dir.expect("a failed folder");
        assert_eq!(
            fs::read_to_string(folder.join("design.toml")).unwrap(),
            "name = \"doomed\"\n"
        );
        let text = fs::read_to_string(folder.join("error.txt")).unwrap();
        assert!(text.contains("cut short"), "{text}");
        assert!(!design.exists(), "the design stayed in the state folder");
        assert!(!scratch.exists(), "the scratch folder stayed behind");
        d.stop();
    }
);

// Bug 8: connections that never finish their headers were never closed.
knitd_test!(bug8_slowloris_connections_are_closed_and_capped, |dir| {
    let mut c = config(dir, false);
    c.api.max_connections = 16;
    c.api.header_timeout_seconds = 0.5;
    let d = fake_daemon(c, Arc::new(FakePlanner), 1);
    let addr = d.svc().addr;
    let mut slow: Vec<TcpStream> = (0..200)
        .map(|_| {
            let mut s = TcpStream::connect(addr).unwrap();
            s.write_all(b"GET /v1/status HTTP/1.1\r\nHost: x\r\n")
                .unwrap();
            s
        })
        .collect();
    // The inbox is still served while the slow clients hang on.
    drop_design(&dir.join("inbox"), "meanwhile", "name = \"meanwhile\"\n");
    // Every slow client is eventually disconnected (the cap admits 16 at a time, each for
    // the header timeout): a read sees the end of the stream or an error.
    for s in &mut slow {
        s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
        let mut buf = [0u8; 512];
        let closed = loop {
            match s.read(&mut buf) {
                Ok(0) | Err(_) => break true,
                // hyper may answer 408 before it closes.
                Ok(_) => continue,
            }
        };
        assert!(closed);
    }
    d.wait_for("the design was taken meanwhile", |j| {
        j.name == "meanwhile" && j.state == JobState::Planned
    });
    // And a normal client is served.
    let status: knitd::daemon::api::StatusView = d.get("/v1/status").unwrap();
    assert!(!status.version.is_empty());
    d.stop();
});

// Bug 9: a copy that stalled past the settle time was claimed, planned half-written, and the
// copy tool then finished writing into the claimed folder.
knitd_test!(
    bug9_a_design_that_changes_after_its_claim_is_planned_again_whole,
    |dir| {
        let mut c = config(dir, false);
        c.inbox.settle_seconds = 0.5;
        c.inbox.poll_seconds = 0.05;
        let d = fake_daemon(c, Arc::new(FakePlanner), 1);
        let design = dir.join("inbox/torn");
        fs::create_dir_all(&design).unwrap();
        // The copy tool keeps its file open: its writes follow the file into the claimed folder.
        let mut toml = fs::File::create(design.join("design.toml")).unwrap();
        toml.write_all(b"name = \"torn\"\n").unwrap();
        toml.sync_all().unwrap();
        eventually("claimed", || (!design.exists()).then_some(()));
        std::thread::sleep(Duration::from_millis(200));
        toml.write_all(b"# the rest of the file, written after a stall\n")
            .unwrap();
        toml.sync_all().unwrap();
        drop(toml);
        let job = d.wait_for("planned", |j| {
            j.name == "torn" && j.state == JobState::Planned
        });
        let dat = fs::read(job.out_dir.join("program.dat")).unwrap();
        assert!(
            dat.starts_with(b"name = \"torn\"\n# the rest of the file"),
            "the plan was made from the half-written design"
        );
        d.stop();
    }
);

// Bug 10, the smaller ones.
knitd_test!(
    bug10_a_design_toml_symlinked_out_of_the_bundle_is_refused,
    |dir| {
        let outside = sheet_design(dir, "outside", 90.0, 3.0);
        let bundle = dir.join("linked");
        fs::create_dir_all(&bundle).unwrap();
        std::os::unix::fs::symlink(outside.join("design.toml"), bundle.join("design.toml"))
            .unwrap();
        let err = knitd::design::load(&bundle).unwrap_err().to_string();
        assert!(err.contains("leads outside the design's folder"), "{err}");
    }
);

knitd_test!(bug10_a_blank_api_token_is_refused, |dir| {
    let text = "[api]\nlisten = \"0.0.0.0:0\"\ntoken = \" \"\n";
    let err = knitd::daemon::Config::parse(text, Path::new("k.toml"), dir).unwrap_err();
    assert!(err.to_string().contains("token"), "{err}");
});

knitd_test!(bug10_api_errors_for_bad_paths_and_bodies_are_json, |dir| {
    let d = fake_daemon(config(dir, false), Arc::new(FakePlanner), 1);
    let addr = d.svc().addr;
    let ask = |request: &str| -> (u16, serde_json::Value) {
        let mut s = TcpStream::connect(addr).unwrap();
        s.write_all(request.as_bytes()).unwrap();
        let mut text = String::new();
        s.read_to_string(&mut text).unwrap();
        let status = text[9..12].parse().unwrap();
        let body = text.split("\r\n\r\n").nth(1).unwrap_or("");
        (
            status,
            serde_json::from_str(body).unwrap_or(serde_json::Value::Null),
        )
    };
    for (request, status) in [
        ("GET /v1/nothing HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n", 404),
        (
            "POST /v1/jobs/x/command HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: 7\r\n\r\n{nope}!",
            400,
        ),
        ("DELETE /v1/status HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n", 405),
    ] {
        let (got, body) = ask(request);
        assert_eq!(got, status, "{request}");
        assert!(body["error"].is_string() && body["help"].is_string(), "{request}: {body}");
    }
    d.stop();
});

knitd_test!(
    bug10_api_paths_are_relative_to_the_configured_folders,
    |dir| {
        fs::create_dir(dir.join("share")).unwrap();
        let d = fake_daemon(config(dir, true), Arc::new(FakePlanner), 1);
        drop_design(&dir.join("inbox"), "vest", "name = \"vest\"\n");
        drop_design(&dir.join("inbox"), "bad", "fail: no garment\n");
        let vest = d.wait_for("vest planned", |j| {
            j.name == "vest" && j.state == JobState::Planned
        });
        d.wait_for("bad failed", |j| {
            j.name == "bad" && j.state == JobState::Failed
        });
        eventually("the DAT delivered", || {
            let ds: serde_json::Value = d.get("/v1/deliveries").unwrap();
            ds[0]["delivered"].as_bool().filter(|&x| x).map(|_| ())
        });
        // No response may carry a path of this host: every string is checked, in every shape.
        fn strings<'a>(v: &'a serde_json::Value, out: &mut Vec<&'a str>) {
            match v {
                serde_json::Value::String(s) => out.push(s),
                serde_json::Value::Array(a) => a.iter().for_each(|x| strings(x, out)),
                serde_json::Value::Object(o) => o.values().for_each(|x| strings(x, out)),
                _ => {}
            }
        }
        let root = dir.to_string_lossy().into_owned();
        for path in [
            "/v1/jobs".to_string(),
            format!("/v1/jobs/{}", vest.id),
            "/v1/deliveries".to_string(),
            "/v1/status".to_string(),
        ] {
            let body: serde_json::Value = d.get(&path).unwrap();
            let mut all = Vec::new();
            strings(&body, &mut all);
            assert!(!all.is_empty(), "{path} gave nothing to check");
            for s in all {
                assert!(
                    !s.contains(&root) && !s.starts_with('/'),
                    "{path} names {s:?}"
                );
            }
        }
        // And the relative paths say where the files are (`Daemon::jobs` joins them back).
        let detail: serde_json::Value = d.get(&format!("/v1/jobs/{}", vest.id)).unwrap();
        assert_eq!(detail["dat"], "program.dat");
        let spool = detail["deliveries"][0]["spool_path"].as_str().unwrap();
        // Delivered, so the spool copy is gone; its folder is the state folder's spool.
        assert!(
            dir.join("state")
                .join(spool)
                .parent()
                .is_some_and(|p| p.is_dir())
                && spool.starts_with("spool/"),
            "{spool} is not in the state folder's spool"
        );
        assert!(vest.out_dir.join("program.dat").is_file());
        assert!(vest.design_dir.join("design.toml").is_file());
        let bad = d.jobs().into_iter().find(|j| j.name == "bad").unwrap();
        let failed = bad.failed_dir.expect("a failed folder");
        assert!(failed.starts_with(dir.join("failed")) && failed.join("error.txt").is_file());
        d.stop();
    }
);

knitd_test!(
    bug10_huge_durations_are_refused_instead_of_panicking,
    |dir| {
        let out = super::util::knitd()
            .args([
                "ctl",
                "--url",
                "http://127.0.0.1:9",
                "wait",
                "j",
                "--for",
                "done",
                "--timeout",
                "inf",
            ])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "clap refuses the value");
        assert!(String::from_utf8_lossy(&out.stderr).contains("seconds"));
        let text = "[inbox]\nsettle_seconds = 1e300\n";
        let err = knitd::daemon::Config::parse(text, Path::new("k.toml"), dir).unwrap_err();
        assert!(err.to_string().contains("settle_seconds"), "{err}");
    }
);

knitd_test!(bug10_io_errors_name_the_operating_system_error, |dir| {
    fs::write(dir.join("file"), "").unwrap();
    let mut c = config(dir, false);
    c.paths.state = dir.join("file").join("state");
    let rt = tokio::runtime::Runtime::new().unwrap();
    let err = rt
        .block_on(knitd::daemon::start(
            c,
            backends(
                Arc::new(FakePlanner),
                FakeKnitter {
                    passes: 1,
                    stepped: false,
                },
            ),
        ))
        .err()
        .expect("a state folder under a file cannot be created");
    assert!(err.to_string().contains("Not a directory"), "{err}");
});

/// A progress sink that records the largest position it was shown.
struct Recorder(std::sync::Mutex<Vec<(String, u64)>>);

impl Progress for Recorder {
    fn stage(&self, name: &str, total: u64) {
        self.0.lock().unwrap().push((name.to_string(), total));
    }
    fn advance(&self, _done: u64) {}
}

// The worker protocol carries every stage to the service's progress.
knitd_test!(planning_progress_crosses_the_process_boundary, |dir| {
    let bundle = sheet_design(dir, "design", 90.0, 3.0);
    assert_eq!(bundle, dir.join("design"));
    let planner = child_planner(super::util::knitd_bin(), 4096, 600);
    let out = dir.join("plan.partial");
    fs::create_dir_all(&out).unwrap();
    let recorder = Recorder(Default::default());
    let outcome = planner
        .plan(&dir.join("design"), &out, &recorder)
        .unwrap_or_else(|f| panic!("{}", f.message));
    assert!(outcome
        .outputs
        .iter()
        .any(|p| p.ends_with("knitting_map.json")));
    let stages: Vec<String> = recorder
        .0
        .lock()
        .unwrap()
        .iter()
        .map(|(s, _)| s.clone())
        .collect();
    for stage in ["field", "stitch-mesh", "knitting-map", "machine"] {
        assert!(
            stages.iter().any(|s| s == stage),
            "{stage} missing from {stages:?}"
        );
    }
});

// One truth: a machine's identity is its profile in the catalogue.
knitd_test!(one_truth_machine_profiles_are_checked_at_start, |dir| {
    let mut c = config(dir, false);
    c.machines[0].profile = "kh999".into();
    let err = knitd::daemon::backends::check_site_config(&c).unwrap_err();
    assert!(
        err.to_string().contains("kh999")
            && err.to_string().contains("not in the machine catalogue"),
        "{err}"
    );
    c.machines[0].profile = "shima-svr093".into();
    let err = knitd::daemon::backends::check_site_config(&c).unwrap_err();
    assert!(err.to_string().contains("V-bed"), "{err}");
    c.machines[0].profile = "kh930".into();
    knitd::daemon::backends::check_site_config(&c).expect("kh930 is a Brother profile");
    // A site catalogue that does not parse stops the service at start, with its reason.
    let broken = dir.join("machines.toml");
    fs::write(&broken, "[[machine]]\nname = 3\n").unwrap();
    c.planning.machines = Some(broken);
    let err = knitd::daemon::backends::check_site_config(&c).unwrap_err();
    assert!(err.to_string().contains("machines.toml"), "{err}");
});

/// Plans every design as a needle stream for the profile named in its `design.toml`.
struct StreamPlanner;

impl Planner for StreamPlanner {
    fn plan(
        &self,
        design: &Path,
        out: &Path,
        _progress: &dyn Progress,
    ) -> Result<PlanOutcome, PlanFailure> {
        let toml = fs::read_to_string(design.join("design.toml")).unwrap();
        let profile = toml.trim().trim_start_matches("profile: ");
        let header = format!(
            "{{\"format\":\"knitd/needle-stream@1\",\"machine\":\"{profile}\",\
             \"needle_count\":200,\"wale0_needle\":90}}\n"
        );
        fs::write(out.join("needles.jsonl"), header).unwrap();
        Ok(PlanOutcome {
            outputs: vec![out.join("needles.jsonl")],
            dat: None,
        })
    }
}

knitd_test!(one_truth_a_stream_for_another_profile_is_refused, |dir| {
    let d = fake_daemon(config(dir, false), Arc::new(StreamPlanner), 2);
    drop_design(&dir.join("inbox"), "for930", "profile: kh930\n");
    let job = d.wait_for("planned", |j| {
        j.name == "for930" && j.state == JobState::Planned
    });
    let body = serde_json::json!({"machine": "m1", "auto_confirm": false});
    let err = d
        .post::<serde_json::Value>(&format!("/v1/jobs/{}/knit", job.id), &body)
        .unwrap_err();
    let text = err.to_string();
    assert!(text.contains("409") || text.contains("Conflict"), "{text}");
    assert!(text.contains("kh930") && text.contains("kh868"), "{text}");
    // The job is untouched: still planned, on no machine.
    let after = d.wait_for("still planned", |j| j.id == job.id);
    assert_eq!(after.state, JobState::Planned);
    assert_eq!(after.machine, None);
    d.stop();
});
