//! A knitout program to a DAT picture.
//!
//! One course per carriage pass ([`crate::machine::knitout::steps`]). Yarn operations become
//! settings: `inhook c` puts R15 = 10 and `in c` R10 = c on carrier c's next pass;
//! `releasehook` puts R15 = 90 on the next pass (or a course of its own when a yarn operation
//! comes first); `outhook c` / `out c` get a course of their own (R3 = c, R15 = 20 / R10 =
//! 100 + c) with no needle operations. A course that goes the way the carriage last went gets
//! R5 = 2 (carriage move); the carriage starts and ends on the left.

use super::layout::{bar, code, Layout, CLOSING_COURSES, EMPTY_ROWS};
use super::{DatError, DatImage};
use crate::knitmap::Direction;
use crate::machine::knitout::{
    self, Bed, CarriagePass, KnitoutProgram, Needle, NeedleOpKind, Step, YarnOp,
};
use crate::machine::profile::VBedSettings;

/// The DAT file bytes for `program`.
pub fn write_dat(program: &KnitoutProgram, vbed: &VBedSettings) -> Result<Vec<u8>, DatError> {
    Ok(dat_image(program, vbed)?.to_bytes())
}

/// One course row before it is drawn.
#[derive(Debug, Clone)]
struct Course {
    direction: Direction,
    /// Needle-area codes by needle number.
    ops: Vec<(i32, u8)>,
    left: [u8; 20],
    right: [u8; 20],
}

impl Course {
    fn new(direction: Direction, stitch: u8) -> Course {
        let mut c = Course {
            direction,
            ops: Vec::new(),
            left: [0; 20],
            right: [0; 20],
        };
        let d = match direction {
            Direction::Right => bar::RIGHTWARD,
            Direction::Left => bar::LEFTWARD,
        };
        c.left[bar::DIRECTION - 1] = d;
        c.right[bar::DIRECTION - 1] = d;
        c.right[bar::CARRIER - 1] = bar::NO_CARRIER;
        c.right[bar::STITCH - 1] = stitch;
        c.right[bar::ALWAYS - 1] = 1;
        c.left[bar::RACKING - 1] = bar::NO_RACKING;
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
pub fn dat_image(program: &KnitoutProgram, vbed: &VBedSettings) -> Result<DatImage, DatError> {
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
    let stitch = vbed.stitch_number;
    let mut courses = Vec::new();
    let all: Vec<i32> = (1..=max_needle).collect();
    for (c, d) in [
        (code::MISS_FRONT, Direction::Right),
        (code::KNIT_FRONT, Direction::Left),
        (code::KNIT_BACK, Direction::Right),
    ] {
        let mut course = Course::new(d, stitch);
        course.ops = all.iter().map(|&n| (n, c)).collect();
        courses.push(course);
    }
    program_courses(&steps, stitch, &mut courses)?;
    // Closing courses end leftward: the carriage finishes on the left.
    for (i, (c, d)) in [
        (code::KNIT_FRONT, Direction::Left),
        (code::KNIT_BACK, Direction::Right),
        (code::MISS_FRONT, Direction::Left),
    ]
    .into_iter()
    .enumerate()
    {
        let mut course = Course::new(d, stitch);
        course.ops = all.iter().map(|&n| (n, c)).collect();
        if i + 1 == CLOSING_COURSES {
            course.set(bar::END, bar::LAST_COURSE);
        }
        courses.push(course);
    }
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

/// The courses of the program's steps, appended to `courses`.
fn program_courses(steps: &[Step], stitch: u8, courses: &mut Vec<Course>) -> Result<(), DatError> {
    let mut pending_in: Option<YarnOp> = None;
    let mut pending_release: Option<u8> = None;
    let mut hooked: Option<u8> = None;
    let opposite = |courses: &Vec<Course>| {
        courses
            .last()
            .map_or(Direction::Right, |c: &Course| c.direction.reversed())
    };
    let dangling = |pass: usize, op: YarnOp| DatError::DanglingYarnIn {
        pass,
        op: match op {
            YarnOp::Inhook(_) => "inhook",
            _ => "in",
        },
        carrier: op.carrier(),
    };
    for (i, step) in steps.iter().enumerate() {
        match step {
            Step::Yarn(op) => {
                if let Some(p) = pending_in.take() {
                    return Err(dangling(i, p));
                }
                match op {
                    YarnOp::In(_) | YarnOp::Inhook(_) => {
                        flush_release(&mut pending_release, stitch, courses, opposite(courses));
                        if let YarnOp::Inhook(c) = op {
                            hooked = Some(*c);
                        }
                        pending_in = Some(*op);
                    }
                    YarnOp::Releasehook(c) => {
                        pending_release = Some(hooked.take().unwrap_or(*c));
                    }
                    YarnOp::Out(c) | YarnOp::Outhook(c) => {
                        flush_release(&mut pending_release, stitch, courses, opposite(courses));
                        let mut course = Course::new(opposite(courses), stitch);
                        course.set(bar::CARRIER, carrier_code(i, &[*c])?);
                        match op {
                            YarnOp::Out(_) => course.set(bar::GRIPPER, 100 + *c),
                            _ => course.set(bar::HOOK, bar::OUTHOOK),
                        }
                        courses.push(course);
                    }
                }
            }
            Step::Pass(p) => {
                let mut course = pass_course(i, p, stitch)?;
                if let Some(op) = pending_in.take() {
                    if !p.carriers.contains(&op.carrier()) {
                        return Err(dangling(i, op));
                    }
                    match op {
                        YarnOp::Inhook(_) => course.set(bar::HOOK, bar::INHOOK),
                        _ => course.set(bar::GRIPPER, op.carrier()),
                    }
                }
                if pending_release.is_some() {
                    if course.get(bar::HOOK) == 0 {
                        course.set(bar::HOOK, bar::RELEASEHOOK);
                        pending_release = None;
                    } else {
                        flush_release(&mut pending_release, stitch, courses, opposite(courses));
                    }
                }
                courses.push(course);
            }
        }
    }
    if let Some(p) = pending_in {
        return Err(dangling(steps.len(), p));
    }
    flush_release(&mut pending_release, stitch, courses, opposite(courses));
    Ok(())
}

/// A course of its own for a pending releasehook.
fn flush_release(pending: &mut Option<u8>, stitch: u8, courses: &mut Vec<Course>, d: Direction) {
    if let Some(c) = pending.take() {
        let mut course = Course::new(d, stitch);
        course.set(bar::CARRIER, c);
        course.set(bar::HOOK, bar::RELEASEHOOK);
        courses.push(course);
    }
}

fn pass_course(i: usize, p: &CarriagePass, stitch: u8) -> Result<Course, DatError> {
    let mut course = Course::new(p.direction, stitch);
    course.set(bar::CARRIER, carrier_code(i, &p.carriers)?);
    course.ops = p
        .ops
        .iter()
        .map(|&(k, n)| (n.number, op_code(k, n)))
        .collect();
    Ok(course)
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
            img.set(bx, row, o as u8);
            img.set(sx, row, course.left[o - 1]);
            let (bx, sx) = layout.right_bar(o);
            img.set(bx, row, o as u8);
            img.set(sx, row, course.right[o - 1]);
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
    for slot in 0..layout.slots {
        img.set(layout.slot_x(slot), width_row, code::WIDTH_LINE);
    }
    Ok(img)
}
