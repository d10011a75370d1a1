//! knitout output for V-bed machines: a program model, the writer from a knitting map, a
//! parser, a validator of our own, and the grouping of operations into carriage passes that
//! the Shima DAT writer and the DAT decoder share.
//!
//! Conventions of the programs written here (see `docs/machine-outputs.md`):
//! - wale `w` of the knitting map is front-bed needle `f(w+1)` (needle 0 stays free for the DAT
//!   stopping mark); `;;Position: Center` asks the back-end to centre the work on the bed;
//! - the firm and soft yarns each have a carrier (`[machine.vbed]` of the profile);
//! - cast-on: alternate tucks leftward then rightward, a leftward knit row, the hook released
//!   after that knit row (never after a pass with no knits); a rightward row too when the
//!   first course goes leftward; if the first course has soft stitches, the soft carrier comes
//!   in on the hook with leftward tucks and is released after its first course pass;
//! - each course: one pass per carrier (firm first) in the course's direction over that
//!   carrier's stitches only, missing the other carrier's needles in between; a needle that
//!   never held a loop gets a tuck instead of a knit; a carrier on the wrong side of its first
//!   needle gets a kickback (a miss the other way) first;
//! - a carrier enters with `inhook` when its first pass goes leftward (the yarn-inserting hook
//!   must start leftward) and with `in` (gripper) otherwise; it leaves with `outhook` at the end
//!   of its yarn region;
//! - the end: `outhook` of the garment carriers, rows of waste yarn (the profile's waste
//!   carrier) over every live needle, `outhook` of the waste carrier, then every needle is
//!   dropped: the waste holds the last course until it is bound off or linked by hand.

use std::fmt::Write as _;

use crate::knitmap::{Direction, KnittingMap, Yarn};
use crate::machine::profile::{MachineProfile, VBedSettings};
use crate::machine::stream::{course_yarns, long_float, StreamError};

/// First line of every knitout file.
pub const KNITOUT_MAGIC: &str = ";!knitout-2";

/// A needle bed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Bed {
    Front,
    Back,
    FrontSliders,
    BackSliders,
}

impl Bed {
    fn prefix(self) -> &'static str {
        match self {
            Bed::Front => "f",
            Bed::Back => "b",
            Bed::FrontSliders => "fs",
            Bed::BackSliders => "bs",
        }
    }
}

/// A needle: bed and number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Needle {
    pub bed: Bed,
    pub number: i32,
}

impl Needle {
    pub fn front(number: i32) -> Needle {
        Needle {
            bed: Bed::Front,
            number,
        }
    }
}

impl std::fmt::Display for Needle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}{}", self.bed.prefix(), self.number)
    }
}

/// Yarn (carrier) operations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum YarnOp {
    In(u8),
    Inhook(u8),
    Releasehook(u8),
    Out(u8),
    Outhook(u8),
}

impl YarnOp {
    pub fn carrier(self) -> u8 {
        match self {
            YarnOp::In(c)
            | YarnOp::Inhook(c)
            | YarnOp::Releasehook(c)
            | YarnOp::Out(c)
            | YarnOp::Outhook(c) => c,
        }
    }

    fn keyword(self) -> &'static str {
        match self {
            YarnOp::In(_) => "in",
            YarnOp::Inhook(_) => "inhook",
            YarnOp::Releasehook(_) => "releasehook",
            YarnOp::Out(_) => "out",
            YarnOp::Outhook(_) => "outhook",
        }
    }
}

/// What a needle operation does to its needle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NeedleOpKind {
    Knit,
    Tuck,
    Miss,
    Drop,
}

/// One line of a knitout program.
#[derive(Debug, Clone, PartialEq)]
pub enum Line {
    /// `;;Name: value`.
    Header(String, String),
    Comment(String),
    Yarn(YarnOp),
    /// knit / tuck / miss with a direction and carriers; drop with neither.
    Needle {
        kind: NeedleOpKind,
        direction: Option<Direction>,
        needle: Needle,
        carriers: Vec<u8>,
    },
    Xfer(Needle, Needle),
    Rack(f64),
    Pause,
    /// An extension (`x-…`) line, kept as written.
    Extension(String),
}

/// A knitout program.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct KnitoutProgram {
    pub lines: Vec<Line>,
}

/// Errors of writing, parsing, checking and grouping knitout.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum KnitoutError {
    #[error(transparent)]
    #[diagnostic(transparent)]
    Map(#[from] StreamError),

    #[error("the knitting map is {map_wales} wales wide but `{machine}` has {bed_needles} needles (knitout needles 1..={map_wales} plus a free needle each side)")]
    #[diagnostic(help("choose a machine with a wider bed, or scale the design down"))]
    MapTooWide {
        machine: String,
        map_wales: u32,
        bed_needles: u16,
    },

    #[error("machine `{machine}` has no [machine.vbed] settings")]
    #[diagnostic(help(
        "knitout and DAT need carriers: add a [machine.vbed] table to its entry in machines.toml"
    ))]
    NoVBedSettings { machine: String },

    #[error("course {course}: carrier {carrier} ({yarn}) floats over {length} needles from needle {from_needle}, more than the {machine} limit of {max}")]
    #[diagnostic(help("retile that region with an SJJ pattern whose floats are shorter"))]
    FloatTooLong {
        machine: String,
        course: u32,
        carrier: u8,
        yarn: String,
        from_needle: i32,
        length: u32,
        max: u32,
    },

    #[error("knitout line {line}: {message}")]
    #[diagnostic(help("see the knitout specification (textiles-lab.github.io/knitout) for the syntax of each operation"))]
    Parse { line: usize, message: String },

    #[error("knitout line {line}: {message}")]
    #[diagnostic(help("the program would fail or knit badly on the machine; docs/machine-outputs.md lists the rules checked"))]
    Invalid { line: usize, message: String },

    #[error("knitout line {line}: `{op}` has no DAT encoding in knitd")]
    #[diagnostic(help(
        "knitd's DAT writer handles knit, tuck, miss, drop and yarn operations on an unracked bed"
    ))]
    Unsupported { line: usize, op: String },
}

impl KnitoutProgram {
    /// The program as knitout text, one line per `\n`.
    pub fn to_text(&self) -> String {
        let mut out = String::from(KNITOUT_MAGIC);
        out.push('\n');
        for line in &self.lines {
            // Writing into a String cannot fail.
            let _ = match line {
                Line::Header(k, v) => writeln!(out, ";;{k}: {v}"),
                Line::Comment(c) => writeln!(out, ";{c}"),
                Line::Yarn(op) => writeln!(out, "{} {}", op.keyword(), op.carrier()),
                Line::Needle {
                    kind,
                    direction,
                    needle,
                    carriers,
                } => {
                    let name = match kind {
                        NeedleOpKind::Knit => "knit",
                        NeedleOpKind::Tuck => "tuck",
                        NeedleOpKind::Miss => "miss",
                        NeedleOpKind::Drop => "drop",
                    };
                    let mut s = name.to_string();
                    if let Some(d) = direction {
                        s.push(' ');
                        s.push_str(d.symbol());
                    }
                    write!(s, " {needle}").ok();
                    for c in carriers {
                        write!(s, " {c}").ok();
                    }
                    writeln!(out, "{s}")
                }
                Line::Xfer(a, b) => writeln!(out, "xfer {a} {b}"),
                Line::Rack(r) => writeln!(out, "rack {r}"),
                Line::Pause => writeln!(out, "pause"),
                Line::Extension(x) => writeln!(out, "{x}"),
            };
        }
        out
    }

    /// Parses knitout text (version 2; headers must come before the first operation).
    pub fn parse(text: &str) -> Result<KnitoutProgram, KnitoutError> {
        let mut lines = Vec::new();
        let mut in_header = true;
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let err = |message: String| KnitoutError::Parse { line, message };
            if i == 0 {
                if raw.trim_end() != KNITOUT_MAGIC {
                    return Err(err(format!("the first line must be `{KNITOUT_MAGIC}`")));
                }
                continue;
            }
            if let Some(h) = raw.strip_prefix(";;") {
                if !in_header {
                    return Err(err("header line after the first operation".to_string()));
                }
                let (k, v) = h
                    .split_once(':')
                    .ok_or_else(|| err("a header is `;;Name: value`".to_string()))?;
                lines.push(Line::Header(k.trim().to_string(), v.trim().to_string()));
                continue;
            }
            let (code, comment) = match raw.split_once(';') {
                Some((c, k)) => (c, Some(k)),
                None => (raw, None),
            };
            let tokens: Vec<&str> = code.split_whitespace().collect();
            if tokens.is_empty() {
                if let Some(c) = comment {
                    lines.push(Line::Comment(c.to_string()));
                }
                continue;
            }
            in_header = false;
            lines.push(parse_op(&tokens).map_err(err)?);
        }
        if text.lines().next().is_none() {
            return Err(KnitoutError::Parse {
                line: 1,
                message: format!("empty file: the first line must be `{KNITOUT_MAGIC}`"),
            });
        }
        Ok(KnitoutProgram { lines })
    }

    /// Value of header `name`, if present.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.lines.iter().find_map(|l| match l {
            Line::Header(k, v) if k == name => Some(v.as_str()),
            _ => None,
        })
    }
}

fn parse_op(tokens: &[&str]) -> Result<Line, String> {
    let op = tokens[0];
    let args = &tokens[1..];
    let carrier = |s: &str| {
        s.parse::<u8>()
            .map_err(|_| format!("`{s}` is not a carrier number"))
    };
    let count = |n: usize| {
        if args.len() == n {
            Ok(())
        } else {
            Err(format!(
                "`{op}` takes {n} argument(s), found {}",
                args.len()
            ))
        }
    };
    if op.starts_with("x-") {
        return Ok(Line::Extension(tokens.join(" ")));
    }
    let yarn = |f: fn(u8) -> YarnOp| -> Result<Line, String> {
        count(1)?;
        Ok(Line::Yarn(f(carrier(args[0])?)))
    };
    match op {
        "in" => yarn(YarnOp::In),
        "inhook" => yarn(YarnOp::Inhook),
        "releasehook" => yarn(YarnOp::Releasehook),
        "out" => yarn(YarnOp::Out),
        "outhook" => yarn(YarnOp::Outhook),
        "knit" | "tuck" | "miss" => {
            if args.len() < 3 {
                return Err(format!("`{op}` takes a direction, a needle and carriers"));
            }
            let kind = match op {
                "knit" => NeedleOpKind::Knit,
                "tuck" => NeedleOpKind::Tuck,
                _ => NeedleOpKind::Miss,
            };
            Ok(Line::Needle {
                kind,
                direction: Some(parse_direction(args[0])?),
                needle: parse_needle(args[1])?,
                carriers: args[2..]
                    .iter()
                    .map(|c| carrier(c))
                    .collect::<Result<_, _>>()?,
            })
        }
        "drop" => {
            count(1)?;
            Ok(Line::Needle {
                kind: NeedleOpKind::Drop,
                direction: None,
                needle: parse_needle(args[0])?,
                carriers: Vec::new(),
            })
        }
        "xfer" => {
            count(2)?;
            Ok(Line::Xfer(parse_needle(args[0])?, parse_needle(args[1])?))
        }
        "rack" => {
            count(1)?;
            let r: f64 = args[0]
                .parse()
                .map_err(|_| format!("`{}` is not a racking value", args[0]))?;
            if !r.is_finite() {
                return Err("racking must be a finite number".to_string());
            }
            Ok(Line::Rack(r))
        }
        "pause" => {
            count(0)?;
            Ok(Line::Pause)
        }
        "amiss" | "split" | "stitch" => Ok(Line::Extension(tokens.join(" "))),
        _ => Err(format!("unknown operation `{op}`")),
    }
}

fn parse_direction(s: &str) -> Result<Direction, String> {
    match s {
        "+" => Ok(Direction::Right),
        "-" => Ok(Direction::Left),
        _ => Err(format!("`{s}` is not a direction (+ or -)")),
    }
}

fn parse_needle(s: &str) -> Result<Needle, String> {
    let (bed, rest) = if let Some(r) = s.strip_prefix("fs") {
        (Bed::FrontSliders, r)
    } else if let Some(r) = s.strip_prefix("bs") {
        (Bed::BackSliders, r)
    } else if let Some(r) = s.strip_prefix('f') {
        (Bed::Front, r)
    } else if let Some(r) = s.strip_prefix('b') {
        (Bed::Back, r)
    } else {
        return Err(format!(
            "`{s}` is not a needle (f, b, fs or bs and a number)"
        ));
    };
    let number = rest
        .parse()
        .map_err(|_| format!("`{s}` is not a needle (f, b, fs or bs and a number)"))?;
    Ok(Needle { bed, number })
}

// ---------------------------------------------------------------------------------------------
// Carriage passes

/// One carriage pass: needle operations in pass order, all in one direction with one set of
/// carriers (empty for drops).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CarriagePass {
    pub direction: Direction,
    pub carriers: Vec<u8>,
    pub ops: Vec<(NeedleOpKind, Needle)>,
}

/// A program as the machine runs it: carriage passes and the yarn operations between them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Step {
    Pass(CarriagePass),
    Yarn(YarnOp),
}

/// Groups a program's operations into carriage passes: consecutive needle operations share a
/// pass while direction and carriers stay the same, drops stay with drops, and each needle
/// comes strictly after the previous one in the pass direction. Yarn operations end a pass.
pub fn steps(program: &KnitoutProgram) -> Result<Vec<Step>, KnitoutError> {
    let mut out: Vec<Step> = Vec::new();
    let mut current: Option<CarriagePass> = None;
    for (i, line) in program.lines.iter().enumerate() {
        let lineno = i + 2;
        match line {
            Line::Header(..) | Line::Comment(_) => {}
            Line::Yarn(op) => {
                if let Some(p) = current.take() {
                    out.push(Step::Pass(p));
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
                let continues = current.as_ref().is_some_and(|p| {
                    let (last_kind, last) = p.ops[p.ops.len() - 1];
                    let moving = match d {
                        Direction::Right => needle.number > last.number,
                        Direction::Left => needle.number < last.number,
                    };
                    p.direction == d
                        && &p.carriers == carriers
                        && (last_kind == NeedleOpKind::Drop) == (*kind == NeedleOpKind::Drop)
                        && moving
                });
                if !continues {
                    if let Some(p) = current.take() {
                        out.push(Step::Pass(p));
                    }
                    current = Some(CarriagePass {
                        direction: d,
                        carriers: carriers.clone(),
                        ops: Vec::new(),
                    });
                }
                if let Some(p) = current.as_mut() {
                    p.ops.push((*kind, *needle));
                }
            }
            Line::Rack(r) if *r == 0.0 => {}
            Line::Xfer(..) | Line::Rack(_) | Line::Pause | Line::Extension(_) => {
                return Err(KnitoutError::Unsupported {
                    line: lineno,
                    op: program_line_name(line),
                })
            }
        }
    }
    if let Some(p) = current.take() {
        out.push(Step::Pass(p));
    }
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

// ---------------------------------------------------------------------------------------------
// Validation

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
}

/// Checks a program the way a V-bed needs it: declared carriers, carriers brought in before
/// use and not used after they leave, one yarn-inserting hook whose carrier starts leftward
/// and which no carrier passes while it is engaged, `releasehook` only after the hooked
/// carrier has knitted, no repeated outhooks, every carrier out at the end, and floats within
/// `max_float`.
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
    // The hooked carrier, whether it has made its first loop (and so the hook's slot), and
    // whether it has knitted since.
    let mut hook: Option<(u8, Option<i32>, bool)> = None;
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
                            hook = Some((c, None, false));
                        }
                        active.push(c);
                        last_loop.remove(&c);
                    }
                    YarnOp::Releasehook(_) => match hook {
                        Some((h, _, knitted)) if h == c => {
                            if !knitted {
                                return Err(invalid(format!(
                                    "releasehook {c} before carrier {c} has knitted: the hook and the needles interfere"
                                )));
                            }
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
                        if hook.is_some_and(|(h, ..)| h == c) {
                            return Err(invalid(format!(
                                "carrier {c} leaves while still on the hook"
                            )));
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
                if let Some((h, slot, knitted)) = hook.as_mut() {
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
                            *knitted = true;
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
    report.passes = steps(program)?
        .iter()
        .filter(|s| matches!(s, Step::Pass(_)))
        .count();
    Ok(report)
}

// ---------------------------------------------------------------------------------------------
// Writing from a knitting map

/// The knitout needle of wale `w`.
pub fn wale_needle(wale: u32) -> i32 {
    // Wales fit the bed (checked), and beds have at most u16::MAX needles.
    wale as i32 + 1
}

/// Writes the knitting map as a knitout program for the V-bed `profile` with carriers from
/// `vbed`.
pub fn from_map(
    map: &KnittingMap,
    profile: &MachineProfile,
    vbed: &VBedSettings,
) -> Result<KnitoutProgram, KnitoutError> {
    let yarns = course_yarns(map)?;
    if map.wales + 2 > u32::from(profile.needle_count) {
        return Err(KnitoutError::MapTooWide {
            machine: profile.name.clone(),
            map_wales: map.wales,
            bed_needles: profile.needle_count,
        });
    }
    let mut w = Writer {
        lines: Vec::new(),
        vbed,
        live: vec![false; map.wales as usize + 2],
        active: Vec::new(),
        hooked: None,
        position: Default::default(),
    };
    w.headers();
    let first = &yarns[map.course_order[0].course as usize];
    w.cast_on(map, first.contains(&Yarn::Soft));
    let mut region = map.course_order[0].yarn_region;
    for run in &map.course_order {
        if run.yarn_region != region {
            w.comment(format!(
                " yarn region {}: the yarns of region {region} leave",
                run.yarn_region
            ));
            w.take_out_all();
            region = run.yarn_region;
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
        w.comment(format!(
            " course {} ({} wales {}..={}, yarn region {})",
            run.course,
            run.direction.symbol(),
            run.first_wale,
            run.last_wale,
            run.yarn_region
        ));
        for yarn in [Yarn::Firm, Yarn::Soft] {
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
            w.carrier_pass(vbed.carrier(yarn), run.direction, &own[first..=last]);
        }
        for wale in run.first_wale..=run.last_wale {
            w.live[wale_needle(wale) as usize] = true;
        }
    }
    w.comment(" end: carriers out, waste rows, needles dropped".to_string());
    w.take_out_all();
    let live: Vec<i32> = (0..w.live.len() as i32)
        .filter(|&n| w.live[n as usize])
        .collect();
    w.waste_rows(&live);
    for n in live {
        w.lines.push(Line::Needle {
            kind: NeedleOpKind::Drop,
            direction: None,
            needle: Needle::front(n),
            carriers: Vec::new(),
        });
    }
    Ok(KnitoutProgram { lines: w.lines })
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
    /// Where each carrier is, in half-needles (2n+1 = just right of needle n).
    position: std::collections::BTreeMap<u8, i32>,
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
            ("Position", "Center".to_string()),
        ] {
            self.lines.push(Line::Header(k.to_string(), val));
        }
        self.comment(format!(
            " knitd: carrier {} firm yarn, carrier {} soft yarn; wale w on needle f(w+1)",
            v.firm_carrier, v.soft_carrier
        ));
    }

    fn op(&mut self, kind: NeedleOpKind, d: Direction, n: i32, c: u8) {
        self.lines.push(Line::Needle {
            kind,
            direction: Some(d),
            needle: Needle::front(n),
            carriers: vec![c],
        });
        self.position.insert(
            c,
            match d {
                Direction::Right => 2 * n + 1,
                Direction::Left => 2 * n - 1,
            },
        );
    }

    fn yarn(&mut self, op: YarnOp) {
        self.lines.push(Line::Yarn(op));
    }

    /// Cast-on over the first course's needles. When the first course has soft stitches, the
    /// soft carrier comes in here too, on the hook, with leftward tucks (the hook must start
    /// leftward); its first course pass knits and releases the hook.
    fn cast_on(&mut self, map: &KnittingMap, soft_in_first_course: bool) {
        let first = map.course_order[0];
        let (lo, hi) = (wale_needle(first.first_wale), wale_needle(first.last_wale));
        let c = self.vbed.firm_carrier;
        self.comment(format!(
            " cast-on on f{lo}..f{hi}: alternate tucks, a knit row"
        ));
        self.yarn(YarnOp::Inhook(c));
        self.active.push(c);
        for n in (lo..=hi).rev().step_by(2) {
            self.op(NeedleOpKind::Tuck, Direction::Left, n, c);
        }
        for n in (lo..=hi).filter(|n| (hi - n) % 2 == 1) {
            self.op(NeedleOpKind::Tuck, Direction::Right, n, c);
        }
        for n in (lo..=hi).rev() {
            self.op(NeedleOpKind::Knit, Direction::Left, n, c);
        }
        self.yarn(YarnOp::Releasehook(c));
        if first.direction == Direction::Left {
            for n in lo..=hi {
                self.op(NeedleOpKind::Knit, Direction::Right, n, c);
            }
        }
        if soft_in_first_course {
            let s = self.vbed.soft_carrier;
            self.yarn(YarnOp::Inhook(s));
            self.active.push(s);
            self.hooked = Some(s);
            for n in (lo..=hi).rev().step_by(2) {
                self.op(NeedleOpKind::Tuck, Direction::Left, n, s);
            }
        }
        for n in lo..=hi {
            self.live[n as usize] = true;
        }
    }

    /// One carrier's pass over `ops` (needle, own stitch) in pass order, first and last own.
    fn carrier_pass(&mut self, c: u8, d: Direction, ops: &[(i32, bool)]) {
        let start = ops[0].0;
        if !self.active.contains(&c) {
            if self.hooked.is_none() {
                self.yarn(YarnOp::Inhook(c));
                self.hooked = Some(c);
                if d == Direction::Right {
                    // The hook must start leftward: tuck every other own needle leftward
                    // from the last one; the pass then knits over the tucks.
                    let own: Vec<i32> = ops.iter().filter(|o| o.1).map(|o| o.0).collect();
                    for &n in own.iter().rev().step_by(2) {
                        self.op(NeedleOpKind::Tuck, Direction::Left, n, c);
                        self.live[n as usize] = true;
                    }
                }
            } else {
                // Another carrier still holds the hook (its passes had no knits yet).
                self.yarn(YarnOp::In(c));
            }
            self.active.push(c);
        } else if let Some(&pos) = self.position.get(&c) {
            // Kickback: the carrier must start on the near side of its first needle.
            let wrong_side = match d {
                Direction::Right => pos > 2 * start,
                Direction::Left => pos < 2 * start,
            };
            if wrong_side {
                self.op(NeedleOpKind::Miss, d.reversed(), start, c);
            }
        }
        let mut knitted = false;
        for &(n, own) in ops {
            let kind = match (own, self.live[n as usize]) {
                (false, _) => NeedleOpKind::Miss,
                (true, true) => NeedleOpKind::Knit,
                (true, false) => NeedleOpKind::Tuck,
            };
            knitted |= kind == NeedleOpKind::Knit;
            self.op(kind, d, n, c);
        }
        if knitted && self.hooked == Some(c) {
            self.yarn(YarnOp::Releasehook(c));
            self.hooked = None;
        }
    }

    /// Rows of waste yarn over every live needle, so the last course stays secure once the
    /// needles are dropped: the waste carrier comes in on the hook leftward, is released after
    /// its first (knitting) row and leaves with `outhook`.
    fn waste_rows(&mut self, live: &[i32]) {
        let rows = self.vbed.waste_rows;
        if rows == 0 || live.is_empty() {
            return;
        }
        let c = self.vbed.waste_carrier;
        self.yarn(YarnOp::Inhook(c));
        self.active.push(c);
        for r in 0..rows {
            let d = if r % 2 == 0 {
                Direction::Left
            } else {
                Direction::Right
            };
            let order: Vec<i32> = match d {
                Direction::Left => live.iter().rev().copied().collect(),
                Direction::Right => live.to_vec(),
            };
            for n in order {
                self.op(NeedleOpKind::Knit, d, n, c);
            }
            if r == 0 {
                self.yarn(YarnOp::Releasehook(c));
            }
        }
        self.take_out_all();
    }

    fn take_out_all(&mut self) {
        if let Some(c) = self.hooked.take() {
            // Only reached when a hooked carrier never knitted (its passes were all tucks on
            // new needles); it must leave the hook before it can leave the machine.
            self.yarn(YarnOp::Releasehook(c));
        }
        for c in std::mem::take(&mut self.active) {
            self.yarn(YarnOp::Outhook(c));
            self.position.remove(&c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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

    #[test]
    fn each_course_is_one_pass_per_carrier_over_its_own_needles() {
        let map = synthetic::rectangle(8, 2, synthetic::birdseye);
        let prog = program(&map);
        let passes: Vec<CarriagePass> = steps(&prog)
            .unwrap()
            .into_iter()
            .filter_map(|s| match s {
                Step::Pass(p) => Some(p),
                Step::Yarn(_) => None,
            })
            .collect();
        // Cast-on: 2 firm tuck passes, 1 firm knit pass, 1 soft tuck pass (course 0 has soft
        // stitches); then course 0 (+): firm, soft.
        let course0: Vec<_> = passes[4..6].to_vec();
        assert_eq!(course0[0].carriers, vec![3]);
        assert_eq!(course0[0].direction, Direction::Right);
        let knit_needles = |p: &CarriagePass| -> Vec<i32> {
            p.ops
                .iter()
                .filter(|o| o.0 == NeedleOpKind::Knit)
                .map(|o| o.1.number)
                .collect()
        };
        assert_eq!(knit_needles(&course0[0]), vec![1, 3, 5, 7]);
        assert_eq!(course0[1].carriers, vec![4]);
        assert_eq!(knit_needles(&course0[1]), vec![2, 4, 6, 8]);
        assert!(course0[1]
            .ops
            .iter()
            .all(|o| o.1.number >= 2 && o.1.number <= 8));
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
            ("knit - f1 2\n", "not in"),
            ("in 1\nknit - f1 1\nouthook 1\nouthook 1\n", "not in"),
            (
                "inhook 1\nknit - f2 1\nknit + f3 1\nreleasehook 1\nouthook 1\n",
                "hook",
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
        let (_, v) = svr();
        let img = crate::machine::shima::DatImage::from_bytes(
            &crate::machine::shima::write_dat(&prog, &v).unwrap(),
        )
        .unwrap();
        let courses = crate::machine::shima::decode_courses(&img).unwrap();
        assert_eq!(
            crate::machine::shima::program_steps(&courses).unwrap(),
            steps(&prog).unwrap()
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
