//! A knitting map as a knitout program for a V-bed (paper §5.2: two-yarn single-jersey
//! jacquard, one pass per yarn per course).
//!
//! Conventions of the programs written here (see `docs/machine-outputs.md`):
//! - wale `w` of the knitting map is front-bed needle `f(w+2)` (needles 0 and 1 stay free: the
//!   DAT stopping mark, kicks at the left edge); `;;Position: Center` asks the back-end to centre the work on the bed;
//! - the firm and soft yarns each have a carrier (`[machine.vbed]` of the profile), and each
//!   yarn its stitch number (`x-stitch-number` before its passes);
//! - the start, on the first course's needles: the waste carrier comes in on the hook, casts on
//!   with alternate tucks (leftward, then rightward) and knits `waste_start_courses` rows; each
//!   garment carrier of the first yarn region comes in on the hook and knits rows of the waste
//!   section until its hook is released; the draw thread knits one course (more when the
//!   section is too narrow for its hook to let go) and leaves; the garment's first course then
//!   knits on the draw-thread loops;
//! - a yarn-inserting hook is released once its yarn has knitted `hook_release_loops` loops;
//!   when the program needs the hook free sooner (another carrier comes in, a pass would reach
//!   the hook, the yarn leaves), it is released early, never before the yarn has knitted
//!   [`MIN_LOOPS_BEFORE_RELEASE`] loops: a map that would need that is refused;
//! - each course: one pass per carrier (carriers coming in go last, the one with more stitches
//!   first; otherwise the order that sweeps fewer parked carriers, firm first when equal) in
//!   the course's direction over that
//!   carrier's stitches only (the other carrier's needles are passed without an operation); a
//!   needle that never held a loop gets a tuck instead of a knit; a carrier on the wrong side
//!   of its first needle gets a kickback (a miss the other way, a pass of its own) first;
//! - short-row turns: a tuck on the held needle beyond the course's start (`tuck_at_turns`);
//!   new needles get alternate-needle tucks; `x-presser-mode on` while loops are held or new
//!   loops are made (off while a yarn is on the hook); a carrier parked where another carrier's
//!   pass acts is kicked out of the way first (the DAT's model: a carrier stops one needle
//!   beyond its last operation);
//! - a carrier entering after the start (a new yarn region) comes in with `inhook` (the
//!   yarn-inserting hook must start leftward: a rightward first pass is preceded by leftward
//!   tucks); it leaves with `outhook` at the end of its yarn region;
//! - the end: `outhook` of the garment carriers, rows of waste yarn (the profile's waste
//!   carrier) over every live needle, `outhook` of the waste carrier, then every needle is
//!   dropped: the waste holds the last course until it is bound off or linked by hand.

use super::validate::parked_slot;
use super::{KnitoutError, KnitoutProgram, Line, Needle, NeedleOpKind, YarnOp};
use crate::knitmap::{CourseRun, Direction, KnittingMap, Yarn};
use crate::machine::profile::{MachineProfile, VBedSettings, MIN_LOOPS_BEFORE_RELEASE};
use crate::machine::stream::{course_yarns, long_float};

// ---------------------------------------------------------------------------------------------

/// The knitout needle of wale 0: needle 0 stays free (the DAT's stopping mark left of a
/// course on needle 1) and needle 1 too, where a carrier parked at the left edge of the work
/// is kicked or kicked back to.
pub const FIRST_WALE_NEEDLE: i32 = 2;

/// The knitout needle of wale `w`.
pub fn wale_needle(wale: u32) -> i32 {
    // Wales fit the bed (checked), and beds have at most u16::MAX needles.
    wale as i32 + FIRST_WALE_NEEDLE
}

/// Writes the knitting map as a knitout program for the V-bed `profile` with carriers from
/// `vbed`.
pub fn from_map(
    map: &KnittingMap,
    profile: &MachineProfile,
    vbed: &VBedSettings,
) -> Result<KnitoutProgram, KnitoutError> {
    let mut yarns = course_yarns(map)?;
    let mut notes = absorb_unholdable_pieces(map, &mut yarns);
    // Free needles 0 and 1 on the left, one on the right.
    if map.wales + FIRST_WALE_NEEDLE as u32 + 1 > u32::from(profile.needle_count) {
        return Err(KnitoutError::MapTooWide {
            machine: profile.name.clone(),
            map_wales: map.wales,
            bed_needles: profile.needle_count,
        });
    }
    // A yarn that came in for a short run of its region and must let go of the hook before it
    // has knitted enough loops to hold (another yarn of the run needs the hook, or reaches
    // it) is knitted with the run's other yarn, and the program written again. Each round
    // takes one yarn out of one run, so this ends.
    loop {
        let (result, short) = write(map, profile, vbed, &yarns, &notes);
        match (result, short) {
            (Ok(program), _) => return Ok(program),
            (Err(e), Some((carrier, since))) => {
                let yarn = [Yarn::Firm, Yarn::Soft]
                    .into_iter()
                    .find(|&y| vbed.carrier(y) == carrier);
                match yarn.and_then(|y| absorb_run_yarn(map, &mut yarns, since, y)) {
                    Some(note) => notes.push(note),
                    None => return Err(e),
                }
            }
            (Err(e), None) => return Err(e),
        }
    }
}

/// One attempt at the program with the yarns `yarns` per course; on a yarn piece too short
/// for its hook to let go of, also the carrier and the map course where it came in.
fn write(
    map: &KnittingMap,
    profile: &MachineProfile,
    vbed: &VBedSettings,
    yarns: &[Vec<Yarn>],
    notes: &[String],
) -> (Result<KnitoutProgram, KnitoutError>, Option<(u8, u32)>) {
    let mut w = Writer {
        lines: Vec::new(),
        vbed,
        live: vec![false; map.wales as usize + FIRST_WALE_NEEDLE as usize + 1],
        active: Vec::new(),
        hooked: None,
        hook_knits: 0,
        hook_slot: None,
        stitch: None,
        presser: false,
        position: Default::default(),
        parked: Default::default(),
        course: None,
        hooked_since: None,
        short_piece: None,
        region: map.course_order[0].yarn_region,
        loop_region: vec![None; map.wales as usize + FIRST_WALE_NEEDLE as usize + 1],
        max_float: profile.max_float,
        max_needle: i32::from(profile.needle_count) - 1,
    };
    let result = w.program(map, profile, yarns, notes);
    let short = w.short_piece;
    (result.map(|()| KnitoutProgram { lines: w.lines }), short)
}

impl Writer<'_> {
    /// Writes the whole program into `self.lines`.
    fn program(
        &mut self,
        map: &KnittingMap,
        profile: &MachineProfile,
        yarns: &[Vec<Yarn>],
        notes: &[String],
    ) -> Result<(), KnitoutError> {
        let w = self;
        let vbed = w.vbed;
        w.headers();
        for note in notes {
            w.comment(note.clone());
        }
        let first = map.course_order[0];
        let section: Vec<i32> = (first.first_wale..=first.last_wale)
            .map(wale_needle)
            .collect();
        w.start(&section, &first_passes(map, yarns, vbed))?;
        let mut region = first.yarn_region;
        for run in &map.course_order {
            if run.yarn_region != region {
                w.comment(format!(
                    " yarn region {}: the yarns of region {region} leave",
                    run.yarn_region
                ));
                w.take_out_all()?;
                region = run.yarn_region;
                w.region = region;
            }
            let course_yarns = &yarns[run.course as usize];
            if let Some(f) = long_float(course_yarns, profile.max_float) {
                return Err(KnitoutError::FloatTooLong {
                    machine: profile.name.clone(),
                    course: run.course,
                    carrier: vbed.carrier(f.yarn),
                    yarn: f.yarn.name().to_string(),
                    from_needle: wale_needle(run.first_wale) + f.start as i32,
                    length: f.length,
                    max: profile.max_float,
                });
            }
            w.course = Some(run.course);
            w.comment(format!(
                " course {} ({} wales {}..={}, yarn region {})",
                run.course,
                run.direction.symbol(),
                run.first_wale,
                run.last_wale,
                run.yarn_region
            ));
            let (lo, hi) = (wale_needle(run.first_wale), wale_needle(run.last_wale));
            // A short-row turn: the needle beyond the course's start holds a loop of this yarn
            // region that the course does not knit. A tuck on it closes the hole the turn would
            // leave between the held loop and the course's first stitch.
            let beyond_start = match run.direction {
                Direction::Right => lo - 1,
                Direction::Left => hi + 1,
            };
            let turn_tuck = (vbed.tuck_at_turns
                && w.loop_region.get(beyond_start as usize).copied().flatten()
                    == Some(run.yarn_region))
            .then_some(beyond_start);
            // Loops held outside the course: the fabric presser holds the work down.
            let held = (0..w.live.len() as i32).any(|n| w.live[n as usize] && (n < lo || n > hi));
            // Each yarn's pass over the course (see `CoursePass`).
            let mut passes: Vec<CoursePass> = Vec::new();
            for yarn in pass_order(course_yarns, |y| w.active.contains(&vbed.carrier(y))) {
                let mut own: Vec<(i32, bool)> = (run.first_wale..=run.last_wale)
                    .zip(course_yarns)
                    .map(|(wale, &y)| (wale_needle(wale), y == yarn))
                    .collect();
                if run.direction == Direction::Left {
                    own.reverse();
                }
                let (Some(first), Some(last)) =
                    (own.iter().position(|o| o.1), own.iter().rposition(|o| o.1))
                else {
                    continue;
                };
                let tuck = if first == 0 { turn_tuck } else { None };
                passes.push(CoursePass {
                    carrier: vbed.carrier(yarn),
                    ops: own[first..=last].to_vec(),
                    turn_tuck: tuck,
                });
            }
            // With both carriers in, take the order whose passes sweep over fewer parked carriers
            // (each one is a kick); the order of the stitches of one needle does not change.
            if passes.len() == 2 && passes.iter().all(|p| w.active.contains(&p.carrier)) {
                let sweeps = |order: &[&CoursePass]| {
                    w.predicted_sweeps(
                        run.direction,
                        order
                            .iter()
                            .map(|p| (p.carrier, reach(&p.ops, p.turn_tuck))),
                    )
                };
                let (first, second) = (&passes[0], &passes[1]);
                if sweeps(&[second, first]) < sweeps(&[first, second]) {
                    passes.swap(0, 1);
                }
            }
            for p in passes {
                w.carrier_pass(p.carrier, run.direction, &p.ops, p.turn_tuck, held)?;
            }
        }
        w.comment(" end: carriers out, waste rows, needles dropped".to_string());
        w.take_out_all()?;
        let live: Vec<i32> = (0..w.live.len() as i32)
            .filter(|&n| w.live[n as usize])
            .collect();
        w.waste_rows(&live)?;
        for n in live {
            w.lines.push(Line::Needle {
                kind: NeedleOpKind::Drop,
                direction: None,
                needle: Needle::front(n),
                carriers: Vec::new(),
            });
        }
        Ok(())
    }
}

/// A yarn that knits fewer than [`MIN_LOOPS_BEFORE_RELEASE`] stitches between coming in and
/// leaving (one run of courses of a yarn region) cannot be let go of by the yarn-inserting
/// hook without pulling out: its stitches are knitted with the run's other yarn instead. The
/// knitting map should not have such pieces (its one-stroke regions absorb pieces under ten
/// stitches); this keeps the program knittable when it does. Returns one note per absorbed
/// piece, for the program's comments.
fn absorb_unholdable_pieces(map: &KnittingMap, yarns: &mut [Vec<Yarn>]) -> Vec<String> {
    let mut notes = Vec::new();
    for piece in runs(map) {
        for short in [Yarn::Soft, Yarn::Firm] {
            if count_in_run(piece, yarns, short) < MIN_LOOPS_BEFORE_RELEASE as usize {
                notes.extend(absorb(piece, yarns, short));
            }
        }
    }
    notes
}

/// The runs of courses of one yarn region in knitting order (a region that resumes after
/// another is a new run: its yarns come in again).
fn runs(map: &KnittingMap) -> impl Iterator<Item = &[CourseRun]> {
    map.course_order
        .chunk_by(|a, b| a.yarn_region == b.yarn_region)
}

/// Stitches of `yarn` in the courses of `run`.
fn count_in_run(run: &[CourseRun], yarns: &[Vec<Yarn>], yarn: Yarn) -> usize {
    run.iter()
        .map(|r| {
            yarns[r.course as usize]
                .iter()
                .filter(|&&y| y == yarn)
                .count()
        })
        .sum()
}

/// Knits the stitches of yarn `short` in `run` with the run's other yarn; the note for the
/// program's comments, or `None` when `short` has no stitches there or the other yarn none
/// (then there is nothing to join it to).
fn absorb(run: &[CourseRun], yarns: &mut [Vec<Yarn>], short: Yarn) -> Option<String> {
    let other = match short {
        Yarn::Firm => Yarn::Soft,
        Yarn::Soft => Yarn::Firm,
    };
    let n = count_in_run(run, yarns, short);
    if n == 0 || count_in_run(run, yarns, other) == 0 {
        return None;
    }
    for r in run {
        for y in &mut yarns[r.course as usize] {
            if *y == short {
                *y = other;
            }
        }
    }
    Some(format!(
        " knitd: yarn region {} from course {}: its {} yarn has {n} stitch(es), too few for the yarn-inserting hook to let go of; the {} yarn knits them",
        run[0].yarn_region,
        run[0].course,
        short.name(),
        other.name()
    ))
}

/// [`absorb`] for the run in which map course `course` is knitted.
fn absorb_run_yarn(
    map: &KnittingMap,
    yarns: &mut [Vec<Yarn>],
    course: u32,
    short: Yarn,
) -> Option<String> {
    let run = runs(map).find(|run| run.iter().any(|r| r.course == course))?;
    absorb(run, yarns, short)
}

/// The needles a pass acts on, in pass order, (first, last): its own stitches and the turn's
/// tuck before them.
fn reach(ops: &[(i32, bool)], turn_tuck: Option<i32>) -> (i32, i32) {
    let mut own = ops.iter().filter(|o| o.1).map(|o| o.0);
    let first = turn_tuck.or_else(|| own.clone().next()).unwrap_or(0);
    (first, own.next_back().unwrap_or(first))
}

/// One yarn's pass of a course: its carrier, the course's needles in pass order from its
/// first to its last own stitch (`true`: its own stitch), and the turn's tuck when it has the
/// course's first stitch.
struct CoursePass {
    carrier: u8,
    ops: Vec<(i32, bool)>,
    turn_tuck: Option<i32>,
}

/// The weight of a predicted kickback onto another parked carrier against a sweep of a pass
/// (which a kick removes) when a course's pass order is chosen.
const UNKICKABLE: usize = 1000;

/// The order of a course's passes: firm first, except that carriers coming in on the
/// yarn-inserting hook in this course go after the carriers already in, the one with more
/// stitches in the course first: each yarn on the hook then knits as many loops as it can
/// before the next carrier needs the hook (a short yarn region, whose first course has few
/// stitches of a yarn, would otherwise have to let go of a yarn after a single loop).
fn pass_order(course_yarns: &[Yarn], is_in: impl Fn(Yarn) -> bool) -> Vec<Yarn> {
    let mut order: Vec<Yarn> = [Yarn::Firm, Yarn::Soft]
        .into_iter()
        .filter(|&y| course_yarns.contains(&y))
        .collect();
    let stitches = |y: Yarn| course_yarns.iter().filter(|&&c| c == y).count();
    // Stable: equal keys keep firm first.
    order.sort_by_key(|&y| {
        if is_in(y) {
            (false, std::cmp::Reverse(0))
        } else {
            (true, std::cmp::Reverse(stitches(y)))
        }
    });
    order
}

/// The carriers of the first yarn region, firm first, each with the direction of its first
/// pass there: they come in during the waste section.
fn first_passes(
    map: &KnittingMap,
    yarns: &[Vec<Yarn>],
    vbed: &VBedSettings,
) -> Vec<(u8, Direction)> {
    let region = map.course_order[0].yarn_region;
    [Yarn::Firm, Yarn::Soft]
        .into_iter()
        .filter_map(|yarn| {
            map.course_order
                .iter()
                .take_while(|r| r.yarn_region == region)
                .find(|r| yarns[r.course as usize].contains(&yarn))
                .map(|r| (vbed.carrier(yarn), r.direction))
        })
        .collect()
}

impl VBedSettings {
    /// The carrier holding `yarn`.
    pub fn carrier(&self, yarn: Yarn) -> u8 {
        match yarn {
            Yarn::Firm => self.firm_carrier,
            Yarn::Soft => self.soft_carrier,
        }
    }
}

struct Writer<'a> {
    lines: Vec<Line>,
    vbed: &'a VBedSettings,
    /// Needles holding a loop, by knitout needle number.
    live: Vec<bool>,
    active: Vec<u8>,
    hooked: Option<u8>,
    /// Knit loops the hooked carrier has made.
    hook_knits: u32,
    /// The first needle the hook blocks (right of the hooked carrier's first loop).
    hook_slot: Option<i32>,
    /// The `x-stitch-number` in force.
    stitch: Option<u8>,
    /// The `x-presser-mode` in force (off until the first `x-presser-mode on`).
    presser: bool,
    /// Where each carrier is, in half-needles (2n+1 = just right of needle n).
    position: std::collections::BTreeMap<u8, i32>,
    /// The slot each carrier that has moved is parked at ([`parked_slot`]): what a pass of
    /// another carrier must not sweep over.
    parked: std::collections::BTreeMap<u8, i32>,
    /// The yarn region being written.
    region: u32,
    /// Per needle, the yarn region of the course that made its loop.
    loop_region: Vec<Option<u32>>,
    /// The profile's longest float.
    max_float: u32,
    /// The bed's last needle.
    max_needle: i32,
    /// The map course being written or, at the end, the last one (for errors); `None` at the
    /// start.
    course: Option<u32>,
    /// The map course in which the hooked carrier came in (`None`: at the start).
    hooked_since: Option<u32>,
    /// Set when the hook had to let go of a yarn too short to hold: its carrier and the map
    /// course in which it came in.
    short_piece: Option<(u8, u32)>,
}

impl Writer<'_> {
    fn comment(&mut self, c: String) {
        self.lines.push(Line::Comment(c));
    }

    fn headers(&mut self) {
        let v = self.vbed;
        let carriers: Vec<String> = v.carriers.iter().map(|c| c.to_string()).collect();
        for (k, val) in [
            ("Machine", v.machine_header.clone()),
            ("Gauge", v.gauge.to_string()),
            ("Carriers", carriers.join(" ")),
            (&format!("Yarn-{}", v.firm_carrier), v.firm_yarn.clone()),
            (&format!("Yarn-{}", v.soft_carrier), v.soft_yarn.clone()),
            (&format!("Yarn-{}", v.waste_carrier), v.waste_yarn.clone()),
            (&format!("Yarn-{}", v.draw_carrier), v.draw_yarn.clone()),
            ("Position", "Center".to_string()),
        ] {
            self.lines.push(Line::Header(k.to_string(), val));
        }
        self.comment(format!(
            " knitd: carrier {} firm yarn, carrier {} soft yarn, carrier {} waste yarn, carrier {} draw thread; wale w on needle f(w+2)",
            v.firm_carrier, v.soft_carrier, v.waste_carrier, v.draw_carrier
        ));
    }

    /// The stitch number of carrier `c`'s yarn.
    fn stitch_of(&self, c: u8) -> u8 {
        let v = self.vbed;
        if c == v.soft_carrier {
            v.soft_stitch
        } else if c == v.waste_carrier || c == v.draw_carrier {
            v.waste_stitch
        } else {
            v.firm_stitch
        }
    }

    fn op(&mut self, kind: NeedleOpKind, d: Direction, n: i32, c: u8) -> Result<(), KnitoutError> {
        if self.hook_slot.is_some_and(|slot| n >= slot) {
            // The hook would be in the way of this needle: it must let go first.
            self.free_hook("a pass reaches the yarn-inserting hook")?;
        }
        let stitch = self.stitch_of(c);
        // A miss forms no loop: the stitch number in force does not matter for it.
        if kind != NeedleOpKind::Miss && self.stitch != Some(stitch) {
            self.stitch = Some(stitch);
            self.lines
                .push(Line::Extension(format!("x-stitch-number {stitch}")));
        }
        self.lines.push(Line::Needle {
            kind,
            direction: Some(d),
            needle: Needle::front(n),
            carriers: vec![c],
        });
        if kind != NeedleOpKind::Miss {
            if let Some(slot) = self.live.get_mut(n as usize) {
                *slot = true;
                self.loop_region[n as usize] = Some(self.region);
            }
            if self.hooked == Some(c) {
                self.hook_slot.get_or_insert(n + 1);
                if kind == NeedleOpKind::Knit {
                    self.hook_knits += 1;
                }
            }
        }
        self.parked.insert(c, parked_slot(n, d));
        self.position.insert(
            c,
            match d {
                Direction::Right => 2 * n + 1,
                Direction::Left => 2 * n - 1,
            },
        );
        Ok(())
    }

    /// `inhook c`: the carrier comes in on the yarn-inserting hook (which another carrier
    /// still holding it must let go of first).
    fn inhook(&mut self, c: u8) -> Result<(), KnitoutError> {
        self.free_hook("another carrier comes in on the yarn-inserting hook")?;
        self.yarn(YarnOp::Inhook(c));
        self.active.push(c);
        self.hooked = Some(c);
        self.hooked_since = self.course;
        self.hook_knits = 0;
        self.hook_slot = None;
        Ok(())
    }

    /// Releases the hook, if a carrier holds it.
    fn release(&mut self) {
        if let Some(h) = self.hooked.take() {
            self.yarn(YarnOp::Releasehook(h));
        }
        self.hook_slot = None;
    }

    /// Releases the hook because the program needs it free now (`why`), before its yarn may
    /// have knitted `hook_release_loops` loops; a yarn with fewer than
    /// [`MIN_LOOPS_BEFORE_RELEASE`] would pull out, so the map is refused then.
    fn free_hook(&mut self, why: &str) -> Result<(), KnitoutError> {
        if let Some(carrier) = self.hooked {
            if self.hook_knits < MIN_LOOPS_BEFORE_RELEASE {
                self.short_piece = self.hooked_since.map(|course| (carrier, course));
                return Err(KnitoutError::YarnPieceTooShort {
                    carrier,
                    knits: self.hook_knits,
                    min: MIN_LOOPS_BEFORE_RELEASE,
                    why: why.to_string(),
                    at: self
                        .course
                        .map_or_else(|| "the start".to_string(), |c| format!("course {c}")),
                });
            }
        }
        self.release();
        Ok(())
    }

    /// Releases the hook once its carrier has knitted enough loops.
    fn release_when_held(&mut self) {
        let enough = self.vbed.hook_release_loops.max(MIN_LOOPS_BEFORE_RELEASE);
        if self.hooked.is_some() && self.hook_knits >= enough {
            self.release();
        }
    }

    fn yarn(&mut self, op: YarnOp) {
        self.lines.push(Line::Yarn(op));
    }

    /// Knit rows of carrier `c` over `needles` (ascending), back and forth, starting from the
    /// side the carrier is on (leftward for a carrier that has not moved yet: the hook starts
    /// leftward): at least `min_rows`, as many more as its hook needs to let go, and, when
    /// `end` is given, until a row has gone that way.
    fn rows(
        &mut self,
        c: u8,
        needles: &[i32],
        min_rows: u32,
        end: Option<Direction>,
    ) -> Result<(), KnitoutError> {
        let Some(&lo) = needles.first() else {
            return Ok(());
        };
        self.set_presser(false);
        let mut d = match self.position.get(&c) {
            Some(&p) if p < 2 * lo => Direction::Right,
            _ => Direction::Left,
        };
        let mut rows = 0;
        loop {
            let order: Vec<i32> = match d {
                Direction::Left => needles.iter().rev().copied().collect(),
                Direction::Right => needles.to_vec(),
            };
            self.align(c, d, order[0])?;
            for n in order {
                self.op(NeedleOpKind::Knit, d, n, c)?;
            }
            rows += 1;
            self.release_when_held();
            if rows >= min_rows && self.hooked != Some(c) && end.is_none_or(|e| e == d) {
                return Ok(());
            }
            d = d.reversed();
        }
    }

    /// The start on `section` (the first course's needles, ascending): the waste section, the
    /// garment carriers of the first yarn region (`garment`: carrier and direction of its
    /// first garment pass) brought in on its rows, and the draw thread. The garment's first
    /// course then knits on the draw-thread loops.
    fn start(&mut self, section: &[i32], garment: &[(u8, Direction)]) -> Result<(), KnitoutError> {
        let (Some(&lo), Some(&hi)) = (section.first(), section.last()) else {
            return Ok(());
        };
        let (waste, draw) = (self.vbed.waste_carrier, self.vbed.draw_carrier);
        self.comment(format!(
            " start on f{lo}..f{hi}: waste section (carrier {waste}: alternate tucks, {} rows), the garment carriers come in on it, draw thread (carrier {draw})",
            self.vbed.waste_start_courses
        ));
        self.inhook(waste)?;
        for &n in section.iter().rev().step_by(2) {
            self.op(NeedleOpKind::Tuck, Direction::Left, n, waste)?;
        }
        let between: Vec<i32> = section.iter().rev().skip(1).step_by(2).copied().collect();
        if let Some(&first) = between.last() {
            self.align(waste, Direction::Right, first)?;
        }
        for &n in between.iter().rev() {
            self.op(NeedleOpKind::Tuck, Direction::Right, n, waste)?;
        }
        // The first row leaves out the last needle: the carrier, stopped beyond the tucks at
        // that needle, cannot come round it (the hook holds the yarn just right of it); the
        // next row, rightward, knits it.
        if let Some((_, inner)) = section.split_last() {
            if let Some(&first) = inner.last() {
                self.align(waste, Direction::Left, first)?;
            }
            for &n in inner.iter().rev() {
                self.op(NeedleOpKind::Knit, Direction::Left, n, waste)?;
            }
            self.release_when_held();
        }
        let more_rows = self.vbed.waste_start_courses.saturating_sub(1);
        self.rows(waste, section, more_rows, None)?;
        self.take_out(waste)?;
        for &(c, first_pass) in garment {
            self.comment(format!(
                " carrier {c} comes in on the waste section, ready for its first pass ({})",
                first_pass.symbol()
            ));
            self.inhook(c)?;
            // Its last row goes against its first pass, so that it waits on that pass's side.
            self.rows(c, section, 1, Some(first_pass.reversed()))?;
        }
        self.comment(format!(" draw thread (carrier {draw})"));
        self.inhook(draw)?;
        self.rows(draw, section, 1, None)?;
        self.take_out(draw)?;
        self.comment(" the garment: its first course knits on the draw-thread loops".to_string());
        Ok(())
    }

    /// One carrier's pass over `ops` (needle, own stitch) in pass order, first and last own;
    /// `turn_tuck`: the held needle a short-row turn tucks on first; `held`: loops wait
    /// outside the course.
    fn carrier_pass(
        &mut self,
        c: u8,
        d: Direction,
        ops: &[(i32, bool)],
        turn_tuck: Option<i32>,
        held: bool,
    ) -> Result<(), KnitoutError> {
        // Kicks: a carrier parked where this pass acts is moved out of its way first.
        let reach = ops.iter().filter(|o| o.1).map(|o| o.0).chain(turn_tuck);
        if let (Some(a), Some(b)) = (reach.clone().min(), reach.max()) {
            for p in self.active.clone() {
                if let Some(&s) = self.parked.get(&p) {
                    if p != c && (a..=b).contains(&s) {
                        self.kick(p, s, a, b)?;
                    }
                }
            }
        }
        if !self.active.contains(&c) {
            self.inhook(c)?;
            if d == Direction::Right {
                // The hook must start leftward: tuck every other own needle leftward from the
                // last one; the pass then knits over the tucks.
                let own: Vec<i32> = ops.iter().filter(|o| o.1).map(|o| o.0).collect();
                for &n in own.iter().rev().step_by(2) {
                    self.op(NeedleOpKind::Tuck, Direction::Left, n, c)?;
                }
            }
        }
        let plan = self.pass_plan(d, ops, turn_tuck);
        let Some(&(start, _)) = plan.first() else {
            return Ok(());
        };
        self.align(c, d, start)?;
        // The presser holds the fabric down while loops are held or new loops are made, and
        // stays off while a yarn is on the inserting hook (the hook and the presser collide).
        let new_loops = plan.iter().any(|&(n, _)| !self.live[n as usize]);
        self.set_presser(self.hooked.is_none() && (held || new_loops));
        for (n, kind) in plan {
            self.op(kind, d, n, c)?;
        }
        self.release_when_held();
        Ok(())
    }

    /// What a pass does, needle by needle in pass order: the turn's tuck, a knit on every own
    /// needle holding a loop, and alternate-needle tucks on own needles that never held one
    /// (an increase, a region starting on empty needles): a new needle next on the bed to one
    /// this pass tucks new is left for the next course over it, unless leaving it would make
    /// a float longer than the profile allows.
    fn pass_plan(
        &self,
        d: Direction,
        ops: &[(i32, bool)],
        turn_tuck: Option<i32>,
    ) -> Vec<(i32, NeedleOpKind)> {
        let step = match d {
            Direction::Right => 1,
            Direction::Left => -1,
        };
        let own: Vec<i32> = ops.iter().filter(|o| o.1).map(|o| o.0).collect();
        let mut plan: Vec<(i32, NeedleOpKind)> = turn_tuck
            .map(|m| (m, NeedleOpKind::Tuck))
            .into_iter()
            .collect();
        for (i, &n) in own.iter().enumerate() {
            if self.live[n as usize] {
                plan.push((n, NeedleOpKind::Knit));
                continue;
            }
            let after_new_tuck = plan
                .last()
                .is_some_and(|&(p, _)| p == n - step && !self.live[p as usize]);
            let float_fits = match (plan.last(), own.get(i + 1)) {
                (Some(&(p, _)), Some(&q)) => (q - p).unsigned_abs() - 1 <= self.max_float,
                _ => true,
            };
            if after_new_tuck && float_fits {
                continue;
            }
            plan.push((n, NeedleOpKind::Tuck));
        }
        plan
    }

    /// Moves carrier `p`, parked at slot `s` inside `a..=b` where another carrier's pass is
    /// about to act, out of the way: a `miss` pass of its own to the nearer side, never onto
    /// needle 0, past the bed, at or right of the yarn-inserting hook, or onto another
    /// carrier's slot.
    fn kick(&mut self, p: u8, s: i32, a: i32, b: i32) -> Result<(), KnitoutError> {
        let taken: Vec<i32> = self
            .parked
            .iter()
            .filter(|(&q, _)| q != p)
            .map(|(_, &t)| t)
            .collect();
        let mut right = b.max(s + 1);
        while taken.contains(&right) {
            right += 1;
        }
        let right_ok = right <= self.max_needle && self.hook_slot.is_none_or(|h| right < h);
        let mut left = a.min(s - 1);
        while taken.contains(&left) {
            left -= 1;
        }
        let left_ok = left >= 1;
        let (n, d) = match (left_ok, right_ok) {
            (true, true) if s - left <= right - s => (left, Direction::Left),
            (_, true) => (right, Direction::Right),
            (true, false) => (left, Direction::Left),
            // Nowhere to go: the validator counts the sweep.
            (false, false) => return Ok(()),
        };
        self.comment(format!(" kick: carrier {p} moves out of the way to f{n}"));
        self.op(NeedleOpKind::Miss, d, n, p)
    }

    /// How many times passes of `passes` (carrier, first and last needle in pass order, all
    /// going `d`) would act over the slot of another parked carrier.
    fn predicted_sweeps(
        &self,
        d: Direction,
        passes: impl Iterator<Item = (u8, (i32, i32))>,
    ) -> usize {
        let mut parked = self.parked.clone();
        let mut sweeps = 0;
        for (c, (first, last)) in passes {
            // Its kickback first, if it is parked on the wrong side (see `align`).
            if let Some(&slot) = parked.get(&c) {
                let kickback = match d {
                    Direction::Right if slot >= first => Some(first.min(slot - 1)),
                    Direction::Left if slot <= first => Some(first.max(slot + 1)),
                    _ => None,
                };
                if let Some(at) = kickback {
                    // A kickback onto another carrier cannot be kicked away (it is at the edge
                    // of the work): far worse than a sweep a kick removes.
                    sweeps +=
                        UNKICKABLE * parked.iter().filter(|&(&p, &s)| p != c && s == at).count();
                    parked.insert(c, parked_slot(at, d.reversed()));
                }
            }
            let (a, b) = (first.min(last), first.max(last));
            sweeps += parked
                .iter()
                .filter(|&(&p, &s)| p != c && (a..=b).contains(&s))
                .count();
            parked.insert(c, parked_slot(last, d));
        }
        sweeps
    }

    /// Kickback: before a pass of carrier `c` going `d` from needle `start`, a carrier parked
    /// on the far side of `start` (or on it) comes round with a miss the other way, which
    /// leaves it parked beyond `start`.
    fn align(&mut self, c: u8, d: Direction, start: i32) -> Result<(), KnitoutError> {
        let Some(&slot) = self.parked.get(&c) else {
            return Ok(());
        };
        let (mut at, step) = match d {
            Direction::Right if slot >= start => (start.min(slot - 1), -1),
            Direction::Left if slot <= start => (start.max(slot + 1), 1),
            _ => return Ok(()),
        };
        // Not onto another parked carrier (that would sweep it): one needle further.
        let taken: Vec<i32> = self
            .parked
            .iter()
            .filter(|&(&q, _)| q != c)
            .map(|(_, &t)| t)
            .collect();
        while taken.contains(&at) && at + step >= 1 && at + step <= self.max_needle {
            at += step;
        }
        self.op(NeedleOpKind::Miss, d.reversed(), at, c)
    }

    /// `x-presser-mode on|off` when it changes.
    fn set_presser(&mut self, on: bool) {
        if self.presser != on {
            self.presser = on;
            self.lines.push(Line::Extension(format!(
                "x-presser-mode {}",
                if on { "on" } else { "off" }
            )));
        }
    }

    /// Rows of waste yarn over every live needle, so the last course stays secure once the
    /// needles are dropped: the waste carrier comes in on the hook leftward, is released after
    /// it has knitted enough loops and leaves with `outhook`.
    fn waste_rows(&mut self, live: &[i32]) -> Result<(), KnitoutError> {
        let rows = self.vbed.waste_rows;
        if rows == 0 || live.is_empty() {
            return Ok(());
        }
        let c = self.vbed.waste_carrier;
        self.inhook(c)?;
        self.rows(c, live, rows, None)?;
        self.take_out_all()
    }

    /// `outhook c`: the yarn-inserting hook takes the yarn out, so whichever carrier it holds
    /// (this one or another) is let go of first.
    fn take_out(&mut self, c: u8) -> Result<(), KnitoutError> {
        if self.hooked == Some(c) {
            self.free_hook("its yarn leaves")?;
        } else {
            self.free_hook(&format!("carrier {c} leaves, and outhook needs the hook"))?;
        }
        self.yarn(YarnOp::Outhook(c));
        self.active.retain(|&a| a != c);
        self.position.remove(&c);
        self.parked.remove(&c);
        Ok(())
    }

    fn take_out_all(&mut self) -> Result<(), KnitoutError> {
        for c in self.active.clone() {
            self.take_out(c)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::knitout::{steps, validate, CarriagePass, Step};
    use crate::machine::profile::MachineCatalog;
    use crate::machine::synthetic;

    fn svr() -> (MachineProfile, VBedSettings) {
        let cat = MachineCatalog::bundled();
        let e = cat.entry("shima-svr093").unwrap();
        (e.profile.clone(), e.vbed.clone().unwrap())
    }

    fn program(map: &KnittingMap) -> KnitoutProgram {
        let (p, v) = svr();
        from_map(map, &p, &v).unwrap()
    }

    #[test]
    fn text_round_trips_through_the_parser() {
        let prog = program(&synthetic::with_yarns(
            synthetic::short_row_wedge(12, 3),
            synthetic::birdseye,
        ));
        let text = prog.to_text();
        assert!(text.starts_with(
            ";!knitout-2\n;;Machine: SVR093\n;;Gauge: 14\n;;Carriers: 1 2 3 4 5 6 7 8 9 10\n"
        ));
        assert_eq!(KnitoutProgram::parse(&text).unwrap(), prog);
    }

    #[test]
    fn written_programs_validate() {
        for map in [
            synthetic::rectangle(10, 6, synthetic::birdseye),
            synthetic::rectangle(10, 5, synthetic::stripes3),
            synthetic::with_yarns(synthetic::short_row_wedge(14, 4), synthetic::birdseye),
            synthetic::two_regions(12, 3),
            synthetic::two_regions(12, 4),
            synthetic::rectangle(7, 3, |_, _| Yarn::Soft),
        ] {
            let prog = program(&map);
            let report = validate(&prog, 11).unwrap_or_else(|e| panic!("{e}\n{}", prog.to_text()));
            assert!(report.warnings.is_empty(), "{:?}", report.warnings);
            assert!(report.longest_float <= 11);
        }
    }

    /// The passes of a program after the start (after the draw thread leaves).
    fn garment_passes(prog: &KnitoutProgram) -> Vec<CarriagePass> {
        let draw = svr().1.draw_carrier;
        steps(prog)
            .unwrap()
            .into_iter()
            .skip_while(|s| *s != Step::Yarn(YarnOp::Outhook(draw)))
            .filter_map(|s| match s {
                Step::Pass(p) => Some(p),
                Step::Yarn(_) => None,
            })
            .collect()
    }

    /// The passes after the start that knit or tuck (not kicks or kickbacks).
    fn firm_and_soft_passes(prog: &KnitoutProgram) -> Vec<CarriagePass> {
        garment_passes(prog)
            .into_iter()
            .filter(|p| p.ops.iter().any(|o| o.0 != NeedleOpKind::Miss))
            .collect()
    }

    /// The firm carrier's passes after the start that knit or tuck (not kicks or kickbacks).
    fn firm_passes(prog: &KnitoutProgram) -> Vec<CarriagePass> {
        let firm = svr().1.firm_carrier;
        garment_passes(prog)
            .into_iter()
            .filter(|p| p.carriers == [firm] && p.ops.iter().any(|o| o.0 != NeedleOpKind::Miss))
            .collect()
    }

    /// The needles a pass tucks on.
    fn tucks(p: &CarriagePass) -> Vec<i32> {
        p.ops
            .iter()
            .filter(|o| o.0 == NeedleOpKind::Tuck)
            .map(|o| o.1.number)
            .collect()
    }

    #[test]
    fn short_row_turns_tuck_on_the_held_neighbour_with_the_presser_on() {
        // Wedge of 14 wales, depth 4: courses 1–7 each start next to a needle holding a loop
        // that they do not knit (wale w on needle w + 2); courses 0, 8 and 9 are full width.
        let prog = program(&synthetic::short_row_wedge(14, 4));
        let passes = firm_passes(&prog);
        assert_eq!(passes.len(), 10);
        let turn_tucks: Vec<Vec<i32>> = passes.iter().map(tucks).collect();
        assert_eq!(
            turn_tucks,
            [
                vec![],
                vec![15],
                vec![3],
                vec![13],
                vec![5],
                vec![13],
                vec![3],
                vec![15],
                vec![],
                vec![]
            ]
        );
        // Each turn's tuck opens its pass.
        for p in &passes[1..8] {
            assert_eq!(p.ops[0].0, NeedleOpKind::Tuck);
        }
        let presser: Vec<bool> = passes.iter().map(|p| p.presser).collect();
        let mut want = vec![true; 10];
        (want[0], want[8], want[9]) = (false, false, false);
        assert_eq!(presser, want);
        // Off by option.
        let (p, mut v) = svr();
        v.tuck_at_turns = false;
        let plain = from_map(&synthetic::short_row_wedge(14, 4), &p, &v).unwrap();
        assert!(firm_passes(&plain).iter().all(|p| tucks(p).is_empty()));
    }

    #[test]
    fn new_needles_get_alternate_tucks_with_the_presser_on() {
        // Course 1 widens the 4-wale start (needles 5..=8) to needles 2..=11.
        let runs = [
            (Direction::Right, 3, 6, 0),
            (Direction::Left, 0, 9, 0),
            (Direction::Right, 0, 9, 0),
        ];
        let prog = program(&synthetic::from_runs(10, &runs, |_, _| Yarn::Firm));
        let report = validate(&prog, 11).unwrap_or_else(|e| panic!("{e}\n{}", prog.to_text()));
        assert!(report.warnings.is_empty(), "{:?}", report.warnings);
        let passes = firm_passes(&prog);
        // Every other new needle in pass order; the ones left get theirs in the next course.
        assert_eq!(tucks(&passes[1]), vec![11, 9, 4, 2]);
        assert_eq!(tucks(&passes[2]), vec![3, 10]);
        assert!(passes[1].presser && passes[2].presser);
        assert!(!passes[0].presser);
    }

    #[test]
    fn parked_carriers_are_kicked_out_of_the_way() {
        let mut kicks = 0;
        for map in [
            synthetic::rectangle(12, 6, synthetic::birdseye),
            synthetic::rectangle(12, 5, synthetic::stripes3),
            synthetic::with_yarns(synthetic::short_row_wedge(16, 5), synthetic::birdseye),
            synthetic::two_regions(12, 4),
        ] {
            let prog = program(&map);
            let report = validate(&prog, 11).unwrap_or_else(|e| panic!("{e}\n{}", prog.to_text()));
            assert_eq!(
                (report.parked_sweeps, report.misaligned_passes),
                (0, 0),
                "{}",
                prog.to_text()
            );
            kicks += prog.to_text().matches("; kick: carrier").count();
        }
        // Choosing the order of each course's passes avoids most sweeps; kicks do the rest.
        assert!(kicks > 0);
    }

    #[test]
    fn each_course_is_one_pass_per_carrier_over_its_own_needles() {
        let map = synthetic::rectangle(8, 2, synthetic::birdseye);
        let prog = program(&map);
        // Course 0 (+): a pass of each carrier.
        let mut course0: Vec<_> = firm_and_soft_passes(&prog)[..2].to_vec();
        course0.sort_by_key(|p| p.carriers.clone());
        assert_eq!(course0[0].carriers, vec![3]);
        assert_eq!(course0[0].direction, Direction::Right);
        let knit_needles = |p: &CarriagePass| -> Vec<i32> {
            p.ops
                .iter()
                .filter(|o| o.0 == NeedleOpKind::Knit)
                .map(|o| o.1.number)
                .collect()
        };
        assert_eq!(knit_needles(&course0[0]), vec![2, 4, 6, 8]);
        assert_eq!(course0[1].carriers, vec![4]);
        assert_eq!(knit_needles(&course0[1]), vec![3, 5, 7, 9]);
        assert!(course0[1]
            .ops
            .iter()
            .all(|o| o.1.number >= 3 && o.1.number <= 9));
    }

    #[test]
    fn the_start_is_waste_then_the_garment_carriers_then_the_draw_thread() {
        let (_, v) = svr();
        let map = synthetic::rectangle(10, 3, synthetic::birdseye);
        let prog = program(&map);
        let yarn_ops: Vec<YarnOp> = prog
            .lines
            .iter()
            .filter_map(|l| match l {
                Line::Yarn(op) => Some(*op),
                _ => None,
            })
            .collect();
        let (w, d, f, s) = (
            v.waste_carrier,
            v.draw_carrier,
            v.firm_carrier,
            v.soft_carrier,
        );
        assert_eq!(
            yarn_ops[..10],
            [
                YarnOp::Inhook(w),
                YarnOp::Releasehook(w),
                YarnOp::Outhook(w),
                YarnOp::Inhook(f),
                YarnOp::Releasehook(f),
                YarnOp::Inhook(s),
                YarnOp::Releasehook(s),
                YarnOp::Inhook(d),
                YarnOp::Releasehook(d),
                YarnOp::Outhook(d),
            ]
        );
        // The waste carrier casts on with two tuck passes, then knits its rows.
        let passes: Vec<CarriagePass> = steps(&prog)
            .unwrap()
            .into_iter()
            .filter_map(|s| match s {
                Step::Pass(p) => Some(p),
                Step::Yarn(_) => None,
            })
            .collect();
        // (Kickbacks, passes of misses only, left out.)
        let waste: Vec<&CarriagePass> = passes
            .iter()
            .take_while(|p| p.carriers == [w])
            .filter(|p| p.ops.iter().any(|o| o.0 != NeedleOpKind::Miss))
            .collect();
        assert!(waste[..2]
            .iter()
            .all(|p| p.ops.iter().all(|o| o.0 == NeedleOpKind::Tuck)));
        let rows = waste[2..]
            .iter()
            .filter(|p| p.ops.iter().any(|o| o.0 == NeedleOpKind::Knit))
            .count();
        assert_eq!(rows as u32, v.waste_start_courses);
        // The garment's first course knits every needle of the section: the draw-thread loops.
        let first = &garment_passes(&prog)[0];
        assert!(first.ops.iter().all(|o| o.0 == NeedleOpKind::Knit));
        // Every hook held its yarn for the profile's loops.
        let report = validate(&prog, 11).unwrap();
        assert!(report.fewest_loops_at_release >= Some(v.hook_release_loops));
    }

    #[test]
    fn a_narrow_start_knits_rows_until_each_hook_can_let_go() {
        let (_, v) = svr();
        // One soft stitch in the whole garment: its yarn still knits its loops in the waste
        // section before its hook lets go.
        let map = synthetic::rectangle(2, 1, |_, w| if w == 0 { Yarn::Soft } else { Yarn::Firm });
        let prog = program(&map);
        let report = validate(&prog, 11).unwrap_or_else(|e| panic!("{e}\n{}", prog.to_text()));
        assert!(report.fewest_loops_at_release >= Some(v.hook_release_loops));
    }

    #[test]
    fn validator_catches_hook_and_carrier_mistakes() {
        let base = ";!knitout-2\n;;Carriers: 1 2 3\n";
        let cases = [
            (
                "inhook 1\ntuck + f1 1\nreleasehook 1\nouthook 1\n",
                "leftward",
            ),
            (
                "inhook 1\ntuck - f2 1\nreleasehook 1\nouthook 1\n",
                "before carrier 1 has knitted",
            ),
            (
                "inhook 1\nknit - f2 1\nreleasehook 1\nouthook 1\n",
                "after 1 knit loop",
            ),
            ("knit - f1 2\n", "not in"),
            ("in 1\nknit - f1 1\nouthook 1\nouthook 1\n", "not in"),
            (
                "inhook 1\nknit - f2 1\nknit + f3 1\nreleasehook 1\nouthook 1\n",
                "hook",
            ),
            (
                "in 2\nknit - f1 2\ninhook 1\nknit - f2 1\nknit - f1 1\nouthook 2\n",
                "outhook needs the hook",
            ),
            ("in 4\n", "Carriers"),
            ("in 1\nknit + f1 1\n", "still in"),
            (
                "in 1\nknit + f1 1\nknit + f30 1\nouthook 1\n",
                "floats over 28",
            ),
        ];
        for (body, want) in cases {
            let prog = KnitoutProgram::parse(&format!("{base}{body}")).unwrap();
            let err = validate(&prog, 11).unwrap_err().to_string();
            assert!(err.contains(want), "{body}: {err}");
        }
    }

    #[test]
    fn parser_reports_line_numbers() {
        let err = KnitoutProgram::parse(";!knitout-2\n;;Carriers: 1\nknit + q3 1\n").unwrap_err();
        assert!(matches!(err, KnitoutError::Parse { line: 3, .. }), "{err}");
        let err = KnitoutProgram::parse("knit + f1 1\n").unwrap_err();
        assert!(matches!(err, KnitoutError::Parse { line: 1, .. }));
        let err = KnitoutProgram::parse(";!knitout-2\nknit + f1 1\n;;Carriers: 1\n").unwrap_err();
        assert!(err.to_string().contains("header line after"));
    }

    #[test]
    fn a_map_starting_leftward_validates_and_round_trips_through_dat() {
        let runs = [
            (Direction::Left, 0, 9, 0),
            (Direction::Right, 1, 9, 0),
            (Direction::Left, 0, 9, 0),
        ];
        let map = synthetic::from_runs(10, &runs, synthetic::birdseye);
        let prog = program(&map);
        validate(&prog, 11).unwrap_or_else(|e| panic!("{e}\n{}", prog.to_text()));
        let img = crate::machine::shima::DatImage::from_bytes(
            &crate::machine::shima::write_dat(&prog).unwrap(),
        )
        .unwrap();
        let courses = crate::machine::shima::decode_courses(&img).unwrap();
        assert_eq!(
            crate::machine::shima::program_steps(&courses).unwrap(),
            steps(&prog).unwrap()
        );
    }

    #[test]
    fn a_yarn_piece_too_short_for_the_hook_is_knitted_with_the_other_yarn() {
        // Region 1 is a single-wale spire of two courses, one soft and one firm stitch (as a
        // plane-source map can have): each yarn alone would leave the hook after one loop.
        let runs = [
            (Direction::Right, 0, 5, 0),
            (Direction::Left, 0, 5, 0),
            (Direction::Right, 7, 7, 1),
            (Direction::Left, 7, 7, 1),
        ];
        let map = synthetic::from_runs(
            8,
            &runs,
            |c, _| {
                if c == 2 {
                    Yarn::Soft
                } else {
                    Yarn::Firm
                }
            },
        );
        let (p, v) = svr();
        let prog = from_map(&map, &p, &v).unwrap();
        let report = validate(&prog, 11).unwrap_or_else(|e| panic!("{e}\n{}", prog.to_text()));
        assert!(report.fewest_loops_at_release >= Some(MIN_LOOPS_BEFORE_RELEASE));
        let text = prog.to_text();
        assert!(
            text.contains("yarn region 1 from course 2: its soft yarn has 1 stitch(es)"),
            "{text}"
        );
        // Both stitches of the spire are knitted by the firm carrier.
        let spire: Vec<u8> = garment_passes(&prog)
            .iter()
            .filter(|p| p.ops.iter().any(|o| o.1.number == 9))
            .flat_map(|p| p.carriers.clone())
            .filter(|&c| c != v.waste_carrier)
            .collect();
        assert!(
            !spire.is_empty() && spire.iter().all(|&c| c == v.firm_carrier),
            "{spire:?}"
        );
        // A piece of a single stitch in all cannot be held: refused, naming the carrier.
        let lone = synthetic::from_runs(
            8,
            &[(Direction::Right, 0, 5, 0), (Direction::Left, 2, 2, 1)],
            |_, _| Yarn::Firm,
        );
        let err = from_map(&lone, &p, &v).unwrap_err();
        assert!(
            matches!(
                err,
                KnitoutError::YarnPieceTooShort {
                    carrier: 3,
                    knits: 1,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn long_float_is_refused() {
        let map = synthetic::rectangle(20, 1, |_, w| {
            if w == 0 || w == 19 {
                Yarn::Soft
            } else {
                Yarn::Firm
            }
        });
        let (p, v) = svr();
        let err = from_map(&map, &p, &v).unwrap_err();
        assert!(
            matches!(
                err,
                KnitoutError::FloatTooLong {
                    length: 18,
                    carrier: 4,
                    ..
                }
            ),
            "{err}"
        );
    }
}
