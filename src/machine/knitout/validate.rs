//! knitd's own knitout validator: the rules a V-bed needs that the tests check on every program
//! (the tests also run the third-party knitout virtual machine).

use std::collections::BTreeMap;

use super::{steps, KnitoutError, KnitoutProgram, Line, NeedleOpKind, Step, YarnOp};
use crate::knitmap::Direction;
use crate::machine::profile::MIN_LOOPS_BEFORE_RELEASE;

/// What [`validate`] found besides errors.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ValidationReport {
    pub knits: usize,
    pub tucks: usize,
    pub passes: usize,
    /// Longest float seen (needles a carrier skipped between two loops in one pass).
    pub longest_float: u32,
    /// Things that work but deserve a look (knitting on an empty needle …).
    pub warnings: Vec<String>,
    /// Passes that act where another carrier is parked (a kick should have moved it away).
    pub parked_sweeps: usize,
    /// Passes whose carrier starts on the far side of the pass's first needle (a kickback
    /// should have brought it round).
    pub misaligned_passes: usize,
    /// The fewest knit loops a yarn made before its hook was released.
    pub fewest_loops_at_release: Option<u32>,
}

/// Checks a program the way a V-bed needs it: declared carriers, carriers brought in before
/// use and not used after they leave, one yarn-inserting hook whose carrier starts leftward
/// and which no carrier passes while it is engaged, `releasehook` only after the hooked
/// carrier has knitted [`MIN_LOOPS_BEFORE_RELEASE`] loops, no repeated outhooks, every carrier
/// out at the end, and floats within `max_float`. Counts passes over parked carriers and
/// passes that start on the wrong side of their carrier ([`ValidationReport`]).
pub fn validate(
    program: &KnitoutProgram,
    max_float: u32,
) -> Result<ValidationReport, KnitoutError> {
    let declared: Vec<u8> = program
        .header("Carriers")
        .ok_or(KnitoutError::Invalid {
            line: 1,
            message: "the `;;Carriers:` header is missing".to_string(),
        })?
        .split_whitespace()
        .map(|c| c.parse::<u8>())
        .collect::<Result<_, _>>()
        .map_err(|_| KnitoutError::Invalid {
            line: 1,
            message: "`;;Carriers:` must list carrier numbers".to_string(),
        })?;
    let mut report = ValidationReport::default();
    let mut active: Vec<u8> = Vec::new();
    // The hooked carrier, the hook's slot once the carrier has made its first loop, and the
    // knit loops it has made since.
    let mut hook: Option<(u8, Option<i32>, u32)> = None;
    let mut loops = std::collections::BTreeSet::new();
    // Per carrier: (pass direction, needle of last loop) for float measurement.
    let mut last_loop: std::collections::BTreeMap<u8, (Direction, i32)> = Default::default();
    for (i, line) in program.lines.iter().enumerate() {
        let lineno = i + 2;
        let invalid = |message: String| KnitoutError::Invalid {
            line: lineno,
            message,
        };
        match line {
            Line::Yarn(op) => {
                let c = op.carrier();
                if !declared.contains(&c) {
                    return Err(invalid(format!("carrier {c} is not in `;;Carriers:`")));
                }
                match op {
                    YarnOp::In(_) | YarnOp::Inhook(_) => {
                        if active.contains(&c) {
                            return Err(invalid(format!("carrier {c} is already in")));
                        }
                        if matches!(op, YarnOp::Inhook(_)) {
                            if let Some((h, ..)) = hook {
                                return Err(invalid(format!(
                                    "inhook {c} while carrier {h} is still on the yarn-inserting hook"
                                )));
                            }
                            hook = Some((c, None, 0));
                        }
                        active.push(c);
                        last_loop.remove(&c);
                    }
                    YarnOp::Releasehook(_) => match hook {
                        Some((h, _, knits)) if h == c => {
                            if knits == 0 {
                                return Err(invalid(format!(
                                    "releasehook {c} before carrier {c} has knitted: the hook and the needles interfere"
                                )));
                            }
                            if knits < MIN_LOOPS_BEFORE_RELEASE {
                                return Err(invalid(format!(
                                    "releasehook {c} after {knits} knit loop: a yarn must knit at least {MIN_LOOPS_BEFORE_RELEASE} before its hook is released"
                                )));
                            }
                            report.fewest_loops_at_release = Some(
                                report
                                    .fewest_loops_at_release
                                    .map_or(knits, |f| f.min(knits)),
                            );
                            hook = None;
                        }
                        _ => {
                            return Err(invalid(format!(
                                "releasehook {c}: carrier {c} is not on the hook"
                            )))
                        }
                    },
                    YarnOp::Out(_) | YarnOp::Outhook(_) => {
                        if !active.contains(&c) {
                            return Err(invalid(format!("carrier {c} is taken out but is not in")));
                        }
                        match hook {
                            Some((h, ..)) if h == c => {
                                return Err(invalid(format!(
                                    "carrier {c} leaves while still on the hook"
                                )));
                            }
                            Some((h, ..)) if matches!(op, YarnOp::Outhook(_)) => {
                                return Err(invalid(format!(
                                    "outhook {c} while carrier {h} is on the yarn-inserting hook: outhook needs the hook"
                                )));
                            }
                            _ => {}
                        }
                        active.retain(|&a| a != c);
                    }
                }
            }
            Line::Needle {
                kind,
                direction,
                needle,
                carriers,
            } => {
                for c in carriers {
                    if !active.contains(c) {
                        return Err(invalid(format!("carrier {c} is used but not in")));
                    }
                }
                if let Some((h, Some(slot), _)) = hook {
                    if needle.number >= slot && !carriers.is_empty() {
                        return Err(invalid(format!(
                            "{needle} is at or right of the yarn-inserting hook of carrier {h} (slot {slot}); release the hook first"
                        )));
                    }
                }
                let makes_loop = matches!(kind, NeedleOpKind::Knit | NeedleOpKind::Tuck);
                if let Some((h, slot, knits)) = hook.as_mut() {
                    if makes_loop && carriers.contains(h) {
                        if slot.is_none() {
                            if *direction != Some(Direction::Left) {
                                return Err(invalid(format!(
                                    "carrier {h} on the yarn-inserting hook must start leftward"
                                )));
                            }
                            *slot = Some(needle.number + 1);
                        }
                        if *kind == NeedleOpKind::Knit {
                            *knits += 1;
                        }
                    }
                }
                match kind {
                    NeedleOpKind::Knit => {
                        report.knits += 1;
                        if !loops.contains(needle) {
                            report
                                .warnings
                                .push(format!("line {lineno}: knit on empty needle {needle}"));
                        }
                        loops.insert(*needle);
                    }
                    NeedleOpKind::Tuck => {
                        report.tucks += 1;
                        loops.insert(*needle);
                    }
                    NeedleOpKind::Drop => {
                        loops.remove(needle);
                    }
                    NeedleOpKind::Miss => {}
                }
                if makes_loop {
                    if let Some(d) = direction {
                        for &c in carriers {
                            if let Some((ld, ln)) = last_loop.get(&c) {
                                if ld == d {
                                    let gap = (needle.number - ln).unsigned_abs().saturating_sub(1);
                                    report.longest_float = report.longest_float.max(gap);
                                    if gap > max_float {
                                        return Err(invalid(format!(
                                            "carrier {c} floats over {gap} needles to {needle}, more than {max_float}"
                                        )));
                                    }
                                }
                            }
                            last_loop.insert(c, (*d, needle.number));
                        }
                    }
                }
            }
            _ => {}
        }
    }
    if let Some((h, ..)) = hook {
        return Err(KnitoutError::Invalid {
            line: program.lines.len() + 1,
            message: format!("carrier {h} is still on the yarn-inserting hook at the end"),
        });
    }
    if !active.is_empty() {
        return Err(KnitoutError::Invalid {
            line: program.lines.len() + 1,
            message: format!("carriers {active:?} are still in at the end: take them out"),
        });
    }
    let passes = steps(program)?;
    report.passes = passes.iter().filter(|s| matches!(s, Step::Pass(_))).count();
    (report.parked_sweeps, report.misaligned_passes) = carrier_conflicts(&passes);
    Ok(report)
}

/// Where a carrier sits after acting on needle `n` going `d`: the slot it would catch on
/// (n + 1 after a rightward move, n − 1 after a leftward one), as the CMU writer and the
/// knitout-to-dat kickback logic model a parked carrier.
pub fn parked_slot(n: i32, d: Direction) -> i32 {
    match d {
        Direction::Right => n + 1,
        Direction::Left => n - 1,
    }
}

/// Counts passes that act over the slot of another carrier that is in and parked, and passes
/// whose own carrier sits on the far side of the pass's first needle.
fn carrier_conflicts(passes: &[Step]) -> (usize, usize) {
    let mut parked: BTreeMap<u8, Option<i32>> = BTreeMap::new();
    let (mut sweeps, mut misaligned) = (0, 0);
    for step in passes {
        match step {
            Step::Yarn(YarnOp::In(c) | YarnOp::Inhook(c)) => {
                parked.insert(*c, None);
            }
            Step::Yarn(YarnOp::Out(c) | YarnOp::Outhook(c)) => {
                parked.remove(c);
            }
            Step::Yarn(YarnOp::Releasehook(_)) => {}
            Step::Pass(p) => {
                let (Some(a), Some(b)) = (
                    p.ops.iter().map(|o| o.1.number).min(),
                    p.ops.iter().map(|o| o.1.number).max(),
                ) else {
                    continue;
                };
                for (c, slot) in &parked {
                    let Some(slot) = *slot else { continue };
                    if p.carriers.contains(c) {
                        let wrong_side = match p.direction {
                            Direction::Right => slot >= a,
                            Direction::Left => slot <= b,
                        };
                        misaligned += usize::from(wrong_side);
                    } else if (a..=b).contains(&slot) {
                        sweeps += 1;
                    }
                }
                if let Some(&(_, last)) = p.ops.last() {
                    for c in &p.carriers {
                        parked.insert(*c, Some(parked_slot(last.number, p.direction)));
                    }
                }
            }
        }
    }
    (sweeps, misaligned)
}
