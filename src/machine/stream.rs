//! The needle-selection stream: one record per carriage pass (`needles.jsonl`).
//!
//! This is the "batch mode" output of the Brother back-end: exactly what the driver sends, pass
//! by pass, so golden tests can diff it and the driver can knit it without the design.
//!
//! [`NeedleStream::from_map`] turns a knitting map into passes: two cast-on passes, one pass per
//! course in knitting order (with an empty carriage move wherever two consecutive courses start
//! on the same side, because the carriage can only alternate), and a bind-off pass. Operator
//! notes say what a person must do before a pass: hold needles for short rows, bring needles
//! back to work, increase, bind off finished wales, cut and join yarn at a new yarn region.
//! Pure: no IO, no clock.

use serde::{Deserialize, Serialize};

use crate::knitmap::{Direction, KnittingMap, Yarn};
use crate::machine::profile::{MachineKind, MachineProfile};

/// The `format` tag of the first line of `needles.jsonl`.
pub const NEEDLE_STREAM_FORMAT: &str = "knitd/needle-stream@1";

/// Number of cast-on passes at the start of every stream.
pub const CAST_ON_PASSES: u32 = 2;

/// First line of `needles.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamHeader {
    pub format: String,
    /// Machine profile name, e.g. `"kh868"`.
    pub machine: String,
    pub needle_count: u16,
    /// Needle index (0 = leftmost, L100 on a KH868) of wale 0 of the knitting map.
    pub wale0_needle: u16,
}

/// One carriage pass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pass {
    /// Pass number, from 0, in knitting order.
    pub pass: u32,
    /// Knitting-map course, or `None` for cast-on / bind-off passes.
    pub course: Option<u32>,
    pub direction: Direction,
    /// Needle indices that knit on this pass, inclusive.
    pub working: [u16; 2],
    /// Needle ranges (inclusive) that must be in hold position (E) during this pass.
    #[serde(default)]
    pub hold: Vec<[u16; 2]>,
    /// The line bytes sent on the wire, lowercase hex: bit i of byte j selects needle 8j+i
    /// (selected needles knit the yarn in feeder B).
    pub selection: String,
    pub feeder_a: String,
    pub feeder_b: String,
    /// Things a person must do before this pass (hold needles, join yarn, …).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
}

impl Pass {
    /// The selection as wire bytes (bit i of byte j = needle 8j+i).
    pub fn selection_bytes(&self) -> Result<Vec<u8>, StreamError> {
        decode_hex(&self.selection).ok_or_else(|| StreamError::BadSelection {
            line: None,
            pass: self.pass,
            reason: "not an even-length lowercase hex string".to_string(),
        })
    }

    /// Whether the line selects `needle` (to D, so it knits feeder B's yarn).
    /// False for needles beyond the line or an unreadable selection.
    pub fn is_selected(&self, needle: u16) -> bool {
        let byte = usize::from(needle / 8) * 2;
        self.selection
            .get(byte..byte + 2)
            .and_then(|h| u8::from_str_radix(h, 16).ok())
            .is_some_and(|b| b & (1 << (needle % 8)) != 0)
    }

    /// Whether this is an empty carriage move (a pass without a course whose note starts
    /// `carriage move`); [`NeedleStream::kind`] classifies every pass.
    pub fn is_carriage_move(&self) -> bool {
        self.course.is_none() && self.notes.iter().any(|n| n.starts_with(MOVE_NOTE))
    }
}

/// A whole stream.
#[derive(Debug, Clone, PartialEq)]
pub struct NeedleStream {
    pub header: StreamHeader,
    pub passes: Vec<Pass>,
}

/// What a pass is for (see [`NeedleStream::kind`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PassKind {
    CastOn,
    Course(u32),
    /// An empty pass that only brings the carriage to the other side.
    CarriageMove,
    BindOff,
}

pub use crate::design::Placement;

/// Errors of needle-stream generation and of reading `needles.jsonl`.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum StreamError {
    #[error(
        "machine `{machine}` is not a Brother single-bed machine; needle streams are for those"
    )]
    #[diagnostic(help(
        "write knitout or a Shima DAT for V-bed machines (targets \"knitout\", \"shima-dat\")"
    ))]
    NotSingleBed { machine: String },

    #[error("the knitting map is {map_wales} wales wide but the {machine} bed has only {bed_needles} needles")]
    #[diagnostic(help("choose a machine with a wider bed, or scale the design down"))]
    MapTooWide {
        machine: String,
        map_wales: u32,
        bed_needles: u16,
    },

    #[error("wale 0 on needle {needle} puts the last of {map_wales} wales past needle {last} of the {bed_needles}-needle bed")]
    #[diagnostic(help(
        "place wale 0 at or before needle {max_start}, or use the centred placement"
    ))]
    PlacementOffBed {
        needle: u16,
        map_wales: u32,
        bed_needles: u16,
        last: u16,
        max_start: u32,
    },

    #[error("machine profile `{machine}`: feeder {feeder} holds `{name}`, which is not a yarn of the map")]
    #[diagnostic(help(
        "feeder_a and feeder_b must be \"firm\" and \"soft\" (one each) in config/machines.toml"
    ))]
    UnknownFeederYarn {
        machine: String,
        feeder: char,
        name: String,
    },

    #[error("machine profile `{machine}`: both feeders hold `{name}`")]
    #[diagnostic(help("single-jersey jacquard needs one feeder per yarn: set feeder_a = \"firm\", feeder_b = \"soft\""))]
    SameYarnInBothFeeders { machine: String, name: String },

    #[error("the knitting map has no courses to knit")]
    #[diagnostic(help("the map's course_order is empty; check the courses stage output"))]
    EmptyMap,

    #[error("knitting map course {course}: {reason}")]
    #[diagnostic(help("the knitting map breaks its invariants (src/knitmap.rs); regenerate it with the courses stage"))]
    BadMap { course: u32, reason: String },

    #[error("course {course}: the {yarn} yarn floats over {length} needles from needle {from_needle}, more than the {machine} limit of {max}")]
    #[diagnostic(help("retile that region with an SJJ pattern whose floats are shorter, or raise max_float in config/machines.toml if the machine really knits it"))]
    FloatTooLong {
        machine: String,
        course: u32,
        yarn: String,
        from_needle: u16,
        length: u32,
        max: u32,
    },

    #[error("needles.jsonl line {line}: {source}")]
    #[diagnostic(help(
        "each line must be one JSON object: the header first, then one pass per line"
    ))]
    Json {
        line: usize,
        #[source]
        source: serde_json::Error,
    },

    #[error("needles.jsonl is empty: the header line is missing")]
    #[diagnostic(help("the first line must be {{\"format\":\"knitd/needle-stream@1\", …}}"))]
    MissingHeader,

    #[error("needles.jsonl line 1: format `{found}`, expected `{NEEDLE_STREAM_FORMAT}`")]
    #[diagnostic(help("this file was not written by this version of knitd's Brother back-end"))]
    WrongFormat { found: String },

    #[error("needles.jsonl line {line}: pass number {found}, expected {expected}")]
    #[diagnostic(help("passes must be numbered from 0 in order, one per line, with no gaps"))]
    PassOutOfOrder {
        line: usize,
        expected: u32,
        found: u32,
    },

    #[error("needles.jsonl line {}: pass {pass}: bad selection: {reason}", line.map_or("?".to_string(), |l| l.to_string()))]
    #[diagnostic(help("selection is {{needle_count/8 rounded up}} bytes as lowercase hex; bit i of byte j is needle 8j+i"))]
    BadSelection {
        line: Option<usize>,
        pass: u32,
        reason: String,
    },

    #[error("needles.jsonl line {line}: pass {pass}: {what} range {lo}..={hi} is not on the {needle_count}-needle bed")]
    #[diagnostic(help(
        "working and hold ranges are [first needle, last needle] with first <= last < needle_count"
    ))]
    BadRange {
        line: usize,
        pass: u32,
        what: &'static str,
        lo: u16,
        hi: u16,
        needle_count: u16,
    },
}

/// Prefix of the note that marks an empty carriage move.
const MOVE_NOTE: &str = "carriage move";

impl NeedleStream {
    /// Turns a knitting map into the passes a Brother single-bed machine knits.
    pub fn from_map(
        map: &KnittingMap,
        profile: &MachineProfile,
        placement: Placement,
    ) -> Result<NeedleStream, StreamError> {
        if profile.kind != MachineKind::BrotherSingleBed {
            return Err(StreamError::NotSingleBed {
                machine: profile.name.clone(),
            });
        }
        let feeders = Feeders::from_profile(profile)?;
        let courses = course_yarns(map)?;
        let wale0 = place(map, profile, placement)?;
        let mut builder = Builder::new(map, profile, feeders, wale0, &courses);
        builder.cast_on()?;
        for k in 0..map.course_order.len() {
            builder.course(k)?;
        }
        builder.bind_off();
        Ok(NeedleStream {
            header: StreamHeader {
                format: NEEDLE_STREAM_FORMAT.to_string(),
                machine: profile.name.clone(),
                needle_count: profile.needle_count,
                wale0_needle: wale0,
            },
            passes: builder.passes,
        })
    }

    /// The `needles.jsonl` text: the header line, then one pass per line, each ending in `\n`.
    pub fn to_jsonl(&self) -> String {
        let mut out = String::new();
        // Serialising these plain structs cannot fail (no maps with non-string keys, no
        // non-finite floats).
        out.push_str(&serde_json::to_string(&self.header).expect("header serialises"));
        out.push('\n');
        for pass in &self.passes {
            out.push_str(&serde_json::to_string(pass).expect("pass serialises"));
            out.push('\n');
        }
        out
    }

    /// Reads `needles.jsonl` and checks it: format tag, pass numbering, working ranges on the
    /// bed and selections of the right length. Blank lines are ignored.
    pub fn from_jsonl(text: &str) -> Result<NeedleStream, StreamError> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l))
            .filter(|(_, l)| !l.trim().is_empty());
        let (hline, htext) = lines.next().ok_or(StreamError::MissingHeader)?;
        let header: StreamHeader =
            serde_json::from_str(htext).map_err(|source| StreamError::Json {
                line: hline,
                source,
            })?;
        if header.format != NEEDLE_STREAM_FORMAT {
            return Err(StreamError::WrongFormat {
                found: header.format,
            });
        }
        let line_bytes = line_len(header.needle_count);
        let mut passes = Vec::new();
        for (line, ptext) in lines {
            let pass: Pass =
                serde_json::from_str(ptext).map_err(|source| StreamError::Json { line, source })?;
            let expected = passes.len() as u32;
            if pass.pass != expected {
                return Err(StreamError::PassOutOfOrder {
                    line,
                    expected,
                    found: pass.pass,
                });
            }
            let bad_range = std::iter::once(("working", &pass.working))
                .chain(pass.hold.iter().map(|r| ("hold", r)))
                .find(|(_, &[a, b])| a > b || b >= header.needle_count);
            if let Some((what, &[lo, hi])) = bad_range {
                return Err(StreamError::BadRange {
                    line,
                    pass: pass.pass,
                    what,
                    lo,
                    hi,
                    needle_count: header.needle_count,
                });
            }
            let bytes = pass
                .selection_bytes()
                .map_err(|_| StreamError::BadSelection {
                    line: Some(line),
                    pass: pass.pass,
                    reason: "not an even-length lowercase hex string".to_string(),
                })?;
            if bytes.len() != line_bytes {
                return Err(StreamError::BadSelection {
                    line: Some(line),
                    pass: pass.pass,
                    reason: format!(
                        "{} bytes, a {}-needle bed takes {line_bytes}",
                        bytes.len(),
                        header.needle_count
                    ),
                });
            }
            passes.push(pass);
        }
        Ok(NeedleStream { header, passes })
    }

    /// What pass `index` is: a course pass, or — for passes without a course — a carriage
    /// move (its note), the bind-off (the last pass) or a cast-on pass (before the first course).
    pub fn kind(&self, index: usize) -> PassKind {
        match self.passes.get(index) {
            Some(Pass {
                course: Some(c), ..
            }) => PassKind::Course(*c),
            Some(p) if p.is_carriage_move() => PassKind::CarriageMove,
            _ if index + 1 >= self.passes.len() => PassKind::BindOff,
            _ => PassKind::CastOn,
        }
    }

    /// A readable per-pass sheet for an operator knitting by hand or watching the driver.
    pub fn instruction_sheet(&self) -> String {
        let n = self.header.needle_count;
        let mut out = String::new();
        let (fa, fb) = self
            .passes
            .first()
            .map_or(("?", "?"), |p| (p.feeder_a.as_str(), p.feeder_b.as_str()));
        out.push_str(&format!(
            "knitd operator sheet — machine {}, {} needles, wale 0 on needle {} (index {})\n",
            self.header.machine,
            n,
            needle_name(n, self.header.wale0_needle),
            self.header.wale0_needle
        ));
        out.push_str(&format!(
            "Feeder A: {fa} yarn. Feeder B: {fb} yarn. Selected needles (D) knit feeder B.\n"
        ));
        out.push_str(
            "Row pattern: A = feeder A, B = feeder B, h = hold (E), . = out of work; \
             left (L side) to right.\n",
        );
        for entry in (0..self.passes.len()).filter_map(|i| self.sheet_entry(i)) {
            out.push_str(&format!(
                "\nPass {} · {} · {} · {}\n",
                entry.pass, entry.what, entry.direction, entry.row_counter
            ));
            for note in &entry.notes {
                out.push_str(&format!("  ! {note}\n"));
            }
            out.push_str(&format!("  work {}; hold {}\n", entry.work, entry.hold));
            if let Some(row) = &entry.row {
                out.push_str(&format!("  row  {row}\n"));
            }
        }
        out
    }

    /// Pass `index` as the operator sheet gives it (also what the operator console shows);
    /// `None` past the end.
    pub fn sheet_entry(&self, index: usize) -> Option<SheetEntry> {
        let pass = self.passes.get(index)?;
        let n = self.header.needle_count;
        let what = match self.kind(index) {
            PassKind::Course(c) => format!("course {c}"),
            PassKind::CarriageMove => "carriage move".to_string(),
            PassKind::BindOff => "bind-off".to_string(),
            PassKind::CastOn => "cast-on".to_string(),
        };
        let direction = match pass.direction {
            Direction::Right => "→ left to right",
            Direction::Left => "← right to left",
        };
        let row_counter = match index.checked_sub(CAST_ON_PASSES as usize) {
            Some(r) => format!("RC {r:03}"),
            None => "RC ---".to_string(),
        };
        Some(SheetEntry {
            pass: pass.pass,
            course: pass.course,
            what,
            direction: direction.to_string(),
            row_counter,
            notes: pass.notes.clone(),
            work: range_name(n, pass.working),
            hold: if pass.hold.is_empty() {
                "none".to_string()
            } else {
                ranges_name(n, &pass.hold)
            },
            row: pass.course.is_some().then(|| row_picture(pass)),
        })
    }
}

/// One pass of the operator sheet (`instructions.txt`), in words.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SheetEntry {
    pub pass: u32,
    pub course: Option<u32>,
    /// `course 12`, `cast-on`, `carriage move` or `bind-off`.
    pub what: String,
    /// `→ left to right` or `← right to left`.
    pub direction: String,
    /// The row counter before the pass (`RC 012`; `RC ---` during the cast-on).
    pub row_counter: String,
    /// What to do before the pass: needles to hold or back to work, yarn changes, levers.
    pub notes: Vec<String>,
    /// Working needles by their Brother names, e.g. `L10–R10 (90–109)`.
    pub work: String,
    /// Needles in hold (E), or `none`.
    pub hold: String,
    /// The row picture (A feeder A, B feeder B, h hold, . out of work), course passes only.
    pub row: Option<String>,
}

/// Bytes of one selection line for a bed of `needle_count` needles (25 for 200, 14 for 112).
pub fn line_len(needle_count: u16) -> usize {
    usize::from(needle_count).div_ceil(8)
}

/// The Brother name of needle index `i` on a bed of `n` needles: L(n/2)…L1 then R1…R(n/2).
pub fn needle_name(n: u16, i: u16) -> String {
    let half = n / 2;
    if i < half {
        format!("L{}", half - i)
    } else {
        format!("R{}", i - half + 1)
    }
}

fn range_name(n: u16, [lo, hi]: [u16; 2]) -> String {
    if lo == hi {
        format!("{} ({lo})", needle_name(n, lo))
    } else {
        format!("{}–{} ({lo}–{hi})", needle_name(n, lo), needle_name(n, hi))
    }
}

fn ranges_name(n: u16, ranges: &[[u16; 2]]) -> String {
    ranges
        .iter()
        .map(|&r| range_name(n, r))
        .collect::<Vec<_>>()
        .join(", ")
}

/// One character per needle from the leftmost held or working needle to the rightmost.
fn row_picture(pass: &Pass) -> String {
    let [lo, hi] = pass.working;
    let first = pass.hold.iter().map(|r| r[0]).fold(lo, u16::min);
    let last = pass.hold.iter().map(|r| r[1]).fold(hi, u16::max);
    (first..=last)
        .map(|i| {
            if (lo..=hi).contains(&i) {
                if pass.is_selected(i) {
                    'B'
                } else {
                    'A'
                }
            } else if pass.hold.iter().any(|r| (r[0]..=r[1]).contains(&i)) {
                'h'
            } else {
                '.'
            }
        })
        .collect()
}

fn decode_hex(s: &str) -> Option<Vec<u8>> {
    if s.len() % 2 != 0
        || !s
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).ok())
        .collect()
}

fn encode_hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Which yarn each feeder holds.
#[derive(Debug, Clone, Copy)]
struct Feeders {
    b: Yarn,
}

impl Feeders {
    fn from_profile(profile: &MachineProfile) -> Result<Feeders, StreamError> {
        let yarn = |feeder: char, name: &str| match name {
            "firm" => Ok(Yarn::Firm),
            "soft" => Ok(Yarn::Soft),
            _ => Err(StreamError::UnknownFeederYarn {
                machine: profile.name.clone(),
                feeder,
                name: name.to_string(),
            }),
        };
        let a = yarn('A', &profile.feeder_a)?;
        let b = yarn('B', &profile.feeder_b)?;
        if a == b {
            return Err(StreamError::SameYarnInBothFeeders {
                machine: profile.name.clone(),
                name: profile.feeder_a.clone(),
            });
        }
        Ok(Feeders { b })
    }
}

/// The yarn of each stitch of each course, by wale, checked against the map's invariants.
/// Indexed by course number.
pub fn course_yarns(map: &KnittingMap) -> Result<Vec<Vec<Yarn>>, StreamError> {
    if map.course_order.is_empty() {
        return Err(StreamError::EmptyMap);
    }
    let by_course = map.stitches_by_course();
    let mut seen = vec![false; map.courses as usize];
    let mut yarns = vec![Vec::new(); map.courses as usize];
    for run in &map.course_order {
        let bad = |reason: String| StreamError::BadMap {
            course: run.course,
            reason,
        };
        let c = run.course as usize;
        if c >= by_course.len() {
            return Err(bad(format!(
                "listed in course_order but the map has {} courses",
                map.courses
            )));
        }
        if std::mem::replace(&mut seen[c], true) {
            return Err(bad("listed twice in course_order".to_string()));
        }
        if run.first_wale > run.last_wale || run.last_wale >= map.wales {
            return Err(bad(format!(
                "wale run {}..={} is not inside 0..{}",
                run.first_wale, run.last_wale, map.wales
            )));
        }
        let stitches = &by_course[c];
        let wales: Vec<u32> = stitches.iter().map(|&i| map.stitches[i].wale).collect();
        if !wales.iter().copied().eq(run.first_wale..=run.last_wale) {
            return Err(bad(format!(
                "its stitches are on wales {:?}, expected exactly one on each of {}..={}",
                abbreviate(&wales),
                run.first_wale,
                run.last_wale
            )));
        }
        yarns[c] = stitches.iter().map(|&i| map.stitches[i].yarn).collect();
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        return Err(StreamError::BadMap {
            course: missing as u32,
            reason: "missing from course_order".to_string(),
        });
    }
    Ok(yarns)
}

fn abbreviate(wales: &[u32]) -> Vec<u32> {
    wales.iter().copied().take(12).collect()
}

/// Needle index of wale 0.
fn place(
    map: &KnittingMap,
    profile: &MachineProfile,
    placement: Placement,
) -> Result<u16, StreamError> {
    let n = u32::from(profile.needle_count);
    if map.wales > n {
        return Err(StreamError::MapTooWide {
            machine: profile.name.clone(),
            map_wales: map.wales,
            bed_needles: profile.needle_count,
        });
    }
    match placement {
        // Fits in u16: (n - wales) / 2 <= n <= u16::MAX.
        Placement::Centered => Ok(((n - map.wales) / 2) as u16),
        Placement::Needle(k) => {
            let last = u32::from(k) + map.wales.saturating_sub(1);
            if last >= n {
                return Err(StreamError::PlacementOffBed {
                    needle: k,
                    map_wales: map.wales,
                    bed_needles: profile.needle_count,
                    last: last.min(u32::from(u16::MAX)) as u16,
                    max_start: n - map.wales,
                });
            }
            Ok(k)
        }
    }
}

/// Contiguous runs of `true` as inclusive needle ranges.
fn runs(flags: &[bool]) -> Vec<[u16; 2]> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &f) in flags.iter().chain(std::iter::once(&false)).enumerate() {
        match (f, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                // Needle indices come from a u16 needle count.
                out.push([s as u16, (i - 1) as u16]);
                start = None;
            }
            _ => {}
        }
    }
    out
}

/// Builds the passes in order, keeping the state of the bed.
struct Builder<'a> {
    map: &'a KnittingMap,
    profile: &'a MachineProfile,
    feeders: Feeders,
    wale0: u16,
    courses: &'a [Vec<Yarn>],
    /// Needles holding a loop.
    live: Vec<bool>,
    /// Needles currently in hold (E).
    held: Vec<bool>,
    /// For each wale, the last knitting-order index that knits it.
    last_use: Vec<usize>,
    /// Side the carriage is on: the direction of the last pass.
    last_direction: Direction,
    passes: Vec<Pass>,
    feeder_b_threaded: bool,
}

impl<'a> Builder<'a> {
    fn new(
        map: &'a KnittingMap,
        profile: &'a MachineProfile,
        feeders: Feeders,
        wale0: u16,
        courses: &'a [Vec<Yarn>],
    ) -> Builder<'a> {
        let mut last_use = vec![0; map.wales as usize];
        for (k, run) in map.course_order.iter().enumerate() {
            for w in run.first_wale..=run.last_wale {
                last_use[w as usize] = k;
            }
        }
        let n = usize::from(profile.needle_count);
        Builder {
            map,
            profile,
            feeders,
            wale0,
            courses,
            live: vec![false; n],
            held: vec![false; n],
            last_use,
            // The cast-on's first pass goes the first course's way, so the carriage starts on
            // the other side; course_order is non-empty (checked by course_yarns).
            last_direction: map.course_order[0].direction.reversed(),
            passes: Vec::new(),
            feeder_b_threaded: false,
        }
    }

    fn n(&self) -> u16 {
        self.profile.needle_count
    }

    fn needle(&self, wale: u32) -> u16 {
        // place() checked wale0 + wales <= needle_count.
        self.wale0 + wale as u16
    }

    fn range(&self, r: [u16; 2]) -> String {
        range_name(self.n(), r)
    }

    fn push(
        &mut self,
        course: Option<u32>,
        direction: Direction,
        working: [u16; 2],
        sel: Vec<u8>,
        notes: Vec<String>,
    ) {
        let hold = runs(&self.held);
        let mut notes = notes;
        if !notes.is_empty() {
            if let Some(rc) = self.passes.len().checked_sub(CAST_ON_PASSES as usize) {
                notes.push(format!("row counter {rc:03}"));
            }
        }
        self.passes.push(Pass {
            pass: self.passes.len() as u32,
            course,
            direction,
            working,
            hold,
            selection: encode_hex(&sel),
            feeder_a: self.profile.feeder_a.clone(),
            feeder_b: self.profile.feeder_b.clone(),
            notes,
        });
        self.last_direction = direction;
    }

    fn empty_line(&self) -> Vec<u8> {
        vec![0; line_len(self.n())]
    }

    fn cast_on(&mut self) -> Result<(), StreamError> {
        let first = self.map.course_order[0];
        let working = [self.needle(first.first_wale), self.needle(first.last_wale)];
        let d = first.direction;
        let start_side = side_name(d);
        self.push(
            None,
            d,
            working,
            self.empty_line(),
            vec![
                format!("cast on: thread feeder A with the {} yarn", self.profile.feeder_a),
                format!(
                    "cast on: bring needles {} to working position (B), e-wrap them from the {start_side}, hang the cast-on comb and weights",
                    self.range(working)
                ),
            ],
        );
        self.push(
            None,
            d.reversed(),
            working,
            self.empty_line(),
            vec![
                "cast on: knit a plain row; reset the row counter to 000 after this pass"
                    .to_string(),
            ],
        );
        for i in working[0]..=working[1] {
            self.live[usize::from(i)] = true;
        }
        Ok(())
    }

    fn course(&mut self, k: usize) -> Result<(), StreamError> {
        let run = self.map.course_order[k];
        let lo = self.needle(run.first_wale);
        let hi = self.needle(run.last_wale);
        let mut notes = Vec::new();

        // Bed changes before this course: finished wales are bound off, needles with loops
        // that this course skips go to hold, held needles it knits come back to work.
        let mut finished = vec![false; usize::from(self.n())];
        let mut hold = vec![false; usize::from(self.n())];
        let mut back = vec![false; usize::from(self.n())];
        let mut new = vec![false; usize::from(self.n())];
        for w in 0..self.map.wales {
            let i = usize::from(self.needle(w));
            let inside = (run.first_wale..=run.last_wale).contains(&w);
            if inside {
                back[i] = self.held[i];
                new[i] = !self.live[i];
            } else if self.live[i] {
                if self.last_use[w as usize] < k {
                    finished[i] = true;
                } else if !self.held[i] {
                    hold[i] = true;
                }
            }
        }
        let had_hold = self.held.iter().any(|&h| h);
        // Finished wales are bound off with the old yarn, before any cut.
        let mut first_notes = Vec::new();
        for r in runs(&finished) {
            first_notes.push(format!(
                "bind off needles {} (their wales are finished) and put them out of work (A)",
                self.range(r)
            ));
        }
        for r in runs(&hold) {
            notes.push(format!("move needles {} to hold (E)", self.range(r)));
        }
        for r in runs(&back) {
            notes.push(format!(
                "return needles {} from hold to work (B)",
                self.range(r)
            ));
        }
        for r in runs(&new) {
            notes.push(format!(
                "increase: bring needles {} into work (B) and e-wrap them",
                self.range(r)
            ));
        }
        for i in 0..usize::from(self.n()) {
            if finished[i] {
                self.live[i] = false;
                self.held[i] = false;
            }
            self.held[i] = (self.held[i] || hold[i]) && !back[i];
            if new[i] {
                self.live[i] = true;
            }
        }
        let has_hold = self.held.iter().any(|&h| h);
        if has_hold && !had_hold {
            notes.push(
                "set both hold levers of the carriage to hold (H) for short rows".to_string(),
            );
        } else if had_hold && !has_hold {
            notes.push("no needles in hold any more: hold levers back to normal (N)".to_string());
        }

        // Selection and floats.
        let yarns = &self.courses[run.course as usize];
        let mut sel = self.empty_line();
        for (j, &yarn) in yarns.iter().enumerate() {
            if yarn == self.feeders.b {
                let i = lo + j as u16;
                sel[usize::from(i / 8)] |= 1 << (i % 8);
            }
        }
        self.check_floats(run.course, lo, yarns)?;
        if !self.feeder_b_threaded && yarns.contains(&self.feeders.b) {
            self.feeder_b_threaded = true;
            notes.push(format!(
                "thread feeder B with the {} yarn and set the carriage to Fair Isle (MC)",
                self.profile.feeder_b
            ));
        }

        // A new yarn region means cutting and joining; the carriage may need an empty move to
        // reach the side this course starts from.
        let new_region = k > 0 && self.map.course_order[k - 1].yarn_region != run.yarn_region;
        let mut move_notes = first_notes;
        if new_region {
            move_notes.push(format!(
                "new yarn region {}: cut both yarns, leaving tails",
                run.yarn_region
            ));
        }
        if self.last_direction == run.direction {
            let d = run.direction.reversed();
            move_notes.push(format!(
                "{MOVE_NOTE}: nothing knits — press both PART buttons (slip) and move the carriage to the {} without knitting, then release them",
                side_name(run.direction)
            ));
            let prev = self.passes.last().map_or([lo, hi], |p| p.working);
            let span = [prev[0].min(lo), prev[1].max(hi)];
            self.push(None, d, span, self.empty_line(), move_notes);
            move_notes = Vec::new();
        }
        notes.splice(0..0, move_notes);
        if new_region {
            notes.push(format!(
                "join the yarns at the {} edge (needle {}) for yarn region {}",
                side_name(run.direction),
                needle_name(
                    self.n(),
                    if run.direction == Direction::Right {
                        lo
                    } else {
                        hi
                    }
                ),
                run.yarn_region
            ));
        }
        self.push(Some(run.course), run.direction, [lo, hi], sel, notes);
        Ok(())
    }

    fn check_floats(&self, course: u32, lo: u16, yarns: &[Yarn]) -> Result<(), StreamError> {
        match long_float(yarns, self.profile.max_float) {
            Some(f) => Err(StreamError::FloatTooLong {
                machine: self.profile.name.clone(),
                course,
                yarn: f.yarn.name().to_string(),
                from_needle: lo + f.start as u16,
                length: f.length,
                max: self.profile.max_float,
            }),
            None => Ok(()),
        }
    }

    fn bind_off(&mut self) {
        let live: Vec<u16> = (0..self.n())
            .filter(|&i| self.live[usize::from(i)])
            .collect();
        let (Some(&lo), Some(&hi)) = (live.first(), live.last()) else {
            return;
        };
        let mut notes = Vec::new();
        if self.held.iter().any(|&h| h) {
            notes.push(format!(
                "return all held needles ({}) to work (B)",
                ranges_name(self.n(), &runs(&self.held))
            ));
            self.held.iter_mut().for_each(|h| *h = false);
        }
        notes.push(format!(
            "bind off: knit this row with the {} yarn at a loose stitch size, then bind off needles {} with the latch tool",
            self.profile.feeder_a,
            ranges_name(self.n(), &runs(&self.live))
        ));
        let d = self.last_direction.reversed();
        self.push(None, d, [lo, hi], self.empty_line(), notes);
    }
}

/// A float: `length` stitches of other yarns between two stitches of `yarn`, the first of
/// them at index `start` of the course.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Float {
    pub yarn: Yarn,
    pub start: usize,
    pub length: u32,
}

/// The first float inside a course (yarns in wale order) longer than `max`, if any. Only
/// floats between two stitches of the same yarn count: before its first stitch and after its
/// last, a yarn is not laid across the fabric.
pub fn long_float(yarns: &[Yarn], max: u32) -> Option<Float> {
    for yarn in [Yarn::Firm, Yarn::Soft] {
        let mut last: Option<usize> = None;
        for (j, &y) in yarns.iter().enumerate() {
            if y != yarn {
                continue;
            }
            if let Some(p) = last {
                let length = (j - p - 1) as u32;
                if length > max {
                    return Some(Float {
                        yarn,
                        start: p + 1,
                        length,
                    });
                }
            }
            last = Some(j);
        }
    }
    None
}

fn side_name(start_direction: Direction) -> &'static str {
    match start_direction {
        Direction::Right => "left",
        Direction::Left => "right",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::synthetic;

    fn kh868() -> MachineProfile {
        crate::machine::profile::builtin("kh868").expect("bundled profile")
    }

    #[test]
    fn rectangle_is_centred_and_selects_soft_stitches() {
        let map = synthetic::rectangle(20, 4, synthetic::birdseye);
        let s = NeedleStream::from_map(&map, &kh868(), Placement::Centered).unwrap();
        assert_eq!(s.header.wale0_needle, 90);
        assert_eq!(s.passes.len(), 2 + 4 + 1);
        let p = &s.passes[2];
        assert_eq!(p.course, Some(0));
        assert_eq!(p.working, [90, 109]);
        for w in 0..20u16 {
            let soft = synthetic::birdseye(0, u32::from(w)) == Yarn::Soft;
            assert_eq!(p.is_selected(90 + w), soft, "wale {w}");
        }
        assert!(!p.is_selected(89) && !p.is_selected(110));
        assert_eq!(p.selection.len(), 50);
    }

    #[test]
    fn map_wider_than_bed_is_refused_with_both_widths() {
        let map = synthetic::rectangle(201, 2, |_, _| Yarn::Firm);
        let err = NeedleStream::from_map(&map, &kh868(), Placement::Centered).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("201") && text.contains("200"), "{text}");
    }

    #[test]
    fn placement_at_needle_and_off_bed() {
        let map = synthetic::rectangle(10, 2, |_, _| Yarn::Firm);
        let s = NeedleStream::from_map(&map, &kh868(), Placement::Needle(190)).unwrap();
        assert_eq!(s.header.wale0_needle, 190);
        assert_eq!(s.passes[2].working, [190, 199]);
        let err = NeedleStream::from_map(&map, &kh868(), Placement::Needle(191)).unwrap_err();
        assert!(matches!(
            err,
            StreamError::PlacementOffBed { max_start: 190, .. }
        ));
    }

    #[test]
    fn carriage_alternates_and_region_change_inserts_move() {
        let map = synthetic::two_regions(12, 3);
        let s = NeedleStream::from_map(&map, &kh868(), Placement::Centered).unwrap();
        for w in s.passes.windows(2) {
            assert_eq!(
                w[1].direction,
                w[0].direction.reversed(),
                "pass {}",
                w[1].pass
            );
        }
        let kinds: Vec<_> = (0..s.passes.len()).map(|i| s.kind(i)).collect();
        assert_eq!(
            kinds[..3],
            [PassKind::CastOn, PassKind::CastOn, PassKind::Course(0)]
        );
        assert_eq!(kinds[5], PassKind::CarriageMove);
        assert_eq!(kinds.last(), Some(&PassKind::BindOff));
        let moves: Vec<_> = s.passes.iter().filter(|p| p.is_carriage_move()).collect();
        assert_eq!(moves.len(), 1);
        assert!(moves[0].notes.iter().any(|n| n.contains("cut both yarns")));
        assert!(moves[0].selection.bytes().all(|b| b == b'0'));
    }

    #[test]
    fn short_rows_hold_and_return_needles() {
        let map = synthetic::short_row_wedge(12, 3);
        let s = NeedleStream::from_map(&map, &kh868(), Placement::Centered).unwrap();
        let mut saw_hold = false;
        for p in &s.passes {
            for &[a, b] in &p.hold {
                saw_hold = true;
                assert!(
                    b < p.working[0] || a > p.working[1],
                    "pass {} holds inside work",
                    p.pass
                );
            }
        }
        assert!(saw_hold);
        assert!(s
            .passes
            .iter()
            .any(|p| p.notes.iter().any(|n| n.contains("from hold to work"))));
        let last = s.passes.last().unwrap();
        assert!(last.course.is_none() && last.hold.is_empty());
    }

    #[test]
    fn a_map_starting_leftward_casts_on_from_the_right() {
        let runs = [(Direction::Left, 0, 9, 0), (Direction::Right, 0, 9, 0)];
        let map = synthetic::from_runs(10, &runs, synthetic::birdseye);
        let s = NeedleStream::from_map(&map, &kh868(), Placement::Centered).unwrap();
        let dirs: Vec<_> = s.passes.iter().map(|p| p.direction).collect();
        use Direction::{Left, Right};
        assert_eq!(dirs, [Left, Right, Left, Right, Left]);
        assert!(s.passes[0]
            .notes
            .iter()
            .any(|n| n.contains("from the right")));
    }

    #[test]
    fn long_float_is_refused() {
        let map = synthetic::rectangle(30, 2, |_, w| {
            if w == 0 || w == 29 {
                Yarn::Soft
            } else {
                Yarn::Firm
            }
        });
        let err = NeedleStream::from_map(&map, &kh868(), Placement::Centered).unwrap_err();
        assert!(
            matches!(
                err,
                StreamError::FloatTooLong {
                    length: 28,
                    course: 0,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn jsonl_round_trip_and_header() {
        let map = synthetic::short_row_wedge(16, 2);
        let s = NeedleStream::from_map(&map, &kh868(), Placement::Centered).unwrap();
        let text = s.to_jsonl();
        assert!(text.starts_with(
            "{\"format\":\"knitd/needle-stream@1\",\"machine\":\"kh868\",\"needle_count\":200,\"wale0_needle\":92}\n"
        ));
        assert!(text.contains("\"course\":null"));
        assert_eq!(NeedleStream::from_jsonl(&text).unwrap(), s);
    }

    #[test]
    fn jsonl_errors_name_the_line() {
        let map = synthetic::rectangle(8, 2, |_, _| Yarn::Firm);
        let s = NeedleStream::from_map(&map, &kh868(), Placement::Centered).unwrap();
        let text = s.to_jsonl();
        let broken = text.replacen("\"pass\":1", "\"pass\":7", 1);
        let err = NeedleStream::from_jsonl(&broken).unwrap_err();
        assert!(matches!(
            err,
            StreamError::PassOutOfOrder {
                line: 3,
                expected: 1,
                found: 7
            }
        ));
        let short = text.replacen(&"0".repeat(50), &"0".repeat(48), 1);
        assert!(matches!(
            NeedleStream::from_jsonl(&short).unwrap_err(),
            StreamError::BadSelection { line: Some(2), .. }
        ));
        assert!(matches!(
            NeedleStream::from_jsonl("").unwrap_err(),
            StreamError::MissingHeader
        ));
        let off_bed = text.replacen("\"working\":[96,103]", "\"working\":[96,203]", 1);
        assert!(matches!(
            NeedleStream::from_jsonl(&off_bed).unwrap_err(),
            StreamError::BadRange {
                line: 2,
                what: "working",
                hi: 203,
                ..
            }
        ));
        let bad_hold = text.replacen("\"hold\":[]", "\"hold\":[[5,2]]", 1);
        assert!(matches!(
            NeedleStream::from_jsonl(&bad_hold).unwrap_err(),
            StreamError::BadRange { what: "hold", .. }
        ));
        assert!(matches!(
            NeedleStream::from_jsonl(
                "{\"format\":\"x\",\"machine\":\"m\",\"needle_count\":1,\"wale0_needle\":0}"
            )
            .unwrap_err(),
            StreamError::WrongFormat { .. }
        ));
    }

    #[test]
    fn needle_names_follow_brother_numbering() {
        assert_eq!(needle_name(200, 0), "L100");
        assert_eq!(needle_name(200, 99), "L1");
        assert_eq!(needle_name(200, 100), "R1");
        assert_eq!(needle_name(200, 199), "R100");
        assert_eq!(needle_name(112, 0), "L56");
    }

    #[test]
    fn sheet_shows_every_pass_and_notes() {
        let map = synthetic::short_row_wedge(10, 2);
        let s = NeedleStream::from_map(&map, &kh868(), Placement::Centered).unwrap();
        let sheet = s.instruction_sheet();
        for p in &s.passes {
            assert!(sheet.contains(&format!("Pass {} ·", p.pass)));
            for n in &p.notes {
                assert!(sheet.contains(n.as_str()));
            }
        }
        assert!(
            sheet.contains("cast-on") && sheet.contains("bind-off") && sheet.contains("RC 000")
        );
    }

    proptest::proptest! {
        #[test]
        fn jsonl_round_trips_any_stream(
            wales in 1u32..40, courses in 1u32..12, seed in 0u32..1000, wedge in proptest::bool::ANY
        ) {
            let yarn = move |c: u32, w: u32| if (c * 7 + w * 3 + seed) % 5 < 2 { Yarn::Soft } else { Yarn::Firm };
            let map = if wedge {
                synthetic::with_yarns(synthetic::short_row_wedge(wales + 9, courses.min(4)), yarn)
            } else {
                synthetic::rectangle(wales, courses, yarn)
            };
            let s = NeedleStream::from_map(&map, &kh868(), Placement::Centered).unwrap();
            proptest::prop_assert_eq!(NeedleStream::from_jsonl(&s.to_jsonl()).unwrap(), s);
        }
    }
}
