//! Hardware-in-the-loop tests: the real driver (tokio-serial) against the mock machine over
//! real pseudo-terminals, with fault injection, resume, navigation, cancel, host kill, replay.

use std::path::{Path, PathBuf};
use std::time::Duration;

use knitd::knitmap::Direction;
use knitd::machine::brother::protocol::FirmwareState;

use knitd::machine::brother::{run_job, Cursor, DriverError, KnitJob, KnitOutcome, Timeouts};
use knitd::machine::control::{KnitEvent, LinkState, OperatorCommand};
use knitd::machine::stream::{NeedleStream, Pass};
use knitd::mock::{FaultKind, FaultPlan, MockConfig, MockMachine, MockStatus, PassRecord};
use tokio::sync::{broadcast, mpsc};

use crate::util;

/// Needles the synthetic jobs knit on.
const LO: u16 = 60;
const HI: u16 = 139;
/// Fast enough that a 300-pass job takes well under a second of carriage time.
const TEST_SPEED: f64 = 100_000.0;

/// `passes` alternating passes over LO..=HI, one course per pass, each with its own pattern.
fn stream(passes: u32) -> NeedleStream {
    // A pattern that differs from pass to pass (and from 256 passes before).
    knitd::machine::synthetic::needle_stream(passes, [LO, HI], Some, |n, p| {
        (u32::from(n) * 13 + p * 7 + p / 256) % 11 < 4
    })
}

fn selected(pass: &Pass) -> Vec<u16> {
    let bytes: Vec<u8> = (0..pass.selection.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&pass.selection[i..i + 2], 16).unwrap())
        .collect();
    (0..200u16)
        .filter(|&n| bytes[usize::from(n / 8)] >> (n % 8) & 1 == 1)
        .collect()
}

/// The mock's good (not late) passes equal `expected`, pass for pass.
fn assert_knitted(records: &[PassRecord], expected: &[Pass], what: &str) {
    let good: Vec<&PassRecord> = records.iter().filter(|r| !r.late).collect();
    assert_eq!(good.len(), expected.len(), "{what}: number of good passes");
    for (i, (r, p)) in good.iter().zip(expected).enumerate() {
        assert_eq!(
            r.selected,
            selected(p),
            "{what}: pass {i} (stream pass {})",
            p.pass
        );
    }
}

/// The carriage alternated as the stream says (only without re-knits).
fn assert_directions(records: &[PassRecord], expected: &[Pass]) {
    for (i, (r, p)) in records.iter().zip(expected).enumerate() {
        let dir = if p.direction == Direction::Right {
            "+"
        } else {
            "-"
        };
        assert_eq!(r.direction, dir, "direction of pass {i}");
    }
}

fn fast_timeouts() -> Timeouts {
    Timeouts {
        line_resend: Duration::from_millis(60),
        line_resend_max: Duration::from_millis(200),
        // Long enough that a loaded CI machine does not look like a jam.
        stall: Duration::from_millis(2500),
        reconnect_interval: Duration::from_millis(50),
        reconnect_give_up: Duration::from_secs(20),
        link_check: Duration::from_millis(50),
        ..Timeouts::default()
    }
}

fn mock(dir: &Path, faults: FaultPlan) -> MockMachine {
    MockMachine::start(MockConfig {
        machine_code: 1,
        speed: TEST_SPEED,
        faults,
        record: Some(dir.join("record.jsonl")),
        link: Some(dir.join("kh868")),
        transcript: None,
    })
    .expect("start the mock")
}

fn job(dir: &Path, passes: u32, auto_confirm: bool) -> KnitJob {
    KnitJob {
        job_id: "hil".into(),
        stream: stream(passes),
        cursor_path: dir.join("cursor.json"),
        auto_confirm,
        timeouts: fast_timeouts(),
    }
}

struct Run {
    outcome: Result<KnitOutcome, DriverError>,
    events: Vec<KnitEvent>,
}

/// Runs a job; `script` sees every event and may answer with operator commands.
fn knit(
    port: &Path,
    job: KnitJob,
    mut script: impl FnMut(&KnitEvent) -> Vec<OperatorCommand> + Send + 'static,
) -> Run {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let port = port.to_string_lossy().into_owned();
    rt.block_on(async move {
        let (cmd_tx, cmd_rx) = mpsc::channel(64);
        let (ev_tx, mut ev_rx) = broadcast::channel(16_384);
        let driver = tokio::spawn(async move { run_job(&port, job, cmd_rx, ev_tx).await });
        let mut events = Vec::new();
        let outcome = tokio::time::timeout(Duration::from_secs(60), async {
            loop {
                match ev_rx.recv().await {
                    Ok(e) => {
                        for c in script(&e) {
                            let _ = cmd_tx.send(c).await;
                        }
                        events.push(e);
                    }
                    Err(broadcast::error::RecvError::Lagged(n)) => panic!("lagged {n} events"),
                    Err(broadcast::error::RecvError::Closed) => break,
                }
            }
            driver.await.expect("driver task")
        })
        .await
        .expect("the job ends within a minute");
        Run { outcome, events }
    })
}

fn no_script(_: &KnitEvent) -> Vec<OperatorCommand> {
    vec![]
}

fn passes_done(events: &[KnitEvent]) -> Vec<u32> {
    events
        .iter()
        .filter_map(|e| match e {
            KnitEvent::PassDone { pass, .. } => Some(*pass),
            _ => None,
        })
        .collect()
}

fn back_to_init(m: &MockMachine) -> bool {
    m.wait_until(Duration::from_secs(5), |s: &MockStatus| {
        s.state == FirmwareState::Init && s.stats.jobs_finished >= 1
    })
}

knitd_test!(hil_full_job_longer_than_256_lines, |dir| {
    let m = mock(dir, FaultPlan::none());
    let j = job(dir, 300, false);
    let expected = j.stream.passes.clone();
    let run = knit(&m.port(), j, no_script);
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
    assert_eq!(passes_done(&run.events), (0..300).collect::<Vec<_>>());
    assert!(run.events.contains(&KnitEvent::Finished));
    assert!(back_to_init(&m), "lastLine returns the machine to init");
    let status = m.stop();
    assert_knitted(&status.passes, &expected, "full job");
    assert_directions(&status.passes, &expected);
    assert_eq!(
        status.passes.last().map(|p| p.line),
        Some((299 % 256) as u8)
    );
    // The pass file holds the same as the in-memory status.
    let file = knitd::mock::read_pass_records(&dir.join("record.jsonl")).unwrap();
    assert_eq!(file, status.passes);
    let cursor = Cursor::load(&dir.join("cursor.json")).unwrap().unwrap();
    assert!(cursor.finished);
    assert_eq!(cursor.pass, 300);
});

/// A job with one fault completes with every pass knitted right exactly once.
fn survives(dir: &Path, kind: FaultKind, line: u64) -> MockStatus {
    let m = mock(dir, FaultPlan::none().with(kind, line));
    let j = job(dir, 40, false);
    let expected = j.stream.passes.clone();
    let run = knit(&m.port(), j, no_script);
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished, "{kind:?}");
    assert!(back_to_init(&m), "{kind:?}: back to init");
    let status = m.stop();
    assert_eq!(status.stats.faults_fired.len(), 1, "{kind:?} fired");
    assert_knitted(&status.passes, &expected, &format!("{kind:?}"));
    assert!(
        status.passes.iter().all(|p| !p.late),
        "{kind:?}: no late pass"
    );
    status
}

knitd_test!(hil_fault_drop_frame, |dir| {
    let s = survives(dir, FaultKind::DropFrame, 7);
    assert_eq!(s.stats.dropped_by_fault, 1);
});

knitd_test!(hil_fault_corrupt_crc, |dir| {
    let s = survives(dir, FaultKind::CorruptCrc, 9);
    assert_eq!(s.stats.dropped_bad_crc, 1);
});

knitd_test!(hil_fault_delay_request_short, |dir| {
    survives(dir, FaultKind::DelayRequest { ms: 30 }, 5);
});

knitd_test!(hil_fault_delay_request_longer_than_resend, |dir| {
    let s = survives(dir, FaultKind::DelayRequest { ms: 400 }, 5);
    assert!(
        s.stats.rerequests >= 1,
        "the host's re-send made the device ask again"
    );
});

knitd_test!(hil_fault_swallow_request, |dir| {
    let s = survives(dir, FaultKind::SwallowRequest, 11);
    assert!(s.stats.rerequests >= 1);
});

knitd_test!(hil_fault_duplicate_request, |dir| {
    let s = survives(dir, FaultKind::DuplicateRequest, 3);
    assert!(s.stats.duplicates_ignored >= 1);
});

knitd_test!(hil_fault_out_of_sequence, |dir| {
    let s = survives(dir, FaultKind::OutOfSequence, 13);
    assert!(s.stats.rerequests >= 1);
});

knitd_test!(
    hil_fault_slow_host_is_detected_and_the_pass_reknitted,
    |dir| {
        let m = mock(dir, FaultPlan::none().with(FaultKind::SlowHost, 8));
        let j = job(dir, 30, true);
        let expected = j.stream.passes.clone();
        let run = knit(&m.port(), j, no_script);
        assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
        assert!(back_to_init(&m));
        let status = m.stop();
        let late: Vec<u64> = status
            .passes
            .iter()
            .filter(|p| p.late)
            .map(|p| p.pass)
            .collect();
        assert_eq!(late, vec![8], "the mock knitted line 8 late");
        assert!(
            run.events.contains(&KnitEvent::NeedsConfirmation {
                pass: 8,
                course: Some(8)
            }),
            "the driver noticed pass 8 was late"
        );
        assert_knitted(&status.passes, &expected, "slow host");
        assert_eq!(passes_done(&run.events), (0..30).collect::<Vec<_>>());
    }
);

knitd_test!(hil_unplug_and_replug_resumes_after_confirmation, |dir| {
    let m = mock(
        dir,
        FaultPlan::none().with(FaultKind::Unplug { ms: 300 }, 17),
    );
    let j = job(dir, 40, false);
    let expected = j.stream.passes.clone();
    let run = knit(&m.port(), j, |e| match e {
        KnitEvent::NeedsConfirmation { .. } => vec![OperatorCommand::ConfirmResume],
        _ => vec![],
    });
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
    let disconnected = run.events.iter().any(|e| {
        matches!(e, KnitEvent::Link { state: LinkState::Disconnected, detail } if detail.contains("pass 17"))
    });
    assert!(
        disconnected,
        "the disconnect is reported with the pass: {:?}",
        run.events
    );
    assert!(run.events.contains(&KnitEvent::NeedsConfirmation {
        pass: 17,
        course: Some(17)
    }));
    assert!(back_to_init(&m));
    let status = m.stop();
    assert_eq!(status.unplugs, 1);
    assert_knitted(&status.passes, &expected, "unplug");
});

knitd_test!(
    hil_jam_stops_safely_and_resumes_at_the_right_course,
    |dir| {
        let m = mock(dir, FaultPlan::none().with(FaultKind::Jam, 12));
        let j = job(dir, 30, false);
        let expected = j.stream.passes.clone();
        let run = knit(&m.port(), j.clone(), no_script);
        match run.outcome.unwrap() {
            KnitOutcome::Stopped { pass, reason } => {
                assert_eq!(pass, 12);
                assert!(reason.contains("not moved"), "{reason}");
            }
            other => panic!("expected a stop, got {other:?}"),
        }
        let cursor = Cursor::load(&j.cursor_path).unwrap().unwrap();
        assert_eq!((cursor.pass, cursor.finished), (12, false));
        assert!(m.wait_until(Duration::from_secs(2), |s| s.state
            == FirmwareState::WaitForMachine));

        // The operator clears the jam and runs the job again: it asks, then resumes at 12.
        m.clear_jam();
        let run = knit(&m.port(), j, |e| match e {
            KnitEvent::NeedsConfirmation { .. } => vec![OperatorCommand::ConfirmResume],
            _ => vec![],
        });
        assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
        assert_eq!(
            run.events
                .iter()
                .find(|e| matches!(e, KnitEvent::NeedsConfirmation { .. })),
            Some(&KnitEvent::NeedsConfirmation {
                pass: 12,
                course: Some(12)
            })
        );
        assert_eq!(passes_done(&run.events), (12..30).collect::<Vec<_>>());
        assert!(back_to_init(&m));
        let status = m.stop();
        assert_knitted(&status.passes, &expected, "jam then resume");
    }
);

knitd_test!(hil_back_up_and_reknit, |dir| {
    let m = mock(dir, FaultPlan::none());
    let j = job(dir, 40, false);
    let expected = j.stream.passes.clone();
    let mut sent = false;
    let run = knit(&m.port(), j, move |e| match e {
        KnitEvent::PassDone { pass: 10, .. } if !sent => {
            sent = true;
            vec![OperatorCommand::Pause]
        }
        KnitEvent::Paused { .. } => vec![
            OperatorCommand::Back { courses: 3 },
            OperatorCommand::Resume,
        ],
        _ => vec![],
    });
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
    assert!(back_to_init(&m));
    let status = m.stop();
    // Knitted: passes 0..k, then the last 3 again, then the rest.
    let sel: Vec<Vec<u16>> = status.passes.iter().map(|r| r.selected.clone()).collect();
    let k = (0..sel.len())
        .find(|&i| sel[i] != selected(&expected[i]))
        .expect("some passes were knitted twice");
    assert!(k >= 11, "the back came after pass 10 (k = {k})");
    let mut want: Vec<&Pass> = expected[..k].iter().collect();
    want.extend(&expected[k - 3..]);
    assert_eq!(sel.len(), want.len());
    for (i, (got, p)) in sel.iter().zip(&want).enumerate() {
        assert_eq!(
            got,
            &selected(p),
            "knitted pass {i} should be stream pass {}",
            p.pass
        );
    }
    let done = passes_done(&run.events);
    assert_eq!(
        done.len(),
        want.len(),
        "every knitted pass was confirmed once"
    );
});

knitd_test!(hil_cancel_mid_job, |dir| {
    let m = mock(dir, FaultPlan::none());
    let j = job(dir, 60, false);
    let cursor_path = j.cursor_path.clone();
    let run = knit(&m.port(), j, |e| match e {
        KnitEvent::PassDone { pass: 5, .. } => vec![OperatorCommand::Cancel],
        _ => vec![],
    });
    let pass = match run.outcome.unwrap() {
        KnitOutcome::Cancelled { pass } => pass,
        other => panic!("expected a cancel, got {other:?}"),
    };
    assert!((6..60).contains(&pass), "cancelled at {pass}");
    assert!(run.events.contains(&KnitEvent::Cancelled { pass }));
    assert_eq!(Cursor::load(&cursor_path).unwrap().unwrap().pass, pass);
    // quit + reInit: the machine stops selecting and is ready for a new job.
    assert!(m.wait_until(Duration::from_secs(2), |s| matches!(
        s.state,
        FirmwareState::Init | FirmwareState::Ready
    )));
    let status = m.stop();
    let knitted = status.passes.len() as u32;
    assert!(
        knitted == pass || knitted == pass + 1,
        "{knitted} passes knitted, cursor {pass}"
    );
});

knitd_test!(hil_wrong_machine_code_is_refused, |dir| {
    let m = MockMachine::start(MockConfig {
        machine_code: 2,
        speed: TEST_SPEED,
        link: Some(dir.join("kh270")),
        ..MockConfig::default()
    })
    .unwrap();
    let run = knit(&m.port(), job(dir, 5, true), no_script);
    assert!(matches!(
        run.outcome,
        Err(DriverError::InitRefused {
            machine: 1,
            err: 0x10
        })
    ));
});

fn plan_dir(dir: &Path, passes: u32) -> PathBuf {
    let plan = dir.join("plan");
    std::fs::create_dir_all(&plan).unwrap();
    std::fs::write(plan.join("needles.jsonl"), stream(passes).to_jsonl()).unwrap();
    plan
}

knitd_test!(hil_kill_the_host_mid_job_and_restart, |dir| {
    // A slower carriage so the kill lands mid-job.
    let m = MockMachine::start(MockConfig {
        machine_code: 1,
        speed: 20_000.0,
        record: Some(dir.join("record.jsonl")),
        link: Some(dir.join("kh868")),
        ..MockConfig::default()
    })
    .unwrap();
    let plan = plan_dir(dir, 200);
    let expected = stream(200).passes;
    let port = m.port();
    let mut child = util::knitd()
        .arg("knit")
        .arg(&plan)
        .arg("--port")
        .arg(&port)
        .arg("--yes")
        .stdin(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    assert!(
        m.wait_until(Duration::from_secs(20), |s| s.passes.len() >= 40),
        "knitting started"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    // The carriage finishes the row it was on, then waits at the turn for a line.
    std::thread::sleep(Duration::from_millis(300));
    let first = m.status().passes;
    let cursor = Cursor::load(&plan.join("knit-cursor.json"))
        .unwrap()
        .unwrap();
    assert!(!cursor.finished);
    let c = cursor.pass as usize;
    // The cursor is never ahead of what was knitted; passes the carriage finished after the
    // last durable save are knitted again after the restart (the operator confirms the course).
    assert!(c <= first.len(), "cursor {c}, {} knitted", first.len());

    let out = util::knitd()
        .arg("knit")
        .arg(&plan)
        .arg("--port")
        .arg(&port)
        .arg("--yes")
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("resuming at course {c} (pass {c})")),
        "{stderr}"
    );
    assert!(back_to_init(&m));
    let all = m.stop().passes;
    // Before the kill: passes 0..c confirmed; a pass knitted but not yet confirmed is knitted
    // again after the restart (the operator was asked to rip back to course c).
    assert_knitted(&all[..c], &expected[..c], "before the kill");
    assert_knitted(&all[first.len()..], &expected[c..], "after the restart");
    let cursor = Cursor::load(&plan.join("knit-cursor.json"))
        .unwrap()
        .unwrap();
    assert!(cursor.finished);
});

knitd_test!(hil_transcript_replays_against_the_driver, |dir| {
    let transcript = dir.join("transcript.jsonl");
    let m = MockMachine::start(MockConfig {
        machine_code: 1,
        speed: TEST_SPEED,
        link: Some(dir.join("kh868")),
        transcript: Some(transcript.clone()),
        ..MockConfig::default()
    })
    .unwrap();
    let run = knit(&m.port(), job(dir, 12, false), no_script);
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
    m.stop();
    let entries =
        knitd::mock::transcript::parse(&std::fs::read_to_string(&transcript).unwrap()).unwrap();
    assert!(entries.len() > 30);

    let replay =
        knitd::mock::replay::Replay::start(&entries, dir.join("replay"), Duration::from_secs(5))
            .unwrap();
    let mut j = job(dir, 12, false);
    j.cursor_path = dir.join("cursor-replay.json");
    let run = knit(&dir.join("replay"), j, no_script);
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
    let report = replay.join().unwrap();
    assert!(report.host_frames_matched >= 12 + 5, "{report:?}");

    // A driver that says something else is caught.
    let replay =
        knitd::mock::replay::Replay::start(&entries, dir.join("replay2"), Duration::from_secs(2))
            .unwrap();
    let mut j = job(dir, 12, false);
    j.stream.passes[4].selection = "ff".repeat(25);
    j.cursor_path = dir.join("cursor-replay2.json");
    let _ = knit(&dir.join("replay2"), j, no_script);
    assert!(replay.join().is_err(), "a changed line must not replay");
});

knitd_test!(hil_golden_transcript_still_replays, |dir| {
    // Recorded with `knitd mock --transcript` and `knitd knit --yes` on the 5-pass plan next to
    // it: the driver must still say exactly the same on the wire.
    let base = util::repo_root().join("firmware-protocols/transcripts");
    let stream = knitd::machine::brother::stream_file::read_needle_stream(
        &base.join("kh868-5-passes.needles.jsonl"),
    )
    .unwrap();
    let text = std::fs::read_to_string(base.join("kh868-5-passes.transcript.jsonl")).unwrap();
    let entries = knitd::mock::transcript::parse(&text).unwrap();
    let replay =
        knitd::mock::replay::Replay::start(&entries, dir.join("golden"), Duration::from_secs(5))
            .unwrap();
    let j = KnitJob {
        job_id: "golden".into(),
        stream,
        cursor_path: dir.join("cursor.json"),
        auto_confirm: true,
        timeouts: fast_timeouts(),
    };
    let run = knit(&dir.join("golden"), j, no_script);
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
    let report = replay.join().unwrap();
    // reqInfo, quit, reqInit, reqStart, 5 × cnfLine, lastLine (sent twice), reqInfo.
    assert_eq!(report.host_frames_matched, 11, "{report:?}");
});
