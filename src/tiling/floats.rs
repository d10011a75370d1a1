//! Floats of a tiled knitting map (paper Fig. 6).
//!
//! In single-jersey jacquard both yarns travel with the carrier; at every stitch one of them
//! forms the loop and the other passes behind it. A *float* of a yarn is a run of consecutive
//! needle positions the yarn passes without forming a loop, between two loops of it along the
//! knitting path. The path is the yarn region's courses in `course_order`, each in its knitting
//! direction. Between two courses the carrier moves from the end of one course to the start of
//! the next; if they are not neighbours, the needles in between are floated too (Fig. 6, purple).
//! Floats inside one course are the in-course floats (Fig. 6, yellow). The yarn's tail before
//! its first loop and after its last loop in a region is not a float.

use serde::{Deserialize, Serialize};

use crate::knitmap::{Direction, KnittingMap, Yarn};

/// One float over the limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LongFloat {
    pub yarn: Yarn,
    /// Course and wale of the first needle floated past.
    pub course: u32,
    pub wale: u32,
    /// Course and wale of the last needle floated past (the same course for in-course floats).
    pub end_course: u32,
    pub end_wale: u32,
    /// Needles floated past.
    pub length: u32,
    /// Whether the float crosses from one course to the next.
    pub between_courses: bool,
}

/// The longest in-course float of each yarn in one course.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CourseFloats {
    pub course: u32,
    pub firm: u32,
    pub soft: u32,
}

/// What [`analyse`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FloatReport {
    pub max_float: u32,
    /// Longest in-course float of each yarn over the whole map.
    pub longest_in_course_firm: u32,
    pub longest_in_course_soft: u32,
    /// Longest float crossing between courses, per yarn.
    pub longest_between_courses_firm: u32,
    pub longest_between_courses_soft: u32,
    /// Courses knitted right after a course they do not neighbour (carrier jumps), and the
    /// longest such jump in needles.
    pub course_jumps: usize,
    pub longest_course_jump: u32,
    /// Per course (in knitting order), the longest in-course float of each yarn.
    pub per_course: Vec<CourseFloats>,
    /// Every float longer than `max_float`.
    pub over_limit: Vec<LongFloat>,
}

impl FloatReport {
    /// Whether every float is within the limit.
    pub fn ok(&self) -> bool {
        self.over_limit.is_empty()
    }
}

/// A float as found by the walk, with the stitches it passes (for breaking it).
struct Run {
    float: LongFloat,
    /// (position along the run, stitch index) of the stitches passed (carrier-jump needles
    /// have positions but no stitch).
    stitches: Vec<(u32, usize)>,
}

/// Per-yarn state of the walk.
#[derive(Default)]
struct Track {
    /// A loop of this yarn has been formed in the current yarn region.
    started: bool,
    length: u32,
    start: Option<(u32, u32)>,
    last: (u32, u32),
    stitches: Vec<(u32, usize)>,
}

fn yarn_index(y: Yarn) -> usize {
    match y {
        Yarn::Firm => 0,
        Yarn::Soft => 1,
    }
}

const YARNS: [Yarn; 2] = [Yarn::Firm, Yarn::Soft];

/// Walks every yarn path and calls `found` for every float (with its stitches when `keep` says
/// the float is long enough to be kept).
fn walk(map: &KnittingMap, mut found: impl FnMut(Run), keep: impl Fn(u32) -> bool) -> Walk {
    let by_course = map.stitches_by_course();
    let mut tracks = [Track::default(), Track::default()];
    let mut per_course = Vec::with_capacity(map.course_order.len());
    let mut jumps = 0usize;
    let mut longest_jump = 0u32;
    let mut previous: Option<(u32, u32, u32)> = None; // (yarn region, last course, last wale)
    for run in &map.course_order {
        let Some(list) = by_course.get(run.course as usize) else {
            continue;
        };
        if list.is_empty() {
            continue;
        }
        let ordered: Box<dyn Iterator<Item = &usize>> = match run.direction {
            Direction::Right => Box::new(list.iter()),
            Direction::Left => Box::new(list.iter().rev()),
        };
        let ordered: Vec<usize> = ordered.copied().collect();
        let first_wale = map.stitches[ordered[0]].wale;
        match previous {
            Some((region, last_course, last_wale)) if region == run.yarn_region => {
                let gap = first_wale.abs_diff(last_wale).saturating_sub(1);
                if gap > 0 {
                    jumps += 1;
                    longest_jump = longest_jump.max(gap);
                    for t in tracks.iter_mut().filter(|t| t.started) {
                        // The jump starts where the last course ended, so a float with it
                        // counts as between courses.
                        if t.start.is_none() {
                            t.start = Some((last_course, last_wale));
                        }
                        t.length += gap;
                    }
                }
            }
            _ => tracks = [Track::default(), Track::default()],
        }
        let mut longest = [0u32; 2];
        for &s in &ordered {
            let stitch = &map.stitches[s];
            for yarn in YARNS {
                let t = &mut tracks[yarn_index(yarn)];
                if stitch.yarn == yarn {
                    if t.started && t.length > 0 {
                        let (course, wale) = t.start.unwrap_or((stitch.course, stitch.wale));
                        let between = course != stitch.course;
                        let float = LongFloat {
                            yarn,
                            course,
                            wale,
                            end_course: t.last.0,
                            end_wale: t.last.1,
                            length: t.length,
                            between_courses: between,
                        };
                        if !between {
                            let slot = &mut longest[yarn_index(yarn)];
                            *slot = (*slot).max(t.length);
                        }
                        let stitches = if keep(t.length) {
                            std::mem::take(&mut t.stitches)
                        } else {
                            Vec::new()
                        };
                        found(Run { float, stitches });
                    }
                    t.started = true;
                    t.length = 0;
                    t.start = None;
                    t.stitches.clear();
                } else if t.started {
                    if t.start.is_none() {
                        t.start = Some((stitch.course, stitch.wale));
                    }
                    t.stitches.push((t.length, s));
                    t.length += 1;
                    t.last = (stitch.course, stitch.wale);
                }
            }
        }
        per_course.push(CourseFloats {
            course: run.course,
            firm: longest[0],
            soft: longest[1],
        });
        let last_wale = map.stitches[ordered[ordered.len() - 1]].wale;
        previous = Some((run.yarn_region, run.course, last_wale));
    }
    Walk {
        per_course,
        jumps,
        longest_jump,
    }
}

struct Walk {
    per_course: Vec<CourseFloats>,
    jumps: usize,
    longest_jump: u32,
}

/// Every float of the map, per course and yarn, and those over `max_float`.
pub fn analyse(map: &KnittingMap, max_float: u32) -> FloatReport {
    let mut over_limit = Vec::new();
    let mut between = [0u32; 2];
    let walk = walk(
        map,
        |run| {
            if run.float.between_courses {
                let slot = &mut between[yarn_index(run.float.yarn)];
                *slot = (*slot).max(run.float.length);
            }
            if run.float.length > max_float {
                over_limit.push(run.float);
            }
        },
        |_| false,
    );
    FloatReport {
        max_float,
        longest_in_course_firm: walk.per_course.iter().map(|c| c.firm).max().unwrap_or(0),
        longest_in_course_soft: walk.per_course.iter().map(|c| c.soft).max().unwrap_or(0),
        longest_between_courses_firm: between[0],
        longest_between_courses_soft: between[1],
        course_jumps: walk.jumps,
        longest_course_jump: walk.longest_jump,
        per_course: walk.per_course,
        over_limit,
    }
}

/// Breaks every float longer than `max_float` by tying the floating yarn in at the run's middle
/// (the stitch there is knitted with the floating yarn instead), repeating until every float is
/// within the limit or cannot be shortened (a carrier jump with no stitch to tie into). Returns
/// the number of stitches changed. `max_float` must be at least 1 (a tie-in makes the other yarn
/// float over one stitch).
pub fn break_long_floats(map: &mut KnittingMap, max_float: u32) -> usize {
    let max_float = max_float.max(1);
    let mut changed = vec![false; map.stitches.len()];
    let mut count = 0;
    // Each pass at least halves every long float it can shorten, so a few passes suffice; the
    // bound only guards against a map where nothing more can change.
    for _ in 0..64 {
        let mut ties: Vec<(usize, Yarn)> = Vec::new();
        walk(
            map,
            |run| {
                if run.float.length > max_float && !run.stitches.is_empty() {
                    let middle = run.float.length / 2;
                    // The stitch nearest the middle position (jump needles have no stitch).
                    let &(_, s) = run
                        .stitches
                        .iter()
                        .min_by_key(|(pos, _)| pos.abs_diff(middle))
                        .unwrap_or(&run.stitches[0]);
                    ties.push((s, run.float.yarn));
                }
            },
            |length| length > max_float,
        );
        let mut any = false;
        for (s, yarn) in ties {
            if map.stitches[s].yarn != yarn {
                map.stitches[s].yarn = yarn;
                any = true;
                if !changed[s] {
                    changed[s] = true;
                    count += 1;
                }
            }
        }
        if !any {
            break;
        }
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::knitmap::{CourseRun, Stitch, StitchKind, KNITTING_MAP_FORMAT};

    /// One course per string, knitted alternately right and left; `F`/`S` per wale, `.` for no
    /// stitch at the ends (short rows).
    fn map(rows: &[&str]) -> KnittingMap {
        let mut stitches = Vec::new();
        let mut course_order = Vec::new();
        for (c, row) in rows.iter().enumerate() {
            let mut first = None;
            let mut last = 0;
            for (w, ch) in row.chars().enumerate() {
                let yarn = match ch {
                    'F' => Yarn::Firm,
                    'S' => Yarn::Soft,
                    _ => continue,
                };
                first.get_or_insert(w as u32);
                last = w as u32;
                stitches.push(Stitch {
                    course: c as u32,
                    wale: w as u32,
                    kind: StitchKind::Quad,
                    vertices: vec![],
                    level: 0,
                    pattern: None,
                    pattern_coord: [0, 0],
                    yarn,
                });
            }
            course_order.push(CourseRun {
                course: c as u32,
                direction: if c % 2 == 0 {
                    Direction::Right
                } else {
                    Direction::Left
                },
                first_wale: first.unwrap_or(0),
                last_wale: last,
                yarn_region: 0,
            });
        }
        KnittingMap {
            format: KNITTING_MAP_FORMAT.into(),
            stitch_width_mm: 1.0,
            stitch_height_mm: 1.0,
            wales: rows.iter().map(|r| r.len() as u32).max().unwrap_or(0),
            courses: rows.len() as u32,
            stitches,
            course_order,
        }
    }

    #[test]
    fn in_course_floats_per_yarn() {
        let m = map(&["SFFFFSFS"]);
        let r = analyse(&m, 3);
        assert_eq!(r.per_course[0].soft, 4);
        assert_eq!(r.per_course[0].firm, 1);
        assert_eq!(r.over_limit.len(), 1);
        let f = r.over_limit[0];
        assert_eq!(
            (f.yarn, f.course, f.wale, f.end_wale, f.length),
            (Yarn::Soft, 0, 1, 4, 4)
        );
        assert!(!f.between_courses);
        assert!(analyse(&m, 4).ok());
    }

    #[test]
    fn floats_cross_turns_and_carrier_jumps() {
        // Course 0 goes right and ends with two firm stitches; course 1 goes left starting at
        // the same wale with three firm: the soft yarn floats 2 + 3 = 5 across the turn.
        let m = map(&["SSSFF", "SSFFF"]);
        let r = analyse(&m, 4);
        assert_eq!(r.longest_between_courses_soft, 5);
        assert_eq!(r.over_limit.len(), 1);
        assert!(r.over_limit[0].between_courses);
        assert_eq!((r.over_limit[0].course, r.over_limit[0].end_course), (0, 1));
        // A short row that starts away from where the last course ended: the carrier jumps
        // over wales 1..=3 (3 needles) and the soft yarn floats them too.
        let m = map(&["SF", "....SF"]);
        let r = analyse(&m, 10);
        assert_eq!(r.course_jumps, 1);
        assert_eq!(r.longest_course_jump, 3);
        assert_eq!(r.longest_in_course_soft, 0);
        assert_eq!(r.longest_between_courses_soft, 5);
    }

    #[test]
    fn breaking_ties_in_at_the_middle() {
        let mut m = map(&[&format!("S{}S", "F".repeat(20))]);
        assert_eq!(analyse(&m, 5).longest_in_course_soft, 20);
        let changed = break_long_floats(&mut m, 5);
        let r = analyse(&m, 5);
        assert!(r.ok(), "{:?}", r.over_limit);
        assert!((3..=6).contains(&changed), "{changed}");
        // The firm yarn now floats over the tie-ins, one stitch each.
        assert_eq!(r.longest_in_course_firm, 1);
        let mut fine = map(&["SFSF"]);
        assert_eq!(break_long_floats(&mut fine, 5), 0);
    }
}
