//! A DAT picture back to courses, and courses back to knitout carriage passes: knitd's own
//! reader of the layout its writer draws (the tests also require the third-party decoder).

use super::layout::{bar, code, Layout, BARS, CLOSING_COURSES, OPENING_COURSES};
use super::{DatError, DatImage};
use crate::knitmap::Direction;
use crate::machine::knitout::{Bed, CarriagePass, Needle, NeedleOpKind, Step, YarnOp};

/// One course row of a DAT.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatCourse {
    /// Picture row (0 = bottom).
    pub row: usize,
    /// `None` for a course with no direction (transfer-only).
    pub direction: Option<Direction>,
    /// Settings of option bars 1..=20, left and right (index o − 1); bar 1's entry is the
    /// direction code read from the bar-1 pixel itself.
    pub left: [u8; BARS],
    pub right: [u8; BARS],
    /// Needle-area codes in pass order, as (needle slot, code); stopping marks left out.
    pub ops: Vec<(i32, u8)>,
}

impl DatCourse {
    /// Right option bar `o`'s setting.
    pub fn r(&self, o: usize) -> u8 {
        self.right[o - 1]
    }

    /// Left option bar `o`'s setting.
    pub fn l(&self, o: usize) -> u8 {
        self.left[o - 1]
    }

    /// The carriers of R3: none for 255 or 0, one carrier for 1..=10, digits otherwise.
    pub fn carriers(&self) -> Vec<u8> {
        carriers_of(self.r(bar::CARRIER))
    }

    /// Whether the course only moves yarn: no needle acts (soft misses at most).
    pub fn moves_yarn_only(&self) -> bool {
        self.ops.iter().all(|o| o.1 == code::SOFT_MISS)
    }
}

fn carriers_of(v: u8) -> Vec<u8> {
    match v {
        0 | bar::NO_CARRIER => Vec::new(),
        c @ 1..=10 => vec![c],
        c => c.to_string().bytes().map(|b| b - b'0').collect(),
    }
}

/// Every course row of the picture (rows with option bars on both sides), bottom first, with
/// stopping marks checked.
pub fn decode_courses(img: &DatImage) -> Result<Vec<DatCourse>, DatError> {
    let layout = Layout::from_width(usize::from(img.width)).ok_or(DatError::BadCourse {
        row: 0,
        reason: format!(
            "the picture is {} wide, narrower than its margins",
            img.width
        ),
    })?;
    let direction_code = |v: u8| matches!(v, bar::RIGHTWARD | bar::LEFTWARD | bar::NO_DIRECTION);
    let mut out = Vec::new();
    for row in 0..usize::from(img.height) {
        let px = img.row(row);
        let bars = (2..=BARS)
            .all(|o| px[layout.left_bar(o).0] == o as u8 && px[layout.right_bar(o).0] == o as u8)
            && direction_code(px[layout.left_bar(1).0])
            && direction_code(px[layout.right_bar(1).0]);
        if !bars {
            continue;
        }
        let bad = |reason: String| DatError::BadCourse { row, reason };
        let mut left = [0; BARS];
        let mut right = [0; BARS];
        for o in 1..=BARS {
            left[o - 1] = px[layout.left_bar(o).1];
            right[o - 1] = px[layout.right_bar(o).1];
        }
        for (side, o) in [("L", layout.left_bar(1)), ("R", layout.right_bar(1))] {
            if px[o.1] != 0 {
                return Err(bad(format!(
                    "the {side}1 setting pixel holds {}; the direction belongs in the bar itself",
                    px[o.1]
                )));
            }
        }
        let (dl, dr) = (px[layout.left_bar(1).0], px[layout.right_bar(1).0]);
        if dl != dr {
            return Err(bad(format!(
                "the direction is {dl} on the left and {dr} on the right"
            )));
        }
        left[bar::DIRECTION - 1] = dl;
        right[bar::DIRECTION - 1] = dr;
        let direction = match dr {
            bar::RIGHTWARD => Some(Direction::Right),
            bar::LEFTWARD => Some(Direction::Left),
            _ => None,
        };
        let mut ops = Vec::new();
        let mut marks = Vec::new();
        for slot in 0..layout.slots {
            match px[layout.slot_x(slot)] {
                code::EMPTY => {}
                code::STOP => marks.push(slot as i32),
                c @ (code::KNIT_FRONT
                | code::KNIT_BACK
                | code::TUCK_FRONT
                | code::TUCK_BACK
                | code::MISS_FRONT
                | code::MISS_BACK
                | code::SOFT_MISS
                | code::KNIT_FRONT_BACK) => ops.push((slot as i32, c)),
                c => return Err(bad(format!("unknown needle code {c} at slot {slot}"))),
            }
        }
        match (ops.first(), ops.last()) {
            (Some(first), Some(last)) => {
                if marks != [first.0 - 1, last.0 + 1] {
                    return Err(bad(format!(
                        "stopping marks at {marks:?}, expected one each side of slots {}..={}",
                        first.0, last.0
                    )));
                }
            }
            _ => {
                return Err(bad(
                    "a course with no needle operation (a yarn course needs a soft miss)"
                        .to_string(),
                ))
            }
        }
        if direction == Some(Direction::Left) {
            ops.reverse();
        }
        out.push(DatCourse {
            row,
            direction,
            left,
            right,
            ops,
        });
    }
    Ok(out)
}

/// The program's carriage passes and yarn operations from its courses (the opening and
/// closing courses left out), in the form [`crate::machine::knitout::steps`] gives them: a
/// release before its course's pass, an inhook (R15 = 10, R10 = c) or gripper-in (R10 = c)
/// before it, an outhook (R15 = 20, R10 = 100 + c) or gripper-out after it; soft misses are
/// the writer's own and give no operation.
pub fn program_steps(courses: &[DatCourse]) -> Result<Vec<Step>, DatError> {
    if courses.len() < OPENING_COURSES + CLOSING_COURSES {
        return Err(DatError::BadCourse {
            row: courses.last().map_or(0, |c| c.row),
            reason: format!(
                "{} courses: fewer than the {} opening and {} closing courses",
                courses.len(),
                OPENING_COURSES,
                CLOSING_COURSES
            ),
        });
    }
    let body = &courses[OPENING_COURSES..courses.len() - CLOSING_COURSES];
    let mut steps = Vec::new();
    let mut hooked: Option<u8> = None;
    for course in body {
        let bad = |reason: String| DatError::BadCourse {
            row: course.row,
            reason,
        };
        let carriers = course.carriers();
        let hook = course.r(bar::HOOK);
        let gripper = course.r(bar::GRIPPER);
        let gripper_carrier = || {
            let c = gripper.checked_sub(bar::GRIPPER_OUT).unwrap_or(gripper);
            match carriers_of(c)[..] {
                [c] => Ok(c),
                _ => Err(bad(format!("R10 = {gripper} names no single carrier"))),
            }
        };
        match hook {
            0 if (1..=bar::GRIPPER_OUT).contains(&gripper) => {
                steps.push(Step::Yarn(YarnOp::In(gripper_carrier()?)));
            }
            0 | bar::OUTHOOK => {}
            bar::RELEASEHOOK => {
                let c = hooked
                    .take()
                    .ok_or_else(|| bad("releasehook with no carrier on the hook".to_string()))?;
                steps.push(Step::Yarn(YarnOp::Releasehook(c)));
            }
            bar::INHOOK => {
                if gripper > bar::GRIPPER_OUT || carriers_of(gripper) != carriers {
                    return Err(bad(format!(
                        "inhook course with R10 = {gripper} and R3 = {}",
                        course.r(bar::CARRIER)
                    )));
                }
                let c = gripper_carrier()?;
                hooked = Some(c);
                steps.push(Step::Yarn(YarnOp::Inhook(c)));
            }
            h => return Err(bad(format!("unknown hook operation R15 = {h}"))),
        }
        let needle_ops: Vec<(NeedleOpKind, Needle)> = course
            .ops
            .iter()
            .filter(|o| o.1 != code::SOFT_MISS)
            .map(|&(slot, c)| {
                let (kind, bed) = match c {
                    code::KNIT_FRONT => (NeedleOpKind::Knit, Bed::Front),
                    code::KNIT_BACK => (NeedleOpKind::Knit, Bed::Back),
                    code::TUCK_FRONT => (NeedleOpKind::Tuck, Bed::Front),
                    code::TUCK_BACK => (NeedleOpKind::Tuck, Bed::Back),
                    code::MISS_FRONT => (NeedleOpKind::Miss, Bed::Front),
                    _ => (NeedleOpKind::Miss, Bed::Back),
                };
                // A knit with no yarn drops the loop.
                let kind = if carriers.is_empty() && kind == NeedleOpKind::Knit {
                    NeedleOpKind::Drop
                } else {
                    kind
                };
                (kind, Needle { bed, number: slot })
            })
            .collect();
        if course.ops.iter().any(|o| o.1 == code::KNIT_FRONT_BACK) {
            return Err(bad(
                "an all-needle course inside the program (knitd writes it only to close)"
                    .to_string(),
            ));
        }
        if !needle_ops.is_empty() {
            let direction = course
                .direction
                .ok_or_else(|| bad("a knitting course without a direction".to_string()))?;
            steps.push(Step::Pass(CarriagePass {
                direction,
                carriers: carriers.clone(),
                ops: needle_ops,
                stitch: course.r(bar::STITCH),
                presser: course.r(bar::PRESSER) == bar::PRESSER_ON,
            }));
        }
        if gripper > bar::GRIPPER_OUT {
            let c = gripper_carrier()?;
            steps.push(Step::Yarn(if hook == bar::OUTHOOK {
                YarnOp::Outhook(c)
            } else {
                YarnOp::Out(c)
            }));
        } else if hook == bar::OUTHOOK {
            return Err(bad(format!("outhook course with R10 = {gripper}")));
        }
    }
    Ok(steps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::knitmap::KnittingMap;
    use crate::machine::knitout::{self, KnitoutProgram};
    use crate::machine::profile::MachineCatalog;
    use crate::machine::shima::{write_dat, DatImage};
    use crate::machine::synthetic;

    fn program(map: &KnittingMap) -> KnitoutProgram {
        let cat = MachineCatalog::bundled();
        let e = cat.entry("shima-svr093").unwrap();
        let v = e.vbed.clone().unwrap();
        knitout::from_map(map, &e.profile, &v).unwrap()
    }

    #[test]
    fn dat_decodes_back_to_the_knitout_passes() {
        for map in [
            synthetic::rectangle(10, 6, synthetic::birdseye),
            synthetic::with_yarns(synthetic::short_row_wedge(16, 5), synthetic::stripes3),
            synthetic::two_regions(12, 3),
            synthetic::rectangle(300, 2, synthetic::stripes3),
        ] {
            let prog = program(&map);
            let bytes = write_dat(&prog).unwrap();
            let img = DatImage::from_bytes(&bytes).unwrap();
            assert_eq!(img.to_bytes(), bytes, "byte-exact re-encoding");
            let courses = decode_courses(&img).unwrap();
            assert_eq!(
                program_steps(&courses).unwrap(),
                knitout::steps(&prog).unwrap()
            );
        }
    }

    #[test]
    fn layout_rules_hold() {
        let prog = program(&synthetic::rectangle(8, 3, synthetic::birdseye));
        let img = DatImage::from_bytes(&write_dat(&prog).unwrap()).unwrap();
        let courses = decode_courses(&img).unwrap();
        // Rows 0-4 empty, first course on row 5, opening courses as the reference lays out.
        assert!((0..5).all(|r| img.row(r).iter().all(|&p| p == 0)));
        assert_eq!(courses[0].row, 5);
        let opening: Vec<_> = courses[..3]
            .iter()
            .map(|c| (c.direction, c.ops[0].1))
            .collect();
        assert_eq!(
            opening,
            vec![
                (Some(Direction::Right), 216),
                (Some(Direction::Left), 51),
                (Some(Direction::Right), 52)
            ]
        );
        for c in &courses {
            assert_eq!(c.r(bar::ALWAYS), 1, "row {}", c.row);
            assert_eq!(c.l(bar::RACKING), 10);
            assert_eq!(c.l(bar::DIRECTION), c.r(bar::DIRECTION));
        }
        let last = courses.last().unwrap();
        assert_eq!(last.r(bar::END), 11);
        assert_eq!(last.direction, Some(Direction::Left));
        // Carriage moves flagged exactly when a course repeats the last direction.
        let mut carriage = Direction::Left;
        for c in &courses {
            let d = c.direction.unwrap();
            assert_eq!(c.r(bar::CARRIAGE_MOVE) == 2, d == carriage, "row {}", c.row);
            carriage = d;
        }
        // Width line: the top row, code 1 over every pixel between the bar-1 columns, and
        // nothing else; an empty row below it.
        let top = usize::from(img.height) - 1;
        let layout = Layout::from_width(usize::from(img.width)).unwrap();
        let line = layout.width_line();
        assert_eq!(line.start, 50);
        assert_eq!(line.end, layout.right_bar(1).0);
        for x in 0..usize::from(img.width) {
            assert_eq!(img.get(x, top) == 1, line.contains(&x), "x = {x}");
        }
        assert!(img.row(top - 1).iter().all(|&p| p == 0));
        // The direction sits in the bar-1 pixels; their setting pixels stay empty.
        for c in &courses {
            let px = img.row(c.row);
            let d = px[layout.left_bar(1).0];
            assert!(d == 6 || d == 7, "row {}", c.row);
            assert_eq!(px[layout.right_bar(1).0], d);
            assert_eq!(px[layout.left_bar(1).1], 0);
            assert_eq!(px[layout.right_bar(1).1], 0);
        }
        // Fixed courses carry no stitch number; the last one clears both beds at quarter pitch.
        assert!(courses[..3].iter().all(|c| c.r(bar::STITCH) == 0));
        assert_eq!(last.ops[0].1, code::KNIT_FRONT_BACK);
        assert_eq!(last.l(bar::QUARTER_PITCH), 1);
        // The first program course carries the inhook with its carrier in R10; a yarn course
        // has a soft miss between stopping marks; outhook courses name 100 + the carrier.
        assert_eq!(courses[3].r(bar::HOOK), 10);
        assert_eq!(courses[3].r(bar::GRIPPER), courses[3].r(bar::CARRIER));
        let release: Vec<_> = courses.iter().filter(|c| c.r(bar::HOOK) == 90).collect();
        assert!(!release.is_empty());
        for c in release {
            assert_eq!(c.ops.len(), 1);
            assert_eq!(c.ops[0].1, code::SOFT_MISS);
            assert_eq!(c.r(bar::CARRIER), 255);
            assert_ne!(
                c.r(bar::CARRIAGE_MOVE),
                2,
                "row {}: release on a carriage move",
                c.row
            );
        }
        let outhooks: Vec<_> = courses.iter().filter(|c| c.r(bar::HOOK) == 20).collect();
        assert!(!outhooks.is_empty());
        for c in outhooks {
            assert_eq!(c.r(bar::GRIPPER), 100 + c.r(bar::CARRIER));
            assert_eq!(c.direction, Some(Direction::Right));
        }
    }

    proptest::proptest! {
        #[test]
        fn any_synthetic_map_decodes_back_to_its_knitout(
            wales in 1u32..30, courses in 1u32..8, seed in 0u32..1000, wedge in proptest::bool::ANY
        ) {
            let yarn = move |c: u32, w: u32| {
                if (c * 7 + w * 3 + seed) % 5 < 2 { crate::knitmap::Yarn::Soft } else { crate::knitmap::Yarn::Firm }
            };
            let map = if wedge {
                synthetic::with_yarns(synthetic::short_row_wedge(wales + 9, courses.min(4)), yarn)
            } else {
                synthetic::rectangle(wales, courses, yarn)
            };
            let prog = program(&map);
            knitout::validate(&prog, 11).unwrap();
            let img = DatImage::from_bytes(&write_dat(&prog).unwrap()).unwrap();
            let steps = program_steps(&decode_courses(&img).unwrap()).unwrap();
            proptest::prop_assert_eq!(steps, knitout::steps(&prog).unwrap());
        }
    }

    #[test]
    fn missing_stopping_mark_is_reported() {
        let prog = program(&synthetic::rectangle(6, 2, synthetic::birdseye));
        let mut img = DatImage::from_bytes(&write_dat(&prog).unwrap()).unwrap();
        let layout = Layout::from_width(usize::from(img.width)).unwrap();
        img.set(layout.slot_x(0), 5, 0);
        assert!(matches!(
            decode_courses(&img),
            Err(DatError::BadCourse { row: 5, .. })
        ));
    }
}
