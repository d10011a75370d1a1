//! A DAT picture back to courses, and courses back to knitout carriage passes.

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
    /// Settings of option bars 1..=20, left and right (index o − 1).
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
        match self.r(bar::CARRIER) {
            0 | bar::NO_CARRIER => Vec::new(),
            c @ 1..=10 => vec![c],
            c => c.to_string().bytes().map(|b| b - b'0').collect(),
        }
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
    let mut out = Vec::new();
    for row in 0..usize::from(img.height) {
        let px = img.row(row);
        let bars = (1..=BARS)
            .all(|o| px[layout.left_bar(o).0] == o as u8 && px[layout.right_bar(o).0] == o as u8);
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
        let direction = match right[bar::DIRECTION - 1] {
            bar::RIGHTWARD => Some(Direction::Right),
            bar::LEFTWARD => Some(Direction::Left),
            bar::NO_DIRECTION => None,
            v => return Err(bad(format!("direction bar holds {v}, expected 6, 7 or 1"))),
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
                | code::MISS_BACK) => ops.push((slot as i32, c)),
                c => return Err(bad(format!("unknown needle code {c} at slot {slot}"))),
            }
        }
        if let (Some(first), Some(last)) = (ops.first(), ops.last()) {
            if marks != [first.0 - 1, last.0 + 1] {
                return Err(bad(format!(
                    "stopping marks at {marks:?}, expected one each side of slots {}..={}",
                    first.0, last.0
                )));
            }
        } else if !marks.is_empty() {
            return Err(bad(
                "stopping marks on a course with no operations".to_string()
            ));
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
/// closing courses left out), in the form [`crate::machine::knitout::steps`] gives them.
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
        let first = carriers.first().copied();
        let hook = course.r(bar::HOOK);
        let gripper = course.r(bar::GRIPPER);
        if hook == bar::RELEASEHOOK {
            let c = hooked
                .take()
                .ok_or_else(|| bad("releasehook with no carrier on the hook".to_string()))?;
            steps.push(Step::Yarn(YarnOp::Releasehook(c)));
        }
        if course.ops.is_empty() {
            let c = first.ok_or_else(|| bad("a yarn course with no carrier".to_string()))?;
            match (hook, gripper) {
                (bar::OUTHOOK, 0) => steps.push(Step::Yarn(YarnOp::Outhook(c))),
                (0, g) if g > 100 => steps.push(Step::Yarn(YarnOp::Out(g - 100))),
                (bar::RELEASEHOOK, 0) => {}
                _ => {
                    return Err(bad(format!(
                        "a course with no operations and R15 = {hook}, R10 = {gripper}"
                    )))
                }
            }
            continue;
        }
        let direction = course
            .direction
            .ok_or_else(|| bad("a knitting course without a direction".to_string()))?;
        if hook == bar::INHOOK {
            let c = first.ok_or_else(|| bad("inhook on a course with no carrier".to_string()))?;
            hooked = Some(c);
            steps.push(Step::Yarn(YarnOp::Inhook(c)));
        }
        if (1..=100).contains(&gripper) {
            steps.push(Step::Yarn(YarnOp::In(gripper)));
        }
        let ops = course
            .ops
            .iter()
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
        steps.push(Step::Pass(CarriagePass {
            direction,
            carriers,
            ops,
        }));
    }
    Ok(steps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::knitmap::KnittingMap;
    use crate::machine::knitout::{self, KnitoutProgram};
    use crate::machine::profile::{MachineCatalog, VBedSettings};
    use crate::machine::shima::{write_dat, DatImage};
    use crate::machine::synthetic;

    fn program(map: &KnittingMap) -> (KnitoutProgram, VBedSettings) {
        let cat = MachineCatalog::bundled();
        let e = cat.entry("shima-svr093").unwrap();
        let v = e.vbed.clone().unwrap();
        (knitout::from_map(map, &e.profile, &v).unwrap(), v)
    }

    #[test]
    fn dat_decodes_back_to_the_knitout_passes() {
        for map in [
            synthetic::rectangle(10, 6, synthetic::birdseye),
            synthetic::with_yarns(synthetic::short_row_wedge(16, 5), synthetic::stripes3),
            synthetic::two_regions(12, 3),
            synthetic::rectangle(300, 2, synthetic::stripes3),
        ] {
            let (prog, v) = program(&map);
            let bytes = write_dat(&prog, &v).unwrap();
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
        let (prog, v) = program(&synthetic::rectangle(8, 3, synthetic::birdseye));
        let img = DatImage::from_bytes(&write_dat(&prog, &v).unwrap()).unwrap();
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
        // Width line: the top row, code 1 over every slot; an empty row below it.
        let top = usize::from(img.height) - 1;
        let layout = Layout::from_width(usize::from(img.width)).unwrap();
        assert!((0..layout.slots).all(|s| img.get(layout.slot_x(s), top) == 1));
        assert!(img.row(top - 1).iter().all(|&p| p == 0));
        // The first program course carries the inhook, and a later one the releasehook.
        assert_eq!(courses[3].r(bar::HOOK), 10);
        assert!(courses.iter().any(|c| c.r(bar::HOOK) == 90));
        assert!(courses.iter().any(|c| c.r(bar::HOOK) == 20));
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
            let (prog, v) = program(&map);
            knitout::validate(&prog, 11).unwrap();
            let img = DatImage::from_bytes(&write_dat(&prog, &v).unwrap()).unwrap();
            let steps = program_steps(&decode_courses(&img).unwrap()).unwrap();
            proptest::prop_assert_eq!(steps, knitout::steps(&prog).unwrap());
        }
    }

    #[test]
    fn missing_stopping_mark_is_reported() {
        let (prog, v) = program(&synthetic::rectangle(6, 2, synthetic::birdseye));
        let mut img = DatImage::from_bytes(&write_dat(&prog, &v).unwrap()).unwrap();
        let layout = Layout::from_width(usize::from(img.width)).unwrap();
        img.set(layout.slot_x(0), 5, 0);
        assert!(matches!(
            decode_courses(&img),
            Err(DatError::BadCourse { row: 5, .. })
        ));
    }
}
