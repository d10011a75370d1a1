//! Hardware-in-the-loop tests: the real driver (tokio-serial) against the mock machine over
//! real pseudo-terminals, with fault injection, resume, navigation, cancel, host kill, replay,
//! and the firmware behaviours observed on the real AYAB firmware (a used board, leftover
//! state after quit, `EF` on back-to-back quit/reqInit, frames copied before their checks,
//! late bytes, the final blank pass, DTR reset, a board that ignores DTR).
//!
//! Waits are event-driven with generous upper bounds (the machine running the suite may be
//! loaded); what is checked is never loosened for speed.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use knitd::knitmap::Direction;
use knitd::machine::brother::protocol::FirmwareState;

use knitd::machine::brother::{
    run_job, BoardOptions, Cursor, DriverError, KnitJob, KnitOutcome, ResetMethod, Timeouts,
};
use knitd::machine::control::{KnitEvent, LinkState, OperatorCommand, Question};
use knitd::machine::stream::{NeedleStream, Pass};
use knitd::mock::{FaultKind, FaultPlan, MockConfig, MockMachine, MockStatus, PassRecord};
use tokio::sync::{broadcast, mpsc};

use crate::util;

/// Needles the synthetic jobs knit on.
const LO: u16 = 60;
const HI: u16 = 139;
/// Fast enough that a 300-pass job takes well under a second of carriage time.
const TEST_SPEED: f64 = 100_000.0;
/// The mock's boot after a reset, and the driver's wait for it.
const MOCK_BOOT: Duration = Duration::from_millis(30);
const DRIVER_BOOT: Duration = Duration::from_millis(60);

/// `passes` alternating passes over LO..=HI, one course per pass, each with its own pattern
/// (never empty, so an empty record is a carriage-move or the final blank pass).
fn stream_with(passes: u32, salt: u32) -> NeedleStream {
    // A pattern that differs from pass to pass (and from 256 passes before).
    knitd::machine::synthetic::needle_stream(passes, [LO, HI], Some, move |n, p| {
        (u32::from(n) * 13 + p * 7 + p / 256 + salt) % 11 < 4
    })
}

fn stream(passes: u32) -> NeedleStream {
    stream_with(passes, 0)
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

/// The passes that knitted a real row: not late, not cut short, something selected.
fn good(records: &[PassRecord]) -> Vec<&PassRecord> {
    records
        .iter()
        .filter(|r| !r.late && !r.interrupted && !r.selected.is_empty())
        .collect()
}

/// The mock's good passes equal `expected`, pass for pass, needle for needle and direction.
fn assert_knitted(records: &[PassRecord], expected: &[Pass], what: &str) {
    let good = good(records);
    assert_eq!(
        good.len(),
        expected.len(),
        "{what}: number of good passes in {records:?}"
    );
    for (i, (r, p)) in good.iter().zip(expected).enumerate() {
        assert_eq!(
            r.selected,
            selected(p),
            "{what}: pass {i} (stream pass {})",
            p.pass
        );
        let dir = if p.direction == Direction::Right {
            "+"
        } else {
            "-"
        };
        assert_eq!(
            r.direction, dir,
            "{what}: direction of stream pass {}",
            p.pass
        );
    }
}

/// Records with nothing selected: carriage-move passes and the final blank pass.
fn empty_passes(records: &[PassRecord]) -> usize {
    records.iter().filter(|r| r.selected.is_empty()).count()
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
        first_request: Duration::from_millis(1500),
        final_pass: Some(Duration::from_secs(20)),
        ..Timeouts::default()
    }
}

fn mock_config(dir: &Path, faults: FaultPlan) -> MockConfig {
    MockConfig {
        machine_code: 1,
        speed: TEST_SPEED,
        faults,
        record: Some(dir.join("record.jsonl")),
        link: Some(dir.join("kh868")),
        boot: MOCK_BOOT,
        ..MockConfig::default()
    }
}

fn mock(dir: &Path, faults: FaultPlan) -> MockMachine {
    MockMachine::start(mock_config(dir, faults)).expect("start the mock")
}

fn board() -> BoardOptions {
    BoardOptions {
        reset: ResetMethod::Dtr,
        boot: DRIVER_BOOT,
        ..BoardOptions::default()
    }
}

fn job(dir: &Path, passes: u32, auto_confirm: bool) -> KnitJob {
    KnitJob {
        job_id: "hil".into(),
        stream: stream(passes),
        cursor_path: dir.join("cursor.json"),
        auto_confirm,
        timeouts: fast_timeouts(),
        board: board(),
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
        let outcome = tokio::time::timeout(Duration::from_secs(90), async {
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
        .await;
        let Ok(outcome) = outcome else {
            let last = &events[events.len().saturating_sub(30)..];
            panic!("the job did not end within 90 s; its last events: {last:#?}");
        };
        Run { outcome, events }
    })
}

fn no_script(_: &KnitEvent) -> Vec<OperatorCommand> {
    vec![]
}

/// Answers every late-pass question with re-knit and every resume question with yes.
fn reknit_script(e: &KnitEvent) -> Vec<OperatorCommand> {
    match e {
        KnitEvent::Question {
            question: Question::LatePass,
            ..
        } => vec![OperatorCommand::Reknit],
        KnitEvent::NeedsConfirmation { .. } => vec![OperatorCommand::ConfirmResume],
        _ => vec![],
    }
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

fn questions(events: &[KnitEvent], which: Question) -> Vec<(u32, u32)> {
    events
        .iter()
        .filter_map(|e| match e {
            KnitEvent::Question {
                question,
                pass,
                traversals,
                ..
            } if *question == which => Some((*pass, *traversals)),
            _ => None,
        })
        .collect()
}

/// The job finished on the board: lastLine and the final blank pass were done before
/// `run_job` returned (checked at once, no waiting).
fn assert_board_finished(m: &MockMachine, jobs: u64) {
    let s = m.status();
    assert_eq!(
        s.stats.jobs_finished, jobs,
        "the board ended the job (final blank pass) before the driver returned"
    );
    assert!(
        matches!(s.state, FirmwareState::Init | FirmwareState::Ready),
        "back to init: {:?}",
        s.state
    );
}

knitd_test!(hil_full_job_longer_than_256_lines, |dir| {
    let m = mock(dir, FaultPlan::none());
    let j = job(dir, 300, false);
    let expected = j.stream.passes.clone();
    let run = knit(&m.port(), j, no_script);
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
    assert_board_finished(&m, 1);
    assert_eq!(passes_done(&run.events), (0..300).collect::<Vec<_>>());
    assert!(run.events.contains(&KnitEvent::Finished));
    assert_eq!(
        questions(&run.events, Question::FinalPass),
        vec![(300, 0)],
        "the operator was told about the final blank pass"
    );
    assert!(questions(&run.events, Question::LatePass).is_empty());
    let status = m.stop();
    assert_knitted(&status.passes, &expected, "full job");
    assert_eq!(empty_passes(&status.passes), 1, "only the final blank pass");
    assert_eq!(
        status.stats.dtr_resets, 1,
        "the board was reset before the job"
    );
    // The pass file holds the same as the in-memory status.
    let file = knitd::mock::read_pass_records(&dir.join("record.jsonl")).unwrap();
    assert_eq!(file, status.passes);
    let cursor = Cursor::load(&dir.join("cursor.json")).unwrap().unwrap();
    assert!(cursor.finished);
    assert_eq!(cursor.pass, 300);
});

// A host too busy to read the cnfInit within its retry interval: meanwhile the board went
// ready. Sending quit and reqInit again would put it back into init, and the first round's
// cnfInit ok and ready report would then send reqStart to a board in init (`EF`, seen as a
// flaky StartRefused 239 under load). The driver repeats only its reqInfo until the marker
// after its reqInit comes back.
knitd_test!(
    hil_a_slow_init_answer_is_not_retried_into_a_second_init,
    |dir| {
        let m = mock(
            dir,
            FaultPlan::none().with(FaultKind::SlowInit { ms: 400 }, 0),
        );
        let j = job(dir, 20, false);
        let expected = j.stream.passes.clone();
        let run = knit(&m.port(), j, no_script);
        assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
        assert_board_finished(&m, 1);
        let status = m.stop();
        assert_eq!(
            status.stats.faults_fired,
            vec!["slow-init@0:400".to_string()]
        );
        assert_eq!(status.stats.inits_accepted, 1, "one reqInit round, not two");
        assert_eq!(
            status.stats.start_refused_state, 0,
            "reqStart only on a ready board"
        );
        assert_knitted(&status.passes, &expected, "slow init");
    }
);

/// A job with one fault completes with every pass knitted right exactly once.
fn survives(dir: &Path, kind: FaultKind, line: u64) -> MockStatus {
    let m = mock(dir, FaultPlan::none().with(kind, line));
    let j = job(dir, 40, false);
    let expected = j.stream.passes.clone();
    let run = knit(&m.port(), j, no_script);
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished, "{kind:?}");
    assert_board_finished(&m, 1);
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
    survives(dir, FaultKind::DuplicateRequest, 3);
});

knitd_test!(hil_fault_out_of_sequence, |dir| {
    let s = survives(dir, FaultKind::OutOfSequence, 13);
    assert!(s.stats.rerequests >= 1);
});

/// Late bytes: the device's output from the request for line 8 on is held back and arrives in
/// a later read, and the operator does not wait for the beep. The reports that show the
/// carriage in the needles come after the request; the driver must judge from their order.
fn late_bytes(dir: &Path, report_every: u32) {
    let m = MockMachine::start(MockConfig {
        report_every,
        ..mock_config(
            dir,
            FaultPlan::none().with(FaultKind::SlowHost { ms: 370 }, 8),
        )
    })
    .unwrap();
    let j = job(dir, 30, false);
    let expected = j.stream.passes.clone();
    let run = knit(&m.port(), j, reknit_script);
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
    assert_board_finished(&m, 1);
    // Asked about pass 8 only (asked again with a higher count when the carriage made another
    // pass before the answer).
    let flagged = questions(&run.events, Question::LatePass);
    assert!(
        !flagged.is_empty() && flagged.iter().all(|&(p, _)| p == 8),
        "pass 8, not another, was flagged: {flagged:?}"
    );
    let traversals = flagged.last().map_or(0, |&(_, t)| t);
    // The cursor never moved past pass 8 before it was knitted right.
    let done = passes_done(&run.events);
    assert_eq!(
        done,
        (0..30).collect::<Vec<_>>(),
        "each pass confirmed once, in order"
    );
    let status = m.stop();
    assert_spoiled_then_reknitted(&status.passes, &expected, 8, traversals);
}

/// Passes `0..pass` knitted right; then the traversals the driver reported spoiled (the
/// first one late on the board); then, when the carriage ended on the far side, one empty
/// carriage move; then `pass..` knitted right and in the plan's directions; the final pass.
fn assert_spoiled_then_reknitted(
    records: &[PassRecord],
    expected: &[Pass],
    pass: usize,
    traversals: u32,
) {
    let k = traversals as usize;
    assert!(k >= 1, "{records:?}");
    assert_knitted(&records[..pass], &expected[..pass], "before the late pass");
    assert!(
        records[pass].late,
        "the board's own view: pass {pass} began before its row"
    );
    let mut i = pass + k;
    if k % 2 == 1 {
        assert!(
            records[i].selected.is_empty(),
            "a carriage move back to the pass's side: {:?}",
            records[i]
        );
        i += 1;
    }
    assert_knitted(&records[i..], &expected[pass..], "after the late pass");
    assert_eq!(
        empty_passes(&records[i..]),
        1,
        "only the final pass after the re-knit"
    );
}

knitd_test!(hil_late_bytes_are_judged_from_the_report_order, |dir| {
    late_bytes(dir, 1);
});

knitd_test!(hil_late_bytes_with_a_report_rate_option, |dir| {
    late_bytes(dir, 5);
});

knitd_test!(
    hil_a_corrupted_frame_copied_before_its_crc_check_is_flagged,
    |dir| {
        // The flipped bit is copied into the line buffer before the CRC check; the operator
        // does not wait for the beep, so the carriage knits the corrupted row.
        // (The operator waits 100 ms, the driver would re-send only after 400 ms.)
        let faults = FaultPlan::none()
            .with(FaultKind::CorruptCrc, 9)
            .with(FaultKind::Impatient { ms: 100 }, 9);
        let m = mock(dir, faults);
        let mut j = job(dir, 30, false);
        j.timeouts.line_resend = Duration::from_millis(400);
        j.timeouts.line_resend_max = Duration::from_millis(800);
        let expected = j.stream.passes.clone();
        let run = knit(&m.port(), j, reknit_script);
        assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
        assert_board_finished(&m, 1);
        assert_eq!(questions(&run.events, Question::LatePass), vec![(9, 1)]);
        let status = m.stop();
        let late = &status.passes[9];
        let mid = (LO + HI) / 2;
        let want = selected(&expected[9]);
        let mut flipped = want.clone();
        match flipped.binary_search(&mid) {
            Ok(i) => {
                flipped.remove(i);
            }
            Err(i) => flipped.insert(i, mid),
        }
        assert_eq!(
            late.selected, flipped,
            "the corrupted row (needle {mid} flipped) was knitted"
        );
        assert_spoiled_then_reknitted(&status.passes, &expected, 9, 1);
    }
);

knitd_test!(hil_unplug_and_replug_resumes_after_confirmation, |dir| {
    let m = mock(
        dir,
        FaultPlan::none().with(FaultKind::Unplug { ms: 300 }, 17),
    );
    let j = job(dir, 40, false);
    let expected = j.stream.passes.clone();
    let run = knit(&m.port(), j, reknit_script);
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
    assert_board_finished(&m, 1);
    let status = m.stop();
    assert_eq!(status.unplugs, 1);
    assert!(
        status.passes.iter().any(|p| p.interrupted),
        "the row cut by the power loss"
    );
    assert_knitted(&status.passes, &expected, "unplug");
});

knitd_test!(
    hil_jam_cleared_by_the_operator_resumes_exactly_on_the_used_board,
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
        assert!(m.wait_until(Duration::from_secs(10), |s| s.state
            == FirmwareState::WaitForMachine));

        // The operator clears the jam (a mock command): the board has quit, so they push the
        // carriage out of the needles with the solenoids frozen as they were.
        m.clear_jam();
        assert!(m.wait_until(Duration::from_secs(10), |s| s
            .passes
            .last()
            .is_some_and(|p| p.interrupted)));
        let frozen = m.status().passes.last().cloned().unwrap();
        let after_jam: Vec<u16> = frozen
            .selected
            .iter()
            .copied()
            .filter(|&n| n > (LO + HI) / 2 + 16)
            .collect();
        for &n in &after_jam {
            if n + 16 <= HI {
                assert!(
                    frozen.selected.contains(&(n + 16)),
                    "the rest of the pass repeats a 16-needle pattern: {:?}",
                    frozen.selected
                );
            }
        }
        // The same job again on the same (used) board: it asks, then resumes at 12.
        let run = knit(&m.port(), j, reknit_script);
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
        assert_board_finished(&m, 1);
        let status = m.stop();
        assert_knitted(&status.passes, &expected, "jam then resume");
        assert_eq!(status.stats.dtr_resets, 2);
    }
);

knitd_test!(hil_back_up_and_reknit_keeps_directions, |dir| {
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
    assert_board_finished(&m, 1);
    let status = m.stop();
    // Knitted: passes 0..k, then the last 3 again (after a carriage move if the carriage was
    // on the wrong side), then the rest — every one in its plan direction.
    let g = good(&status.passes);
    let k = (0..g.len())
        .find(|&i| g[i].selected != selected(&expected[i]))
        .expect("some passes were knitted twice");
    assert!(k >= 11, "the back came after pass 10 (k = {k})");
    let mut want: Vec<Pass> = expected[..k].to_vec();
    want.extend_from_slice(&expected[k - 3..]);
    assert_knitted(&status.passes, &want, "back 3");
    let done = passes_done(&run.events);
    assert_eq!(
        done.len(),
        want.len(),
        "every knitted pass was confirmed once"
    );
});

// Cancel mid-job: quit then reqInit. Sent back to back the firmware answers `EF` (the state
// change waits for its loop): the driver must retry until the board is really initialised.
knitd_test!(
    hil_cancel_leaves_an_initialised_board_and_reruns_exactly,
    |dir| {
        let m = mock(dir, FaultPlan::none());
        let j = job(dir, 60, false);
        let expected = j.stream.passes.clone();
        let cursor_path = j.cursor_path.clone();
        let run = knit(&m.port(), j.clone(), |e| match e {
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
        // quit + reInit accepted: the machine stops selecting and is initialised, not left in
        // wait-for-machine by an ignored EF. The firmware answers cnfInit ok at once and enters
        // init after its loop pass, so the state is waited for (a board left in
        // wait-for-machine never gets there).
        assert!(
            m.wait_until(Duration::from_secs(10), |s| matches!(
                s.state,
                FirmwareState::Init | FirmwareState::Ready
            )),
            "state after cancel: {:?}",
            m.status().state
        );
        // Re-run on the same board: it resumes at the cursor, needle-exact.
        let before = m.status().passes.len();
        let run = knit(&m.port(), j, reknit_script);
        assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
        assert_board_finished(&m, 1);
        let status = m.stop();
        assert_knitted(
            &status.passes[before..],
            &expected[pass as usize..],
            "re-run after cancel",
        );
    }
);

// One first line request per power-up: a second job on a board that has knitted before.
knitd_test!(hil_second_job_on_a_used_board_is_exact, |dir| {
    // The operator moves on after 3 s without a beep (a driver that waits for a request that
    // never comes would otherwise wait for ever).
    let m = MockMachine::start(MockConfig {
        patience: Some(Duration::from_secs(3)),
        ..mock_config(dir, FaultPlan::none())
    })
    .unwrap();
    let first = job(dir, 21, false);
    let run = knit(&m.port(), first.clone(), no_script);
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
    assert_board_finished(&m, 1);
    let before = m.status().passes.len();
    let second = KnitJob {
        job_id: "second".into(),
        stream: stream_with(33, 5),
        cursor_path: dir.join("second.json"),
        ..first.clone()
    };
    let expected = second.stream.passes.clone();
    let run = knit(&m.port(), second, no_script);
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
    assert_board_finished(&m, 2);
    let status = m.stop();
    assert_knitted(&status.passes[before..], &expected, "second job");
    assert_eq!(status.stats.impatient_moves, 0, "no pass without its row");
});

// A resume at a pass that starts from the right: after init the board is ready past
// position 30 moving right (the carriage at the left), so an empty carriage move comes
// first and the pass is knitted right to left as planned.
knitd_test!(
    hil_resume_at_a_pass_from_the_other_side_keeps_its_direction,
    |dir| {
        let m = mock(dir, FaultPlan::none());
        let j = job(dir, 20, false);
        let expected = j.stream.passes.clone();
        assert_eq!(expected[7].direction, Direction::Left);
        Cursor {
            job_id: j.job_id.clone(),
            pass: 7,
            course: Some(7),
            total_passes: 20,
            finished: false,
        }
        .save(&j.cursor_path)
        .unwrap();
        let run = knit(&m.port(), j, reknit_script);
        assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
        assert_board_finished(&m, 1);
        let status = m.stop();
        assert_eq!(
            status.passes[0].selected,
            Vec::<u16>::new(),
            "a carriage move first"
        );
        assert_eq!(status.passes[0].direction, "+");
        assert_knitted(&status.passes, &expected[7..], "resume at 7");
    }
);

// A board that does not reset on DTR, already used: the driver notices that the first line
// request does not come, asks for a power cycle, and knits exactly after it.
knitd_test!(
    hil_a_board_that_ignores_dtr_is_power_cycled_on_request,
    |dir| {
        let m = Arc::new(
            MockMachine::start(MockConfig {
                dtr_reset: false,
                ..mock_config(dir, FaultPlan::none())
            })
            .unwrap(),
        );
        let first = job(dir, 11, false);
        let run = knit(&m.port(), first.clone(), no_script);
        assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
        let before = m.status().passes.len();
        let second = KnitJob {
            job_id: "second".into(),
            stream: stream_with(15, 3),
            cursor_path: dir.join("second.json"),
            ..first
        };
        let expected = second.stream.passes.clone();
        let operator = m.clone();
        let run = knit(&m.port(), second, move |e| match e {
            KnitEvent::Question {
                question: Question::PowerCycle,
                ..
            } => {
                operator.power_cycle(Duration::from_millis(200));
                vec![OperatorCommand::Step]
            }
            _ => vec![],
        });
        assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
        assert_eq!(questions(&run.events, Question::PowerCycle).len(), 1);
        let status = m.status();
        assert_eq!(status.stats.dtr_resets, 0, "this board ignores DTR");
        assert_eq!(status.unplugs, 1);
        assert_knitted(&status.passes[before..], &expected, "after the power cycle");
    }
);

knitd_test!(hil_wrong_machine_code_is_refused, |dir| {
    let m = MockMachine::start(MockConfig {
        machine_code: 2,
        speed: TEST_SPEED,
        link: Some(dir.join("kh270")),
        boot: MOCK_BOOT,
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

knitd_test!(hil_a_firmware_speaking_another_api_is_refused, |dir| {
    // An older firmware lacks API 6's frames and a newer one may change them: both would knit
    // wrong needles, so the driver stops at the handshake with the reason (API 255 is also what
    // a board answering with a corrupted cnfInfo can report).
    for api in [5u8, 7, 255] {
        let m = MockMachine::start(MockConfig {
            api,
            link: Some(dir.join(format!("api{api}"))),
            ..mock_config(dir, FaultPlan::none())
        })
        .unwrap();
        let run = knit(&m.port(), job(dir, 5, true), no_script);
        match &run.outcome {
            Err(e @ DriverError::UnsupportedApi { api: seen, .. }) => {
                assert_eq!(*seen, api);
                assert!(e.to_string().contains(&format!("API {api}")), "{e}");
            }
            other => panic!("API {api}: expected a refusal, got {other:?}"),
        }
        assert!(
            m.status().passes.is_empty(),
            "API {api}: nothing may be knitted"
        );
    }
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
        speed: 20_000.0,
        ..mock_config(dir, FaultPlan::none())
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
        .arg("--boot-ms")
        .arg("60")
        .stdin(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    assert!(
        m.wait_until(Duration::from_secs(30), |s| s.passes.len() >= 40),
        "knitting started"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    // The carriage finishes the row it was on, then waits at the turn for a line.
    assert!(m.wait_until(Duration::from_secs(10), |s| !s.jammed));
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
        .arg("--boot-ms")
        .arg("60")
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("resuming at course {c} (pass {c})")),
        "{stderr}"
    );
    assert_board_finished(&m, 1);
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

/// A replay pins the wire sequence of a fault-free run, which has no timer re-sends: the
/// re-send timer is set long enough that a loaded machine does not add any.
fn replay_timeouts() -> Timeouts {
    Timeouts {
        line_resend: Duration::from_secs(5),
        line_resend_max: Duration::from_secs(5),
        ..fast_timeouts()
    }
}

fn replay_job(dir: &Path, cursor: &str) -> KnitJob {
    KnitJob {
        cursor_path: dir.join(cursor),
        timeouts: replay_timeouts(),
        ..job(dir, 12, false)
    }
}

knitd_test!(hil_transcript_replays_against_the_driver, |dir| {
    let transcript = dir.join("transcript.jsonl");
    let m = MockMachine::start(MockConfig {
        transcript: Some(transcript.clone()),
        ..mock_config(dir, FaultPlan::none())
    })
    .unwrap();
    let run = knit(&m.port(), replay_job(dir, "cursor.json"), no_script);
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished);
    m.stop();
    let entries =
        knitd::mock::transcript::parse(&std::fs::read_to_string(&transcript).unwrap()).unwrap();
    assert!(entries.len() > 30);

    let replay =
        knitd::mock::replay::Replay::start(&entries, dir.join("replay"), Duration::from_secs(5))
            .unwrap();
    let run = knit(
        &dir.join("replay"),
        replay_job(dir, "cursor-replay.json"),
        no_script,
    );
    // The replay's verdict first: when the driver said something else, that is the news.
    let report = replay.join();
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished, "{report:?}");
    let report = report.unwrap();
    assert!(report.host_frames_matched >= 2 * 12 + 5, "{report:?}");

    // A driver that says something else is caught.
    let replay =
        knitd::mock::replay::Replay::start(&entries, dir.join("replay2"), Duration::from_secs(5))
            .unwrap();
    let mut j = replay_job(dir, "cursor-replay2.json");
    j.stream.passes[4].selection = "ff".repeat(25);
    let _ = knit(&dir.join("replay2"), j, no_script);
    assert!(replay.join().is_err(), "a changed line must not replay");
});

knitd_test!(hil_golden_transcript_still_replays, |dir| {
    // Recorded from the mock machine (not a real board) with `knitd mock --transcript` and
    // `knitd knit --yes` on the 5-pass plan next to it: the driver must still say exactly the
    // same on the wire. See firmware-protocols/transcripts/README.md.
    let base = util::repo_root().join("firmware-protocols/transcripts");
    let stream = knitd::machine::brother::stream_file::read_needle_stream(
        &base.join("kh868-5-passes.needles.jsonl"),
    )
    .unwrap();
    let text = std::fs::read_to_string(base.join("kh868-5-passes.mock-transcript.jsonl")).unwrap();
    let entries = knitd::mock::transcript::parse(&text).unwrap();
    let replay =
        knitd::mock::replay::Replay::start(&entries, dir.join("golden"), Duration::from_secs(5))
            .unwrap();
    let j = KnitJob {
        job_id: "golden".into(),
        stream,
        cursor_path: dir.join("cursor.json"),
        auto_confirm: true,
        timeouts: replay_timeouts(),
        board: board(),
    };
    let run = knit(&dir.join("golden"), j, no_script);
    let report = replay.join();
    assert_eq!(run.outcome.unwrap(), KnitOutcome::Finished, "{report:?}");
    let report = report.unwrap();
    // reqInfo, quit, reqInit + reqInfo marker, reqStart, 5 × (cnfLine + reqInfo marker),
    // lastLine + marker.
    assert_eq!(report.host_frames_matched, 17, "{report:?}");
});
