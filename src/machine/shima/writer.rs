//! A knitout program to a DAT picture, laid out as KnitPaint and the CMU knitout-to-dat writer
//! lay it out (see `docs/machine-outputs.md`).
//!
//! One course per carriage pass ([`crate::machine::knitout::steps`]), with its stitch number
//! (R6, from `x-stitch-number`) and presser (R11 = 101, from `x-presser-mode`). Yarn
//! operations become settings, as the CMU writer does:
//! - `inhook c`: R15 = 10 and R10 = c on carrier c's first pass, which must go leftward;
//! - `releasehook c`: a course of its own going the way the hook came in (leftward), with no
//!   yarn (R3 = 255), R15 = 90 and a soft miss (16) at the needle where carrier c last acted.
//!   KnitPaint refuses a release on a carriage-move course, so when the course before it went
//!   the same way, an empty course the other way (a soft miss, no yarn) comes first;
//! - `outhook c`: R15 = 20 and R10 = 100 + c on carrier c's last pass when that pass went
//!   rightward with carrier c alone and the presser off; otherwise a rightward course of its
//!   own with R3 = c and a soft miss at carrier c's last needle (a course with no needle
//!   operation cannot be read back);
//! - `in c` / `out c` (the gripper alone): R10 = c on the first pass / a course with R10 =
//!   100 + c.
//!
//! A course that goes the way the carriage last went gets R5 = 2 (carriage move); the carriage
//! starts and ends on the left.

use std::collections::BTreeMap;

use super::layout::{bar, code, Layout, CLOSING_COURSES, EMPTY_ROWS};
use super::{DatError, DatImage};
use crate::knitmap::Direction;
use crate::machine::knitout::{
    self, Bed, CarriagePass, KnitoutProgram, Needle, NeedleOpKind, Step, YarnOp,
    DEFAULT_STITCH_NUMBER,
};

/// The DAT file bytes for `program`.
pub fn write_dat(program: &KnitoutProgram) -> Result<Vec<u8>, DatError> {
    Ok(dat_image(program)?.to_bytes())
}

/// One course row before it is drawn.
#[derive(Debug, Clone)]
struct Course {
    direction: Direction,
    /// Needle-area codes by needle number.
    ops: Vec<(i32, u8)>,
    left: [u8; 20],
    right: [u8; 20],
    /// Whether the course comes from a carriage pass of the program (not a fixed course or a
    /// yarn course of the writer's own).
    from_pass: bool,
}

impl Course {
    fn new(direction: Direction, stitch: u8) -> Course {
        let mut c = Course {
            direction,
            ops: Vec::new(),
            left: [0; 20],
            right: [0; 20],
            from_pass: false,
        };
        let d = match direction {
            Direction::Right => bar::RIGHTWARD,
            Direction::Left => bar::LEFTWARD,
        };
        // The direction is drawn into the bar-1 pixels themselves (see `draw`); the settings
        // array keeps it so that `draw` needs nothing else.
        c.left[bar::DIRECTION - 1] = d;
        c.right[bar::DIRECTION - 1] = d;
        c.right[bar::CARRIER - 1] = bar::NO_CARRIER;
        c.right[bar::STITCH - 1] = stitch;
        c.right[bar::ALWAYS - 1] = 1;
        c.left[bar::RACKING - 1] = bar::NO_RACKING;
        c
    }

    /// A course with one soft miss at `needle` and no yarn (R3 = 255).
    fn soft_miss(direction: Direction, stitch: u8, needle: i32) -> Course {
        let mut c = Course::new(direction, stitch);
        c.ops = vec![(needle, code::SOFT_MISS)];
        c
    }

    fn set(&mut self, o: usize, v: u8) {
        self.right[o - 1] = v;
    }

    fn get(&self, o: usize) -> u8 {
        self.right[o - 1]
    }
}

fn op_code(kind: NeedleOpKind, needle: Needle) -> u8 {
    let back = matches!(needle.bed, Bed::Back | Bed::BackSliders);
    match (kind, back) {
        (NeedleOpKind::Knit | NeedleOpKind::Drop, false) => code::KNIT_FRONT,
        (NeedleOpKind::Knit | NeedleOpKind::Drop, true) => code::KNIT_BACK,
        (NeedleOpKind::Tuck, false) => code::TUCK_FRONT,
        (NeedleOpKind::Tuck, true) => code::TUCK_BACK,
        (NeedleOpKind::Miss, false) => code::MISS_FRONT,
        (NeedleOpKind::Miss, true) => code::MISS_BACK,
    }
}

/// R3 value for a carrier set: one carrier is its number, several are their digits joined.
fn carrier_code(pass: usize, carriers: &[u8]) -> Result<u8, DatError> {
    match carriers {
        [] => Ok(bar::NO_CARRIER),
        [c] if (1..=10).contains(c) => Ok(*c),
        _ => {
            let err = || DatError::CarrierCode {
                pass,
                carriers: carriers.to_vec(),
            };
            let mut v: u32 = 0;
            for &c in carriers {
                if !(1..=9).contains(&c) {
                    return Err(err());
                }
                v = v * 10 + u32::from(c);
            }
            u8::try_from(v)
                .ok()
                .filter(|&v| v != bar::NO_CARRIER)
                .ok_or_else(err)
        }
    }
}

/// The DAT picture for `program`.
pub fn dat_image(program: &KnitoutProgram) -> Result<DatImage, DatError> {
    let steps = knitout::steps(program)?;
    let needles = steps.iter().flat_map(|s| match s {
        Step::Pass(p) => p.ops.iter().map(|o| o.1.number).collect::<Vec<_>>(),
        Step::Yarn(_) => Vec::new(),
    });
    let (mut min_needle, mut max_needle) = (1, 1);
    for n in needles {
        min_needle = min_needle.min(n);
        max_needle = max_needle.max(n);
    }
    if min_needle < 1 {
        return Err(DatError::NegativeNeedle { needle: min_needle });
    }
    // Slots 0..=max+1: a stopping mark fits each side of any pass.
    let layout = Layout {
        slots: max_needle as usize + 2,
    };
    let all: Vec<i32> = (1..=max_needle).collect();
    // The fixed courses carry no stitch number (R6 = 0), as in the CMU writer.
    let fixed = |c: u8, d: Direction| {
        let mut course = Course::new(d, 0);
        course.ops = all.iter().map(|&n| (n, c)).collect();
        course
    };
    let mut builder = Builder {
        courses: vec![
            fixed(code::MISS_FRONT, Direction::Right),
            fixed(code::KNIT_FRONT, Direction::Left),
            fixed(code::KNIT_BACK, Direction::Right),
        ],
        last_needle: BTreeMap::new(),
        hook: None,
        pending_in: None,
        stitch: DEFAULT_STITCH_NUMBER,
    };
    for (i, step) in steps.iter().enumerate() {
        builder.step(i, step)?;
    }
    if let Some(p) = builder.pending_in {
        return Err(dangling(steps.len(), p));
    }
    let mut courses = builder.courses;
    // Closing courses as the CMU writer ends: front and back knit with no yarn, then the
    // quarter-pitch all-needle course that clears both beds with drop detection on (R7 = 11);
    // the carriage finishes on the left.
    courses.push(fixed(code::KNIT_FRONT, Direction::Left));
    courses.push(fixed(code::KNIT_BACK, Direction::Right));
    let mut last = fixed(code::KNIT_FRONT_BACK, Direction::Left);
    last.left[bar::QUARTER_PITCH - 1] = 1;
    last.set(bar::END, bar::LAST_COURSE);
    courses.push(last);
    debug_assert_eq!(CLOSING_COURSES, 3);
    // Carriage moves: the carriage starts on the left (as if it had last gone leftward).
    let mut carriage = Direction::Left;
    for course in &mut courses {
        if course.direction == carriage {
            course.set(bar::CARRIAGE_MOVE, bar::MOVE);
        }
        carriage = course.direction;
    }
    draw(layout, &courses)
}

fn dangling(pass: usize, op: YarnOp) -> DatError {
    DatError::DanglingYarnIn {
        pass,
        op: match op {
            YarnOp::Inhook(_) => "inhook",
            _ => "in",
        },
        carrier: op.carrier(),
    }
}

/// The program courses, step by step.
struct Builder {
    courses: Vec<Course>,
    /// Needle of each active carrier's last operation.
    last_needle: BTreeMap<u8, i32>,
    /// The carrier on the yarn-inserting hook and the direction it came in.
    hook: Option<(u8, Direction)>,
    /// `in` / `inhook` waiting for the carrier's first pass.
    pending_in: Option<YarnOp>,
    /// Stitch number of the latest pass (for the writer's own yarn courses).
    stitch: u8,
}

impl Builder {
    fn last_direction(&self) -> Direction {
        self.courses.last().map_or(Direction::Left, |c| c.direction)
    }

    fn needle_of(&self, step: usize, op: YarnOp) -> Result<i32, DatError> {
        self.last_needle
            .get(&op.carrier())
            .copied()
            .ok_or(DatError::YarnWithoutPosition {
                pass: step,
                op: op.keyword(),
                carrier: op.carrier(),
            })
    }

    fn step(&mut self, i: usize, step: &Step) -> Result<(), DatError> {
        match step {
            Step::Pass(p) => self.pass(i, p),
            Step::Yarn(op) => {
                if let Some(p) = self.pending_in.take() {
                    return Err(dangling(i, p));
                }
                match op {
                    YarnOp::In(_) | YarnOp::Inhook(_) => {
                        self.pending_in = Some(*op);
                        Ok(())
                    }
                    YarnOp::Releasehook(c) => self.releasehook(i, *c),
                    YarnOp::Out(_) | YarnOp::Outhook(_) => self.out(i, *op),
                }
            }
        }
    }

    fn pass(&mut self, i: usize, p: &CarriagePass) -> Result<(), DatError> {
        let mut course = Course::new(p.direction, p.stitch);
        course.from_pass = true;
        let carriers = carrier_code(i, &p.carriers)?;
        course.set(bar::CARRIER, carriers);
        if p.presser {
            course.set(bar::PRESSER, bar::PRESSER_ON);
        }
        course.ops = p
            .ops
            .iter()
            .map(|&(k, n)| (n.number, op_code(k, n)))
            .collect();
        if let Some(op) = self.pending_in.take() {
            if !p.carriers.contains(&op.carrier()) {
                return Err(dangling(i, op));
            }
            if let YarnOp::Inhook(c) = op {
                if p.direction != Direction::Left {
                    return Err(DatError::InhookRightward {
                        pass: i,
                        carrier: c,
                    });
                }
                course.set(bar::HOOK, bar::INHOOK);
                self.hook = Some((c, p.direction));
            }
            course.set(bar::GRIPPER, carriers);
        }
        if let Some(&(_, n)) = p.ops.last() {
            for &c in &p.carriers {
                self.last_needle.insert(c, n.number);
            }
        }
        self.stitch = p.stitch;
        self.courses.push(course);
        Ok(())
    }

    fn releasehook(&mut self, i: usize, c: u8) -> Result<(), DatError> {
        let direction = match self.hook.take() {
            Some((h, d)) if h == c => d,
            _ => {
                return Err(DatError::ReleaseWithoutHook {
                    pass: i,
                    carrier: c,
                })
            }
        };
        let needle = self.needle_of(i, YarnOp::Releasehook(c))?;
        if self.last_direction() == direction {
            // Without it the release course would be a carriage move, which KnitPaint refuses.
            self.courses
                .push(Course::soft_miss(direction.reversed(), self.stitch, needle));
        }
        let mut course = Course::soft_miss(direction, self.stitch, needle);
        course.set(bar::HOOK, bar::RELEASEHOOK);
        self.courses.push(course);
        Ok(())
    }

    fn out(&mut self, i: usize, op: YarnOp) -> Result<(), DatError> {
        let c = op.carrier();
        let needle = self.needle_of(i, op)?;
        let code = carrier_code(i, &[c])?;
        let gripper = bar::GRIPPER_OUT.saturating_add(code);
        let hook = matches!(op, YarnOp::Outhook(_));
        let mergeable = self.courses.last().is_some_and(|last| {
            last.from_pass
                && last.direction == Direction::Right
                && last.get(bar::CARRIER) == code
                && last.get(bar::HOOK) == 0
                && last.get(bar::GRIPPER) == 0
                && last.get(bar::PRESSER) == 0
                && last.ops.iter().all(|o| o.0 <= needle)
        });
        let course = if mergeable {
            self.courses.last_mut()
        } else {
            let mut course = Course::soft_miss(Direction::Right, self.stitch, needle);
            course.set(bar::CARRIER, code);
            self.courses.push(course);
            self.courses.last_mut()
        };
        if let Some(course) = course {
            course.set(bar::GRIPPER, gripper);
            if hook {
                course.set(bar::HOOK, bar::OUTHOOK);
            }
        }
        self.last_needle.remove(&c);
        Ok(())
    }
}

fn draw(layout: Layout, courses: &[Course]) -> Result<DatImage, DatError> {
    let width = layout.width();
    let height = EMPTY_ROWS + courses.len() + 2;
    let width16 = u16::try_from(width).map_err(|_| DatError::TooWide {
        width,
        max_needle: layout.slots as i32 - 2,
    })?;
    let height16 = u16::try_from(height).map_err(|_| DatError::TooTall { height })?;
    let mut img = DatImage::blank(width16, height16);
    for (k, course) in courses.iter().enumerate() {
        let row = EMPTY_ROWS + k;
        for o in 1..=20 {
            let (bx, sx) = layout.left_bar(o);
            if o == bar::DIRECTION {
                img.set(bx, row, course.left[o - 1]);
            } else {
                img.set(bx, row, o as u8);
                img.set(sx, row, course.left[o - 1]);
            }
            let (bx, sx) = layout.right_bar(o);
            if o == bar::DIRECTION {
                img.set(bx, row, course.right[o - 1]);
            } else {
                img.set(bx, row, o as u8);
                img.set(sx, row, course.right[o - 1]);
            }
        }
        let (Some(lo), Some(hi)) = (
            course.ops.iter().map(|o| o.0).min(),
            course.ops.iter().map(|o| o.0).max(),
        ) else {
            continue;
        };
        for &(n, c) in &course.ops {
            img.set(layout.slot_x(n as usize), row, c);
        }
        img.set(layout.slot_x(lo as usize - 1), row, code::STOP);
        img.set(layout.slot_x(hi as usize + 1), row, code::STOP);
    }
    let width_row = height - 1;
    for x in layout.width_line() {
        img.set(x, width_row, code::WIDTH_LINE);
    }
    Ok(img)
}
