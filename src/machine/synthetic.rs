//! Small deterministic knitting maps for tests, golden files, benchmarks and demos: rectangles,
//! short-row wedges and two-region maps, with any yarn pattern. Pure functions of their
//! arguments, so the streams and files made from them are stable byte for byte.

use crate::knitmap::{
    CourseRun, Direction, KnittingMap, Stitch, StitchKind, Yarn, KNITTING_MAP_FORMAT,
};

/// Bird's-eye single-jersey jacquard: soft on every other stitch, shifted each course
/// (floats of one stitch for both yarns).
pub fn birdseye(course: u32, wale: u32) -> Yarn {
    if (course + wale) % 2 == 1 {
        Yarn::Soft
    } else {
        Yarn::Firm
    }
}

/// Vertical stripes three stitches wide (floats of three).
pub fn stripes3(_course: u32, wale: u32) -> Yarn {
    if (wale / 3) % 2 == 1 {
        Yarn::Soft
    } else {
        Yarn::Firm
    }
}

/// Builds a map from course runs in knitting order (course numbers are their order index);
/// every stitch gets `yarn(course, wale)`.
pub fn from_runs(
    wales: u32,
    runs: &[(Direction, u32, u32, u32)],
    yarn: impl Fn(u32, u32) -> Yarn,
) -> KnittingMap {
    let mut stitches = Vec::new();
    let mut course_order = Vec::new();
    for (c, &(direction, first_wale, last_wale, yarn_region)) in runs.iter().enumerate() {
        let course = c as u32;
        course_order.push(CourseRun {
            course,
            direction,
            first_wale,
            last_wale,
            yarn_region,
        });
        for wale in first_wale..=last_wale {
            // A grid of (wales + 1) vertices per course line.
            let v = |cc: u32, ww: u32| cc * (wales + 1) + ww;
            stitches.push(Stitch {
                course,
                wale,
                kind: StitchKind::Quad,
                vertices: vec![
                    v(course, wale),
                    v(course, wale + 1),
                    v(course + 1, wale + 1),
                    v(course + 1, wale),
                ],
                level: 0,
                pattern: None,
                pattern_coord: [course, wale],
                yarn: yarn(course, wale),
            });
        }
    }
    KnittingMap {
        format: KNITTING_MAP_FORMAT.to_string(),
        stitch_width_mm: 4.5,
        stitch_height_mm: 3.5,
        wales,
        courses: runs.len() as u32,
        stitches,
        course_order,
    }
}

/// A rectangle of `wales` × `courses`, directions alternating from `+`, one yarn region.
pub fn rectangle(wales: u32, courses: u32, yarn: impl Fn(u32, u32) -> Yarn) -> KnittingMap {
    let runs: Vec<_> = (0..courses)
        .map(|c| (alternate(c), 0, wales.saturating_sub(1), 0))
        .collect();
    from_runs(wales, &runs, yarn)
}

/// A short-row turn like a heel or the cap of a hemisphere: a full course, `depth` courses
/// each one stitch shorter at both ends, `depth` courses growing back, and a full course.
/// `wales` must exceed `2 * depth`. All firm; repaint with [`with_yarns`].
pub fn short_row_wedge(wales: u32, depth: u32) -> KnittingMap {
    let last = wales.saturating_sub(1);
    let mut runs = vec![(Direction::Right, 0, last, 0)];
    let shrink = (1..=depth).chain((0..depth).rev());
    for (i, d) in shrink.enumerate() {
        runs.push((alternate(i as u32 + 1), d, last - d, 0));
    }
    runs.push((alternate(runs.len() as u32), 0, last, 0));
    from_runs(wales, &runs, |_, _| Yarn::Firm)
}

/// Two yarn regions side by side (like two legs), each `courses_each` courses starting `+`:
/// the left half first, then the right half. With an odd `courses_each` the second region
/// starts on the side where the carriage is not.
pub fn two_regions(wales: u32, courses_each: u32) -> KnittingMap {
    let half = wales / 2;
    let mut runs = Vec::new();
    for c in 0..courses_each {
        runs.push((alternate(c), 0, half - 1, 0));
    }
    for c in 0..courses_each {
        runs.push((alternate(c), half, wales - 1, 1));
    }
    from_runs(wales, &runs, birdseye)
}

/// The same map with every stitch's yarn set by `yarn(course, wale)`.
pub fn with_yarns(mut map: KnittingMap, yarn: impl Fn(u32, u32) -> Yarn) -> KnittingMap {
    for s in &mut map.stitches {
        s.yarn = yarn(s.course, s.wale);
    }
    map
}

fn alternate(i: u32) -> Direction {
    if i % 2 == 0 {
        Direction::Right
    } else {
        Direction::Left
    }
}

/// A KH868 needle stream of `passes` alternating passes (the first going right) over needles
/// `working`, course `course_of(pass)`, needle `n` selected on pass `p` when `selected(n, p)`:
/// for driver tests, benchmarks and the mock.
pub fn needle_stream(
    passes: u32,
    working: [u16; 2],
    course_of: impl Fn(u32) -> Option<u32>,
    selected: impl Fn(u16, u32) -> bool,
) -> crate::machine::stream::NeedleStream {
    use crate::machine::stream::{NeedleStream, Pass, StreamHeader, NEEDLE_STREAM_FORMAT};
    let [lo, hi] = working;
    let passes = (0..passes)
        .map(|p| {
            let mut bytes = [0u8; 25];
            for n in lo..=hi.min(199) {
                if selected(n, p) {
                    bytes[usize::from(n / 8)] |= 1 << (n % 8);
                }
            }
            Pass {
                pass: p,
                course: course_of(p),
                direction: if p % 2 == 0 {
                    Direction::Right
                } else {
                    Direction::Left
                },
                working,
                hold: vec![],
                selection: bytes.iter().map(|b| format!("{b:02x}")).collect(),
                feeder_a: Yarn::Firm.name().into(),
                feeder_b: Yarn::Soft.name().into(),
                notes: vec![],
            }
        })
        .collect();
    NeedleStream {
        header: StreamHeader {
            format: NEEDLE_STREAM_FORMAT.into(),
            machine: "kh868".into(),
            needle_count: 200,
            wale0_needle: lo,
        },
        passes,
    }
}
