//! Operator-assisted mode: a KH868 without the interface board. The operator sets the needles
//! by hand; each pass is shown as instructions and the job waits for `Step`.

use tokio::sync::{broadcast, mpsc};

use super::cursor::Cursor;
use super::error::DriverError;
use super::plan::{needle_name, JobPlan};
use super::session::{load_resume_point, KnitJob, KnitOutcome};
use crate::knitmap::Direction;
use crate::machine::control::{KnitEvent, LinkState, OperatorCommand};
use crate::machine::stream::Pass;

/// Runs `job` course by course with the operator.
pub async fn run_assist(
    job: KnitJob,
    mut commands: mpsc::Receiver<OperatorCommand>,
    events: broadcast::Sender<KnitEvent>,
) -> Result<KnitOutcome, DriverError> {
    let plan = JobPlan::new(&job.stream)?;
    let Some(mut pass) = load_resume_point(&job, &plan, &events)? else {
        return Ok(KnitOutcome::Finished);
    };
    let emit = |e: KnitEvent| {
        let _ = events.send(e);
    };
    let save = |pass: u32, finished: bool| {
        Cursor {
            job_id: job.job_id.clone(),
            pass,
            course: plan.course_of(pass),
            total_passes: plan.len(),
            finished,
        }
        .save(&job.cursor_path)
    };
    let mut confirmed = pass == 0 || job.auto_confirm;
    if pass > 0 {
        emit(KnitEvent::NeedsConfirmation {
            pass,
            course: plan.course_of(pass),
        });
    }
    let mut paused = false;
    while pass < plan.len() {
        if confirmed && !paused {
            let prev = pass.checked_sub(1).map(|p| &plan.passes[p as usize]);
            emit(KnitEvent::Instruction {
                pass,
                course: plan.course_of(pass),
                text: instructions(&plan, prev, &plan.passes[pass as usize]),
            });
        }
        let Some(cmd) = commands.recv().await else {
            // Nobody can answer any more: keep the place.
            save(pass, false)?;
            return Ok(KnitOutcome::Stopped {
                pass,
                reason: "the operator's command channel closed".to_string(),
            });
        };
        match cmd {
            OperatorCommand::ConfirmResume => confirmed = true,
            OperatorCommand::Step if confirmed && !paused => {
                emit(KnitEvent::PassDone {
                    pass,
                    course: plan.course_of(pass),
                });
                pass += 1;
                save(pass, false)?;
            }
            // No board, no late passes: the operator knits every pass by hand.
            OperatorCommand::Step | OperatorCommand::Reknit | OperatorCommand::KeepPass => {}
            OperatorCommand::Pause => {
                paused = true;
                emit(KnitEvent::Paused { pass });
            }
            OperatorCommand::Resume => {
                paused = false;
                emit(KnitEvent::Resumed { pass });
            }
            OperatorCommand::Back { courses } => {
                pass = plan.back_from(pass, courses);
                save(pass, false)?;
                emit(KnitEvent::Moved {
                    pass,
                    course: plan.course_of(pass),
                    on_machine: None,
                });
            }
            OperatorCommand::Jump { course } => match plan.first_pass_of_course(course) {
                Some(p) => {
                    pass = p;
                    save(pass, false)?;
                    emit(KnitEvent::Moved {
                        pass,
                        course: plan.course_of(pass),
                        on_machine: None,
                    });
                }
                None => emit(KnitEvent::Link {
                    state: LinkState::WaitingForOperator,
                    detail: format!("jump refused: the job has no course {course}"),
                }),
            },
            OperatorCommand::Cancel => {
                save(pass, false)?;
                emit(KnitEvent::Cancelled { pass });
                return Ok(KnitOutcome::Cancelled { pass });
            }
        }
    }
    save(pass, true)?;
    emit(KnitEvent::Finished);
    Ok(KnitOutcome::Finished)
}

fn ranges_text(ranges: &[[u16; 2]], count: u16) -> String {
    ranges
        .iter()
        .map(|[a, b]| format!("{}–{}", needle_name(*a, count), needle_name(*b, count)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Needles in `a` not covered by `b`, as inclusive ranges.
fn difference(a: &[[u16; 2]], b: &[[u16; 2]]) -> Vec<[u16; 2]> {
    let covered = |n: u16| b.iter().any(|[lo, hi]| (*lo..=*hi).contains(&n));
    let mut out: Vec<[u16; 2]> = Vec::new();
    for n in a.iter().flat_map(|[lo, hi]| *lo..=*hi) {
        if covered(n) {
            continue;
        }
        match out.last_mut() {
            Some(last) if last[1] + 1 == n => last[1] = n,
            _ => out.push([n, n]),
        }
    }
    out
}

/// What the operator must do for `pass` (after `prev`).
pub fn instructions(plan: &JobPlan, prev: Option<&Pass>, pass: &Pass) -> String {
    let count = plan.spec.needle_count;
    let mut text = String::new();
    let arrow = match pass.direction {
        Direction::Right => "left → right",
        Direction::Left => "right → left",
    };
    let course = pass.course.map_or_else(
        || "no course (cast-on / bind-off)".to_string(),
        |c| format!("course {c}"),
    );
    text.push_str(&format!(
        "Pass {} — {course}, carriage {arrow}, needles {}–{}\n",
        pass.pass,
        needle_name(pass.working[0], count),
        needle_name(pass.working[1], count)
    ));
    let prev_hold = prev.map_or(&[][..], |p| &p.hold[..]);
    let to_hold = difference(&pass.hold, prev_hold);
    let to_work = difference(prev_hold, &pass.hold);
    if !to_hold.is_empty() {
        text.push_str(&format!(
            "  put in hold (E): {}\n",
            ranges_text(&to_hold, count)
        ));
    }
    if !to_work.is_empty() {
        text.push_str(&format!(
            "  back to work (B): {}\n",
            ranges_text(&to_work, count)
        ));
    }
    if !pass.hold.is_empty() {
        text.push_str(&format!("  in hold: {}\n", ranges_text(&pass.hold, count)));
    }
    let line = &plan.lines[pass.pass as usize];
    let pattern: String = (pass.working[0]..=pass.working[1])
        .map(|n| {
            let selected = line[usize::from(n / 8)] >> (n % 8) & 1 == 1;
            if selected {
                'X'
            } else {
                '.'
            }
        })
        .collect();
    let selected = pattern.chars().filter(|&c| c == 'X').count();
    text.push_str(&format!(
        "  select to D (X = feeder B, {}): {selected} of {} needles\n  {pattern}\n",
        pass.feeder_b,
        pattern.len()
    ));
    text.push_str(&format!(
        "  feeder A: {}, feeder B: {}\n",
        pass.feeder_a, pass.feeder_b
    ));
    for note in &pass.notes {
        text.push_str(&format!("  note: {note}\n"));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::brother::plan::tests::synthetic_stream;

    #[test]
    fn instructions_show_hold_changes_and_pattern() {
        let mut s = synthetic_stream(2, 96, 103, Some);
        s.passes[1].hold = vec![[96, 97]];
        s.passes[1].notes = vec!["join soft yarn".into()];
        let plan = JobPlan::new(&s).unwrap();
        let text = instructions(&plan, Some(&plan.passes[0]), &plan.passes[1]);
        assert!(text.contains("right → left"), "{text}");
        assert!(text.contains("put in hold (E): L4–L3"), "{text}");
        assert!(text.contains("note: join soft yarn"), "{text}");
        let line = &plan.lines[1];
        let expected: String = (96u16..=103)
            .map(|n| {
                if line[usize::from(n / 8)] >> (n % 8) & 1 == 1 {
                    'X'
                } else {
                    '.'
                }
            })
            .collect();
        assert!(text.contains(&expected), "{text}");
        let back = instructions(&plan, Some(&plan.passes[1]), &plan.passes[0]);
        assert!(back.contains("back to work (B): L4–L3"), "{back}");
    }

    #[tokio::test]
    async fn steps_and_resumes_after_confirmation() {
        let dir = tempfile::tempdir().unwrap();
        let job = KnitJob {
            job_id: "a".into(),
            stream: synthetic_stream(5, 10, 30, Some),
            cursor_path: dir.path().join("cursor.json"),
            auto_confirm: false,
            timeouts: Default::default(),
            board: Default::default(),
        };
        let (tx, rx) = mpsc::channel(16);
        let (etx, mut erx) = broadcast::channel(64);
        tx.send(OperatorCommand::Step).await.unwrap();
        tx.send(OperatorCommand::Step).await.unwrap();
        tx.send(OperatorCommand::Cancel).await.unwrap();
        let out = run_assist(job.clone(), rx, etx).await.unwrap();
        assert_eq!(out, KnitOutcome::Cancelled { pass: 2 });
        let mut instructed = vec![];
        while let Ok(e) = erx.try_recv() {
            if let KnitEvent::Instruction { pass, .. } = e {
                instructed.push(pass);
            }
        }
        assert_eq!(instructed, vec![0, 1, 2]);

        // Restart: nothing is shown before the operator confirms pass 2.
        let (tx, rx) = mpsc::channel(16);
        let (etx, mut erx) = broadcast::channel(64);
        for c in [OperatorCommand::Step, OperatorCommand::ConfirmResume] {
            tx.send(c).await.unwrap();
        }
        for _ in 0..3 {
            tx.send(OperatorCommand::Step).await.unwrap();
        }
        let out = run_assist(job.clone(), rx, etx).await.unwrap();
        assert_eq!(out, KnitOutcome::Finished);
        let events: Vec<_> = std::iter::from_fn(|| erx.try_recv().ok()).collect();
        assert_eq!(
            events[0],
            KnitEvent::NeedsConfirmation {
                pass: 2,
                course: Some(2)
            }
        );
        let done: Vec<u32> = events
            .iter()
            .filter_map(|e| match e {
                KnitEvent::PassDone { pass, .. } => Some(*pass),
                _ => None,
            })
            .collect();
        assert_eq!(done, vec![2, 3, 4]);
        assert!(Cursor::load(&job.cursor_path).unwrap().unwrap().finished);
    }
}
