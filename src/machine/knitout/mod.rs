//! knitout for V-bed machines (the knitout 2 specification, textiles-lab): the program model,
//! a parser and the text writer, the grouping of operations into carriage passes that the
//! Shima DAT writer and decoder share ([`passes`]), a validator of our own ([`validate`]) and
//! the writer of a knitting map as a program a V-bed operator would run ([`writer`]; paper
//! §5.2 for the two-yarn single-jersey jacquard it knits).

pub mod passes;
pub mod validate;
pub mod writer;

pub use passes::{steps, CarriagePass, PresserMode, Step, DEFAULT_STITCH_NUMBER};
pub use validate::{validate, ValidationReport};
pub use writer::{from_map, wale_needle};

use std::fmt::Write as _;

use crate::knitmap::Direction;
use crate::machine::stream::StreamError;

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

    pub fn keyword(self) -> &'static str {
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

    #[error("the knitting map is {map_wales} wales wide but `{machine}` has {bed_needles} needles (knitout needles 2 onwards, with needles 0 and 1 free on the left and one on the right)")]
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

    #[error("{at}: carrier {carrier} has knitted {knits} loop(s) when its yarn-inserting hook must let go ({why}); a yarn needs {min} before the hook is released, or it pulls out")]
    #[diagnostic(help("the yarn piece is too short to hold: join it to its neighbour in the knitting map (one-stroke regions) or widen its first courses"))]
    YarnPieceTooShort {
        carrier: u8,
        knits: u32,
        min: u32,
        why: String,
        at: String,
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
