//! Carriage passes: a program's needle operations grouped as the machine runs them, with the
//! stitch number and presser setting of each pass.

use super::{Bed, KnitoutError, KnitoutProgram, Line, Needle, NeedleOpKind, YarnOp};
use crate::knitmap::Direction;

/// Stitch number of passes that no `x-stitch-number` precedes: the CMU knitout-to-dat writer's
/// default (a machine-specific value; knitd always sets the profile's numbers explicitly).
pub const DEFAULT_STITCH_NUMBER: u8 = 5;

/// The fabric presser setting of `x-presser-mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PresserMode {
    On,
    Off,
    /// On for passes that knit one bed only while no yarn is on the inserting hook (the CMU
    /// writer's rule).
    Auto,
}

/// One carriage pass: needle operations in pass order, all in one direction with one set of
/// carriers (empty for drops), one stitch number and one presser setting.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CarriagePass {
    pub direction: Direction,
    pub carriers: Vec<u8>,
    pub ops: Vec<(NeedleOpKind, Needle)>,
    /// `x-stitch-number` in force (DAT option bar R6).
    pub stitch: u8,
    /// Whether the fabric presser is on during the pass (DAT option bar R11).
    pub presser: bool,
}

/// A program as the machine runs it: carriage passes and the yarn operations between them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Step {
    Pass(CarriagePass),
    Yarn(YarnOp),
}

/// The settings that extension lines change between passes.
#[derive(Debug, Clone, Copy)]
struct PassSettings {
    stitch: u8,
    presser: PresserMode,
    /// A yarn is on the inserting hook (from `inhook` to `releasehook`).
    hook_active: bool,
}

impl PassSettings {
    fn presser_on(&self, ops: &[(NeedleOpKind, Needle)]) -> bool {
        match self.presser {
            PresserMode::On => true,
            PresserMode::Off => false,
            PresserMode::Auto => {
                let back = |n: &Needle| matches!(n.bed, Bed::Back | Bed::BackSliders);
                let has_back = ops.iter().any(|o| back(&o.1));
                let has_front = ops.iter().any(|o| !back(&o.1));
                // Off while a yarn is on the hook and on passes that knit both beds.
                !(self.hook_active || has_front && has_back)
            }
        }
    }

    /// Applies an `x-…` line; `None` when knitd does not know the extension.
    fn apply(&mut self, extension: &str) -> Option<Result<(), String>> {
        let words: Vec<&str> = extension.split_whitespace().collect();
        let name = *words.first()?;
        if name != "x-stitch-number" && name != "x-presser-mode" {
            return None;
        }
        let [_, value] = words[..] else {
            return Some(Err(format!("`{extension}` takes exactly one value")));
        };
        if name == "x-stitch-number" {
            match value.parse::<u8>() {
                Ok(n) => self.stitch = n,
                Err(_) => {
                    return Some(Err(format!(
                        "`{extension}`: the stitch number must be 0..=255"
                    )))
                }
            }
        } else {
            self.presser = match value {
                "on" => PresserMode::On,
                "off" => PresserMode::Off,
                "auto" => PresserMode::Auto,
                _ => {
                    return Some(Err(format!(
                        "`{extension}`: the presser mode is on, off or auto"
                    )))
                }
            };
        }
        Some(Ok(()))
    }
}

/// Which operations can share a carriage pass: knits with tucks, misses with misses, drops
/// with drops (as the machine and the DAT decoder see passes).
fn pass_kind(kind: NeedleOpKind) -> u8 {
    match kind {
        NeedleOpKind::Knit | NeedleOpKind::Tuck => 0,
        NeedleOpKind::Miss => 1,
        NeedleOpKind::Drop => 2,
    }
}

/// Groups a program's operations into carriage passes: consecutive needle operations share a
/// pass while direction, carriers, stitch number and presser stay the same, knits and tucks
/// stay with knits and tucks, misses with misses and drops with drops, and each needle comes strictly after the previous one in the pass direction. Yarn
/// operations end a pass; `x-stitch-number` and `x-presser-mode` change the settings of the
/// passes after them.
pub fn steps(program: &KnitoutProgram) -> Result<Vec<Step>, KnitoutError> {
    let mut out: Vec<Step> = Vec::new();
    let mut current: Option<(CarriagePass, PassSettings)> = None;
    let mut settings = PassSettings {
        stitch: DEFAULT_STITCH_NUMBER,
        presser: PresserMode::Off,
        hook_active: false,
    };
    let finish = |out: &mut Vec<Step>, current: &mut Option<(CarriagePass, PassSettings)>| {
        if let Some((mut p, s)) = current.take() {
            p.presser = s.presser_on(&p.ops);
            out.push(Step::Pass(p));
        }
    };
    for (i, line) in program.lines.iter().enumerate() {
        let lineno = i + 2;
        match line {
            Line::Header(..) | Line::Comment(_) => {}
            Line::Yarn(op) => {
                finish(&mut out, &mut current);
                match op {
                    YarnOp::Inhook(_) => settings.hook_active = true,
                    YarnOp::Releasehook(_) => settings.hook_active = false,
                    _ => {}
                }
                out.push(Step::Yarn(*op));
            }
            Line::Needle {
                kind,
                direction,
                needle,
                carriers,
            } => {
                let d = direction.unwrap_or(Direction::Right);
                let continues = current.as_ref().is_some_and(|(p, s)| {
                    let (last_kind, last) = p.ops[p.ops.len() - 1];
                    let moving = match d {
                        Direction::Right => needle.number > last.number,
                        Direction::Left => needle.number < last.number,
                    };
                    p.direction == d
                        && &p.carriers == carriers
                        && pass_kind(last_kind) == pass_kind(*kind)
                        && moving
                        && s.stitch == settings.stitch
                        && s.presser == settings.presser
                });
                if !continues {
                    finish(&mut out, &mut current);
                    current = Some((
                        CarriagePass {
                            direction: d,
                            carriers: carriers.clone(),
                            ops: Vec::new(),
                            stitch: settings.stitch,
                            presser: false,
                        },
                        settings,
                    ));
                }
                if let Some((p, _)) = current.as_mut() {
                    p.ops.push((*kind, *needle));
                }
            }
            Line::Rack(r) if *r == 0.0 => {}
            Line::Extension(x) => match settings.apply(x) {
                Some(Ok(())) => {}
                Some(Err(message)) => {
                    return Err(KnitoutError::Invalid {
                        line: lineno,
                        message,
                    })
                }
                None => {
                    return Err(KnitoutError::Unsupported {
                        line: lineno,
                        op: program_line_name(line),
                    })
                }
            },
            Line::Xfer(..) | Line::Rack(_) | Line::Pause => {
                return Err(KnitoutError::Unsupported {
                    line: lineno,
                    op: program_line_name(line),
                })
            }
        }
    }
    finish(&mut out, &mut current);
    Ok(out)
}

fn program_line_name(line: &Line) -> String {
    match line {
        Line::Xfer(..) => "xfer".to_string(),
        Line::Rack(r) => format!("rack {r}"),
        Line::Pause => "pause".to_string(),
        Line::Extension(x) => x.clone(),
        _ => "operation".to_string(),
    }
}
