//! Shima Seiki DAT (KnitPaint "old format") writer and reader.
//!
//! - [`container`]: the file — header, palette, per-row run-length encoding — to and from a
//!   [`DatImage`] of colour indices;
//! - [`palette`]: the palette knitd ships (KnitPaint's standard palette is not public);
//! - [`layout`]: where needles, option bars and settings sit in the picture;
//! - [`writer`]: a knitout program to a DAT picture (opening courses, one course per carriage
//!   pass with option bars both sides and stopping marks, closing courses, width line);
//! - [`decode`]: a DAT picture back to courses and to the knitout carriage passes they came
//!   from.

pub mod container;
pub mod decode;
pub mod layout;
pub mod palette;
pub mod writer;

pub use container::DatImage;
pub use decode::{decode_courses, program_steps, DatCourse};
pub use writer::{dat_image, write_dat};

/// Errors of writing, reading and decoding DAT files.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum DatError {
    #[error(transparent)]
    #[diagnostic(transparent)]
    Knitout(#[from] crate::machine::knitout::KnitoutError),

    #[error("the program needs {width} pixels across (needles up to {max_needle}); a DAT row holds at most 65535")]
    #[diagnostic(help("the knitting map is far too wide for any V-bed; check its wale count"))]
    TooWide { width: usize, max_needle: i32 },

    #[error("the program has {height} courses; a DAT holds at most 65535 rows")]
    #[diagnostic(help("split the garment into several programs"))]
    TooTall { height: usize },

    #[error("needle {needle} is left of needle 1: a DAT keeps slot 0 for the stopping mark left of a course")]
    #[diagnostic(help(
        "knitd's programs put wale w on needle w+2 (needle 1 for kicks at the left edge); renumber the program from needle 1"
    ))]
    NegativeNeedle { needle: i32 },

    #[error("pass {pass}: carriers {carriers:?} cannot be written as one R3 code")]
    #[diagnostic(help(
        "several carriers in one pass must each be 1..9 (their digits are joined)"
    ))]
    CarrierCode { pass: usize, carriers: Vec<u8> },

    #[error("pass {pass}: `{op}` is not followed by a pass of carrier {carrier}")]
    #[diagnostic(help("a DAT marks yarn-in on the carrier's first course: put the carrier's first pass right after `{op}`"))]
    DanglingYarnIn {
        pass: usize,
        op: &'static str,
        carrier: u8,
    },

    #[error(
        "pass {pass}: carrier {carrier} comes in on the yarn-inserting hook with a rightward pass"
    )]
    #[diagnostic(help(
        "the hook must start leftward: make the carrier's first pass after `inhook` go leftward"
    ))]
    InhookRightward { pass: usize, carrier: u8 },

    #[error("pass {pass}: `releasehook {carrier}` but carrier {carrier} is not on the yarn-inserting hook")]
    #[diagnostic(help("release the hook once, after the `inhook` carrier has knitted"))]
    ReleaseWithoutHook { pass: usize, carrier: u8 },

    #[error("pass {pass}: `{op} {carrier}` before carrier {carrier} has acted on any needle")]
    #[diagnostic(help(
        "a DAT places yarn courses at the carrier's last needle: knit with the carrier first"
    ))]
    YarnWithoutPosition {
        pass: usize,
        op: &'static str,
        carrier: u8,
    },

    #[error("DAT file is {len} bytes, shorter than its {need}-byte header and palette")]
    #[diagnostic(help("the file is truncated or not a KnitPaint DAT"))]
    TooShort { len: usize, need: usize },

    #[error("DAT header at offset {offset:#05x}: found {found}, expected {expected}")]
    #[diagnostic(help("not a KnitPaint old-format DAT (magic 1000 at 0x008 and 0x010)"))]
    BadHeader {
        offset: usize,
        found: u16,
        expected: u16,
    },

    #[error("DAT pixel data at offset {offset:#x}: {reason}")]
    #[diagnostic(help(
        "the run-length data is damaged: runs are (colour, 1..=255) pairs that never cross a row"
    ))]
    BadRuns { offset: usize, reason: String },

    #[error("DAT row {row}: {reason}")]
    #[diagnostic(help(
        "this course does not follow knitd's DAT layout (docs/machine-outputs.md)"
    ))]
    BadCourse { row: usize, reason: String },
}
