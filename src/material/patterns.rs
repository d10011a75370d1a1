//! The SJJ pattern library (`config/patterns.toml`): one tile of yarn choices per material level,
//! with the measured (for now: illustrative) stitch size and membrane constants of the fabric it
//! makes, and the floats it creates.
//!
//! A tile is `m × n` (rows = courses, columns = wales, both ≤ [`MAX_TILE_SIZE`]). Row 0 is the
//! first row written in the file and is knitted first; column 0 is the leftmost needle. A row is
//! either a string of `F`/`S` characters (case-insensitive; spaces ignored) or an array of yarn
//! names `"firm"`/`"soft"`.
//!
//! Floats of a tile are computed cyclically along each row (the tile repeats across the course):
//! the float of a yarn is the longest run of stitches knitted with the other yarn, which this yarn
//! passes behind. A row without a yarn at all makes it float across the whole course, so such a
//! tile is unbounded and always fails [`PatternLibrary::validate`].

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{Yarn, MAX_LEVEL};

/// Largest tile dimension (rows or columns) the library accepts (issue 3: m, n ≤ 12).
pub const MAX_TILE_SIZE: usize = 12;

/// Errors of the pattern library.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum PatternError {
    #[error("{source_name}:{line}: cannot read the pattern library: {message}")]
    #[diagnostic(help(
        "the library is TOML with one [[pattern]] table per pattern; see docs/patterns.md"
    ))]
    Toml {
        source_name: String,
        line: usize,
        message: String,
    },

    #[error("{source_name}:{line}: pattern `{pattern}` has an empty tile")]
    #[diagnostic(help("give at least one row with at least one stitch, e.g. tile = [\"FS\"]"))]
    EmptyTile {
        source_name: String,
        line: usize,
        pattern: String,
    },

    #[error(
        "{source_name}:{line}: pattern `{pattern}` has a ragged tile: row {row} has {found} stitches, row 0 has {expected}"
    )]
    #[diagnostic(help("every row of a tile must have the same number of stitches"))]
    RaggedTile {
        source_name: String,
        line: usize,
        pattern: String,
        row: usize,
        expected: usize,
        found: usize,
    },

    #[error(
        "{source_name}:{line}: pattern `{pattern}` tile is {rows} × {cols}, larger than {max} × {max}"
    )]
    #[diagnostic(help("split the design into a smaller repeat; tiles are at most 12 × 12"))]
    TileTooLarge {
        source_name: String,
        line: usize,
        pattern: String,
        rows: usize,
        cols: usize,
        max: usize,
    },

    #[error("{source_name}:{line}: pattern `{pattern}` row {row}: unknown yarn `{yarn}`")]
    #[diagnostic(help(
        "use `F`/`S` characters in a row string, or the names \"firm\" and \"soft\" in a row array"
    ))]
    UnknownYarn {
        source_name: String,
        line: usize,
        pattern: String,
        row: usize,
        yarn: String,
    },

    #[error("{source_name}:{line}: pattern `{pattern}` has level {level}, above the highest level {max}")]
    #[diagnostic(help("material levels are 0 firm, 1 medium, 2 soft"))]
    LevelOutOfRange {
        source_name: String,
        line: usize,
        pattern: String,
        level: u8,
        max: u8,
    },

    #[error("{source_name}:{line}: pattern `{pattern}` uses level {level}, which pattern `{other}` already has")]
    #[diagnostic(help("each material level is realised by exactly one pattern"))]
    DuplicateLevel {
        source_name: String,
        line: usize,
        pattern: String,
        other: String,
        level: u8,
    },

    #[error("{source_name}:{line}: pattern `{pattern}` is defined twice")]
    #[diagnostic(help(
        "pattern names must be unique; override a pattern from design.toml's [patterns] instead"
    ))]
    DuplicateName {
        source_name: String,
        line: usize,
        pattern: String,
    },

    #[error("{source_name}:{line}: pattern `{pattern}`: {field} = {value} is not allowed ({why})")]
    #[diagnostic(help("stitch sizes are ratios to the all-firm stitch (around 1.0); membrane constants are positive"))]
    BadValue {
        source_name: String,
        line: usize,
        pattern: String,
        field: &'static str,
        value: f64,
        why: &'static str,
    },

    #[error(
        "{source_name}:{line}: pattern `{pattern}` declares {yarn} floats of {declared}, but its tile makes {computed}"
    )]
    #[diagnostic(help(
        "fix the `floats` entry (or remove it: floats are computed from the tile)"
    ))]
    FloatMismatch {
        source_name: String,
        line: usize,
        pattern: String,
        yarn: &'static str,
        declared: u32,
        computed: String,
    },

    #[error(
        "{source_name}:{line}: pattern `{pattern}` makes the {yarn} yarn float {float} stitches, over the machine limit of {max_float}"
    )]
    #[diagnostic(help(
        "change the tile so that each row uses both yarns at least every {max_float} stitches (a row without a yarn floats it across the whole course)"
    ))]
    FloatTooLong {
        source_name: String,
        line: usize,
        pattern: String,
        yarn: &'static str,
        float: String,
        max_float: u32,
    },

    #[error("no pattern in {source_name} realises material level {level}")]
    #[diagnostic(help(
        "add a [[pattern]] with `level = {level}` or change the material distribution"
    ))]
    NoPatternForLevel { source_name: String, level: u8 },

    #[error("design override for new pattern `{pattern}` lacks `{field}`")]
    #[diagnostic(help(
        "a [patterns.<name>] table for a name the library does not have must give level, tile, stitch_size and membrane"
    ))]
    IncompleteOverride {
        pattern: String,
        field: &'static str,
    },
}

/// Average stitch size of a pattern relative to the all-firm standard stitch `s_w × s_h`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StitchSize {
    /// s̃_w / s_w: width along the course.
    pub course: f64,
    /// s̃_h / s_h: height along the wale.
    pub wale: f64,
}

/// Homogenised orthotropic membrane constants of a knitted swatch of the pattern.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Membrane {
    /// Stretching modulus along the course, N/m (force per unit width per unit strain).
    pub course_modulus_n_per_m: f64,
    /// Stretching modulus along the wale, N/m.
    pub wale_modulus_n_per_m: f64,
    /// Poisson ratio ν₁₂ (course strain → wale contraction).
    pub poisson_ratio: f64,
    /// In-plane shear modulus, N/m.
    pub shear_modulus_n_per_m: f64,
    /// Fabric thickness in millimetres.
    pub thickness_mm: f64,
    /// Volume density in kg/m³ (areal density = density × thickness).
    pub density_kg_per_m3: f64,
}

/// Membrane constants a design may override one by one.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MembraneOverride {
    pub course_modulus_n_per_m: Option<f64>,
    pub wale_modulus_n_per_m: Option<f64>,
    pub poisson_ratio: Option<f64>,
    pub shear_modulus_n_per_m: Option<f64>,
    pub thickness_mm: Option<f64>,
    pub density_kg_per_m3: Option<f64>,
}

/// Declared float lengths (checked against the tile when given).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeclaredFloats {
    pub firm: Option<u32>,
    pub soft: Option<u32>,
}

/// One tile row as written in TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TileRow {
    /// `"FSFS"`.
    Chars(String),
    /// `["firm", "soft"]`.
    Names(Vec<String>),
}

/// A pattern as written in the library (all fields given).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct PatternDef {
    name: toml::Spanned<String>,
    level: u8,
    #[serde(default)]
    description: String,
    tile: Vec<TileRow>,
    stitch_size: StitchSize,
    membrane: Membrane,
    #[serde(default)]
    floats: DeclaredFloats,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct LibraryFile {
    #[serde(default, rename = "pattern")]
    patterns: Vec<PatternDef>,
}

/// `[patterns.<name>]` of a design: fields replace the library's; a new name needs all of
/// level, tile, stitch_size and membrane.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatternOverride {
    pub level: Option<u8>,
    pub description: Option<String>,
    pub tile: Option<Vec<TileRow>>,
    pub stitch_size: Option<StitchSize>,
    pub membrane: Option<MembraneOverride>,
    pub floats: Option<DeclaredFloats>,
}

/// The floats a tile creates for each yarn: `None` means unbounded (a row lacks that yarn).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TileFloats {
    pub firm: Option<u32>,
    pub soft: Option<u32>,
}

impl TileFloats {
    pub fn of(&self, yarn: Yarn) -> Option<u32> {
        match yarn {
            Yarn::Firm => self.firm,
            Yarn::Soft => self.soft,
        }
    }
}

/// One validated SJJ pattern.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pattern {
    pub name: String,
    pub level: u8,
    pub description: String,
    /// `tile[row][column]`, rows along the wale (courses), columns along the course (wales).
    pub tile: Vec<Vec<Yarn>>,
    pub stitch_size: StitchSize,
    pub membrane: Membrane,
    /// Floats computed from the tile.
    pub floats: TileFloats,
    /// Line of the definition (for messages), 0 for a pattern defined by an override.
    #[serde(skip)]
    pub line: usize,
}

impl Pattern {
    /// m: number of rows.
    pub fn rows(&self) -> usize {
        self.tile.len()
    }

    /// n: number of columns.
    pub fn cols(&self) -> usize {
        self.tile.first().map_or(0, Vec::len)
    }

    /// The yarn at pattern coordinate (row, column), both taken modulo the tile size.
    pub fn yarn_at(&self, row: u32, col: u32) -> Yarn {
        let m = self.rows();
        let n = self.cols();
        // Invariant: a Pattern is only built from a non-empty rectangular tile.
        self.tile[row as usize % m][col as usize % n]
    }
}

/// The pattern library: patterns ordered by level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PatternLibrary {
    pub source_name: String,
    pub patterns: Vec<Pattern>,
}

/// The library shipped in `config/patterns.toml`.
pub const BUNDLED_LIBRARY: &str = include_str!("../../config/patterns.toml");

fn line_of(text: &str, offset: usize) -> usize {
    1 + text
        .as_bytes()
        .iter()
        .take(offset)
        .filter(|&&b| b == b'\n')
        .count()
}

/// Where a pattern was defined, for messages.
struct Origin<'a> {
    source_name: &'a str,
    line: usize,
    pattern: &'a str,
}

impl Origin<'_> {
    fn bad_value(&self, field: &'static str, value: f64, why: &'static str) -> PatternError {
        PatternError::BadValue {
            source_name: self.source_name.to_string(),
            line: self.line,
            pattern: self.pattern.to_string(),
            field,
            value,
            why,
        }
    }
}

fn parse_tile(rows: &[TileRow], at: &Origin<'_>) -> Result<Vec<Vec<Yarn>>, PatternError> {
    let unknown = |row: usize, yarn: String| PatternError::UnknownYarn {
        source_name: at.source_name.to_string(),
        line: at.line,
        pattern: at.pattern.to_string(),
        row,
        yarn,
    };
    let mut tile = Vec::with_capacity(rows.len());
    for (r, row) in rows.iter().enumerate() {
        let yarns = match row {
            TileRow::Chars(text) => text
                .chars()
                .filter(|c| !c.is_whitespace())
                .map(|c| match c.to_ascii_uppercase() {
                    'F' => Ok(Yarn::Firm),
                    'S' => Ok(Yarn::Soft),
                    _ => Err(unknown(r, c.to_string())),
                })
                .collect::<Result<Vec<_>, _>>()?,
            TileRow::Names(names) => names
                .iter()
                .map(|name| match name.to_ascii_lowercase().as_str() {
                    "firm" | "f" => Ok(Yarn::Firm),
                    "soft" | "s" => Ok(Yarn::Soft),
                    _ => Err(unknown(r, name.clone())),
                })
                .collect::<Result<Vec<_>, _>>()?,
        };
        tile.push(yarns);
    }
    let cols = tile.first().map_or(0, Vec::len);
    if tile.is_empty() || cols == 0 {
        return Err(PatternError::EmptyTile {
            source_name: at.source_name.to_string(),
            line: at.line,
            pattern: at.pattern.to_string(),
        });
    }
    if let Some((row, found)) = tile
        .iter()
        .enumerate()
        .find(|(_, r)| r.len() != cols)
        .map(|(i, r)| (i, r.len()))
    {
        return Err(PatternError::RaggedTile {
            source_name: at.source_name.to_string(),
            line: at.line,
            pattern: at.pattern.to_string(),
            row,
            expected: cols,
            found,
        });
    }
    if tile.len() > MAX_TILE_SIZE || cols > MAX_TILE_SIZE {
        return Err(PatternError::TileTooLarge {
            source_name: at.source_name.to_string(),
            line: at.line,
            pattern: at.pattern.to_string(),
            rows: tile.len(),
            cols,
            max: MAX_TILE_SIZE,
        });
    }
    Ok(tile)
}

/// The longest cyclic run of stitches in any row not knitted with `yarn`; `None` if some row
/// lacks `yarn` entirely (it would float across the whole course).
pub fn tile_float(tile: &[Vec<Yarn>], yarn: Yarn) -> Option<u32> {
    let mut longest = 0u32;
    for row in tile {
        let n = row.len();
        let start = row.iter().position(|&y| y == yarn)?;
        // Walk once around the cycle starting at a stitch of `yarn`, so runs wrapping the tile
        // edge are measured whole.
        let mut run = 0u32;
        for k in 1..=n {
            if row[(start + k) % n] == yarn {
                longest = longest.max(run);
                run = 0;
            } else {
                run += 1;
            }
        }
    }
    Some(longest)
}

fn check_positive(at: &Origin<'_>, field: &'static str, value: f64) -> Result<(), PatternError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(at.bad_value(field, value, "must be a positive number"))
    }
}

fn check_values(
    at: &Origin<'_>,
    size: &StitchSize,
    membrane: &Membrane,
) -> Result<(), PatternError> {
    for (field, value) in [
        ("stitch_size.course", size.course),
        ("stitch_size.wale", size.wale),
    ] {
        if !(value.is_finite() && (0.2..=5.0).contains(&value)) {
            return Err(at.bad_value(field, value, "a relative stitch size lies in 0.2..=5"));
        }
    }
    check_positive(
        at,
        "membrane.course_modulus_n_per_m",
        membrane.course_modulus_n_per_m,
    )?;
    check_positive(
        at,
        "membrane.wale_modulus_n_per_m",
        membrane.wale_modulus_n_per_m,
    )?;
    check_positive(
        at,
        "membrane.shear_modulus_n_per_m",
        membrane.shear_modulus_n_per_m,
    )?;
    check_positive(at, "membrane.thickness_mm", membrane.thickness_mm)?;
    check_positive(at, "membrane.density_kg_per_m3", membrane.density_kg_per_m3)?;
    let nu = membrane.poisson_ratio;
    if !(nu.is_finite() && (0.0..1.0).contains(&nu)) {
        return Err(at.bad_value("membrane.poisson_ratio", nu, "must lie in 0 ≤ ν < 1"));
    }
    Ok(())
}

fn float_text(float: Option<u32>) -> String {
    float.map_or_else(
        || "unbounded (a row lacks the yarn)".to_string(),
        |f| f.to_string(),
    )
}

#[allow(clippy::too_many_arguments)]
fn build_pattern(
    source_name: &str,
    line: usize,
    name: &str,
    level: u8,
    description: String,
    rows: &[TileRow],
    stitch_size: StitchSize,
    membrane: Membrane,
    declared: DeclaredFloats,
) -> Result<Pattern, PatternError> {
    let at = Origin {
        source_name,
        line,
        pattern: name,
    };
    if level > MAX_LEVEL {
        return Err(PatternError::LevelOutOfRange {
            source_name: source_name.to_string(),
            line,
            pattern: name.to_string(),
            level,
            max: MAX_LEVEL,
        });
    }
    let tile = parse_tile(rows, &at)?;
    check_values(&at, &stitch_size, &membrane)?;
    let floats = TileFloats {
        firm: tile_float(&tile, Yarn::Firm),
        soft: tile_float(&tile, Yarn::Soft),
    };
    for (yarn, declared) in [(Yarn::Firm, declared.firm), (Yarn::Soft, declared.soft)] {
        if let Some(declared) = declared {
            if floats.of(yarn) != Some(declared) {
                return Err(PatternError::FloatMismatch {
                    source_name: source_name.to_string(),
                    line,
                    pattern: name.to_string(),
                    yarn: yarn.name(),
                    declared,
                    computed: float_text(floats.of(yarn)),
                });
            }
        }
    }
    Ok(Pattern {
        name: name.to_string(),
        level,
        description,
        tile,
        stitch_size,
        membrane,
        floats,
        line,
    })
}

impl PatternLibrary {
    /// The library bundled with knitd (`config/patterns.toml`).
    pub fn bundled() -> Result<PatternLibrary, PatternError> {
        PatternLibrary::from_toml_str(BUNDLED_LIBRARY, "config/patterns.toml")
    }

    /// Parses a library and checks its structure (tiles, yarn names, values, unique names and
    /// levels, declared floats). Machine limits are checked by [`PatternLibrary::validate`].
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<PatternLibrary, PatternError> {
        let file: LibraryFile = toml::from_str(text).map_err(|e| PatternError::Toml {
            source_name: source_name.to_string(),
            line: e.span().map_or(0, |s| line_of(text, s.start)),
            message: e.message().to_string(),
        })?;
        let mut patterns = Vec::with_capacity(file.patterns.len());
        for def in file.patterns {
            let line = line_of(text, def.name.span().start);
            let pattern = build_pattern(
                source_name,
                line,
                def.name.get_ref(),
                def.level,
                def.description,
                &def.tile,
                def.stitch_size,
                def.membrane,
                def.floats,
            )?;
            patterns.push(pattern);
        }
        PatternLibrary::assemble(source_name, patterns)
    }

    /// Checks uniqueness of names and levels and orders the patterns by level.
    fn assemble(
        source_name: &str,
        mut patterns: Vec<Pattern>,
    ) -> Result<PatternLibrary, PatternError> {
        for (k, p) in patterns.iter().enumerate() {
            if let Some(other) = patterns[..k].iter().find(|o| o.name == p.name) {
                let _ = other;
                return Err(PatternError::DuplicateName {
                    source_name: source_name.to_string(),
                    line: p.line,
                    pattern: p.name.clone(),
                });
            }
            if let Some(other) = patterns[..k].iter().find(|o| o.level == p.level) {
                return Err(PatternError::DuplicateLevel {
                    source_name: source_name.to_string(),
                    line: p.line,
                    pattern: p.name.clone(),
                    other: other.name.clone(),
                    level: p.level,
                });
            }
        }
        patterns.sort_by_key(|p| p.level);
        Ok(PatternLibrary {
            source_name: source_name.to_string(),
            patterns,
        })
    }

    /// Rejects patterns whose floats exceed the machine's limit (`MachineProfile::max_float`).
    pub fn validate(&self, max_float: u32) -> Result<(), PatternError> {
        for p in &self.patterns {
            for yarn in [Yarn::Firm, Yarn::Soft] {
                let float = p.floats.of(yarn);
                if float.is_none_or(|f| f > max_float) {
                    return Err(PatternError::FloatTooLong {
                        source_name: self.source_name.clone(),
                        line: p.line,
                        pattern: p.name.clone(),
                        yarn: yarn.name(),
                        float: float_text(float),
                        max_float,
                    });
                }
            }
        }
        Ok(())
    }

    /// The pattern realising `level`.
    pub fn for_level(&self, level: u8) -> Result<&Pattern, PatternError> {
        self.patterns
            .iter()
            .find(|p| p.level == level)
            .ok_or_else(|| PatternError::NoPatternForLevel {
                source_name: self.source_name.clone(),
                level,
            })
    }

    /// Checks that every level used (e.g. by a material distribution) has a pattern.
    pub fn require_levels(&self, levels: &[u8]) -> Result<(), PatternError> {
        let mut seen = [false; 256];
        for &l in levels {
            if !seen[l as usize] {
                seen[l as usize] = true;
                self.for_level(l)?;
            }
        }
        Ok(())
    }

    /// The pattern named `name`.
    pub fn get(&self, name: &str) -> Option<&Pattern> {
        self.patterns.iter().find(|p| p.name == name)
    }

    /// Relative stitch size (s̃_w/s_w, s̃_h/s_h) indexed by level (levels without a pattern get
    /// `None`).
    pub fn stitch_sizes_by_level(&self) -> Vec<Option<StitchSize>> {
        let mut out = vec![None; MAX_LEVEL as usize + 1];
        for p in &self.patterns {
            if let Some(slot) = out.get_mut(p.level as usize) {
                *slot = Some(p.stitch_size);
            }
        }
        out
    }

    /// The library with a design's `[patterns]` table merged over it: fields given replace the
    /// library's, new names add patterns. The result is checked like a parsed library.
    pub fn with_overrides(
        &self,
        overrides: &BTreeMap<String, PatternOverride>,
        source_name: &str,
    ) -> Result<PatternLibrary, PatternError> {
        let mut patterns = self.patterns.clone();
        for (name, o) in overrides {
            let base = patterns.iter().position(|p| &p.name == name);
            let missing = |field| PatternError::IncompleteOverride {
                pattern: name.clone(),
                field,
            };
            let merged = match base {
                Some(k) => {
                    let b = &patterns[k];
                    let m = o.membrane.unwrap_or_default();
                    let membrane = Membrane {
                        course_modulus_n_per_m: m
                            .course_modulus_n_per_m
                            .unwrap_or(b.membrane.course_modulus_n_per_m),
                        wale_modulus_n_per_m: m
                            .wale_modulus_n_per_m
                            .unwrap_or(b.membrane.wale_modulus_n_per_m),
                        poisson_ratio: m.poisson_ratio.unwrap_or(b.membrane.poisson_ratio),
                        shear_modulus_n_per_m: m
                            .shear_modulus_n_per_m
                            .unwrap_or(b.membrane.shear_modulus_n_per_m),
                        thickness_mm: m.thickness_mm.unwrap_or(b.membrane.thickness_mm),
                        density_kg_per_m3: m
                            .density_kg_per_m3
                            .unwrap_or(b.membrane.density_kg_per_m3),
                    };
                    let rows = o.tile.clone().unwrap_or_else(|| tile_rows(&b.tile));
                    build_pattern(
                        source_name,
                        0,
                        name,
                        o.level.unwrap_or(b.level),
                        o.description
                            .clone()
                            .unwrap_or_else(|| b.description.clone()),
                        &rows,
                        o.stitch_size.unwrap_or(b.stitch_size),
                        membrane,
                        o.floats.unwrap_or_default(),
                    )?
                }
                None => {
                    let m = o.membrane.ok_or_else(|| missing("membrane"))?;
                    let membrane = Membrane {
                        course_modulus_n_per_m: m
                            .course_modulus_n_per_m
                            .ok_or_else(|| missing("membrane.course_modulus_n_per_m"))?,
                        wale_modulus_n_per_m: m
                            .wale_modulus_n_per_m
                            .ok_or_else(|| missing("membrane.wale_modulus_n_per_m"))?,
                        poisson_ratio: m
                            .poisson_ratio
                            .ok_or_else(|| missing("membrane.poisson_ratio"))?,
                        shear_modulus_n_per_m: m
                            .shear_modulus_n_per_m
                            .ok_or_else(|| missing("membrane.shear_modulus_n_per_m"))?,
                        thickness_mm: m
                            .thickness_mm
                            .ok_or_else(|| missing("membrane.thickness_mm"))?,
                        density_kg_per_m3: m
                            .density_kg_per_m3
                            .ok_or_else(|| missing("membrane.density_kg_per_m3"))?,
                    };
                    build_pattern(
                        source_name,
                        0,
                        name,
                        o.level.ok_or_else(|| missing("level"))?,
                        o.description.clone().unwrap_or_default(),
                        o.tile.as_deref().ok_or_else(|| missing("tile"))?,
                        o.stitch_size.ok_or_else(|| missing("stitch_size"))?,
                        membrane,
                        o.floats.unwrap_or_default(),
                    )?
                }
            };
            match base {
                Some(k) => patterns[k] = merged,
                None => patterns.push(merged),
            }
        }
        PatternLibrary::assemble(source_name, patterns)
    }
}

/// A tile written back as `F`/`S` rows (so an override can keep the library's tile).
fn tile_rows(tile: &[Vec<Yarn>]) -> Vec<TileRow> {
    tile.iter()
        .map(|row| {
            TileRow::Chars(
                row.iter()
                    .map(|y| match y {
                        Yarn::Firm => 'F',
                        Yarn::Soft => 'S',
                    })
                    .collect(),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const ONE: &str = r#"
[[pattern]]
name = "X"
level = 0
tile = ["FFS", "FSF"]
stitch_size = { course = 1.0, wale = 1.0 }
membrane = { course_modulus_n_per_m = 100.0, wale_modulus_n_per_m = 200.0, poisson_ratio = 0.3, shear_modulus_n_per_m = 20.0, thickness_mm = 1.0, density_kg_per_m3 = 250.0 }
"#;

    fn with_tile(tile: &str) -> String {
        ONE.replace(r#"tile = ["FFS", "FSF"]"#, &format!("tile = {tile}"))
    }

    #[test]
    fn bundled_library_parses_and_fits_the_shima_limit() {
        let lib = PatternLibrary::bundled().unwrap();
        assert!(lib.patterns.len() >= 3);
        for level in 0..=MAX_LEVEL {
            lib.for_level(level).unwrap();
        }
        lib.validate(11).unwrap();
    }

    #[test]
    fn floats_are_cyclic_along_rows() {
        let lib = PatternLibrary::from_toml_str(ONE, "t").unwrap();
        let p = &lib.patterns[0];
        // Row "FFS" repeated: soft floats over "FF" (2), firm over "S" (1); "FSF" cyclic gives
        // firm run "FF" across the tile edge, so soft floats 2 there too.
        assert_eq!(p.floats.soft, Some(2));
        assert_eq!(p.floats.firm, Some(1));
        assert_eq!(p.yarn_at(3, 4), Yarn::Soft);
        assert_eq!(p.yarn_at(3, 5), Yarn::Firm);
        assert_eq!(
            tile_float(&[vec![Yarn::Firm, Yarn::Firm]], Yarn::Soft),
            None
        );
    }

    #[test]
    fn names_rows_are_accepted() {
        let text = with_tile(r#"[["firm", "soft"], ["Soft", "firm"]]"#);
        let lib = PatternLibrary::from_toml_str(&text, "t").unwrap();
        assert_eq!(lib.patterns[0].tile[1], vec![Yarn::Soft, Yarn::Firm]);
    }

    #[test]
    fn structural_errors_are_reported_with_lines() {
        let err = PatternLibrary::from_toml_str(&with_tile("[]"), "t").unwrap_err();
        assert!(
            matches!(err, PatternError::EmptyTile { line: 3, .. }),
            "{err}"
        );
        let err = PatternLibrary::from_toml_str(&with_tile(r#"["FS", "FSF"]"#), "t").unwrap_err();
        assert!(
            matches!(
                err,
                PatternError::RaggedTile {
                    row: 1,
                    expected: 2,
                    found: 3,
                    ..
                }
            ),
            "{err}"
        );
        let err = PatternLibrary::from_toml_str(&with_tile(r#"["FX"]"#), "t").unwrap_err();
        assert!(matches!(err, PatternError::UnknownYarn { ref yarn, .. } if yarn == "X"));
        let err =
            PatternLibrary::from_toml_str(&with_tile(r#"[["firm", "wool"]]"#), "t").unwrap_err();
        assert!(matches!(err, PatternError::UnknownYarn { ref yarn, .. } if yarn == "wool"));
        let big = format!("[\"{}\"]", "FS".repeat(7));
        let err = PatternLibrary::from_toml_str(&with_tile(&big), "t").unwrap_err();
        assert!(matches!(err, PatternError::TileTooLarge { cols: 14, .. }));
        let err = PatternLibrary::from_toml_str("[[pattern]]\nname = 3", "t").unwrap_err();
        assert!(matches!(err, PatternError::Toml { line: 2, .. }), "{err}");
        let err =
            PatternLibrary::from_toml_str(&ONE.replace("level = 0", "level = 3"), "t").unwrap_err();
        assert!(matches!(
            err,
            PatternError::LevelOutOfRange { level: 3, .. }
        ));
        let err = PatternLibrary::from_toml_str(
            &ONE.replace("poisson_ratio = 0.3", "poisson_ratio = 1.5"),
            "t",
        )
        .unwrap_err();
        assert!(matches!(
            err,
            PatternError::BadValue {
                field: "membrane.poisson_ratio",
                ..
            }
        ));
    }

    #[test]
    fn duplicates_and_declared_floats_are_checked() {
        let two = format!("{ONE}\n{}", ONE.replace("name = \"X\"", "name = \"Y\""));
        let err = PatternLibrary::from_toml_str(&two, "t").unwrap_err();
        assert!(
            matches!(err, PatternError::DuplicateLevel { level: 0, .. }),
            "{err}"
        );
        let twice = format!("{ONE}\n{}", ONE.replace("level = 0", "level = 1"));
        let err = PatternLibrary::from_toml_str(&twice, "t").unwrap_err();
        assert!(matches!(err, PatternError::DuplicateName { .. }), "{err}");
        let declared = format!("{ONE}floats = {{ soft = 3 }}\n");
        let err = PatternLibrary::from_toml_str(&declared, "t").unwrap_err();
        assert!(
            matches!(err, PatternError::FloatMismatch { declared: 3, .. }),
            "{err}"
        );
        let declared = format!("{ONE}floats = {{ soft = 2, firm = 1 }}\n");
        PatternLibrary::from_toml_str(&declared, "t").unwrap();
    }

    #[test]
    fn validate_rejects_long_and_unbounded_floats() {
        let long = with_tile(&format!("[\"S{}\"]", "F".repeat(11)));
        let lib = PatternLibrary::from_toml_str(&long, "t").unwrap();
        lib.validate(11).unwrap();
        let err = lib.validate(10).unwrap_err();
        assert!(matches!(
            err,
            PatternError::FloatTooLong {
                yarn: "soft",
                max_float: 10,
                ..
            }
        ));
        let lib = PatternLibrary::from_toml_str(&with_tile(r#"["FS", "FF"]"#), "t").unwrap();
        let err = lib.validate(11).unwrap_err();
        assert!(err.to_string().contains("unbounded"), "{err}");
    }

    #[test]
    fn levels_without_a_pattern_are_rejected() {
        let lib = PatternLibrary::from_toml_str(ONE, "t").unwrap();
        lib.require_levels(&[0, 0]).unwrap();
        let err = lib.require_levels(&[0, 2]).unwrap_err();
        assert!(matches!(
            err,
            PatternError::NoPatternForLevel { level: 2, .. }
        ));
    }

    #[test]
    fn overrides_replace_fields_and_add_patterns() {
        let lib = PatternLibrary::from_toml_str(ONE, "t").unwrap();
        let mut o = BTreeMap::new();
        o.insert(
            "X".to_string(),
            PatternOverride {
                stitch_size: Some(StitchSize {
                    course: 0.9,
                    wale: 1.1,
                }),
                membrane: Some(MembraneOverride {
                    poisson_ratio: Some(0.4),
                    ..Default::default()
                }),
                ..Default::default()
            },
        );
        let merged = lib.with_overrides(&o, "design.toml").unwrap();
        let x = merged.get("X").unwrap();
        assert_eq!(x.stitch_size.course, 0.9);
        assert_eq!(x.membrane.poisson_ratio, 0.4);
        assert_eq!(x.membrane.course_modulus_n_per_m, 100.0);
        assert_eq!(x.tile, lib.patterns[0].tile);

        let mut o = BTreeMap::new();
        o.insert(
            "Z".to_string(),
            PatternOverride {
                level: Some(2),
                tile: Some(vec![TileRow::Chars("SF".into())]),
                ..Default::default()
            },
        );
        let err = lib.with_overrides(&o, "design.toml").unwrap_err();
        assert!(matches!(err, PatternError::IncompleteOverride { .. }));
        let full: BTreeMap<String, PatternOverride> = toml::from_str(
            r#"
[Z]
level = 2
tile = ["SF"]
stitch_size = { course = 0.8, wale = 1.1 }
membrane = { course_modulus_n_per_m = 50.0, wale_modulus_n_per_m = 90.0, poisson_ratio = 0.3, shear_modulus_n_per_m = 9.0, thickness_mm = 1.2, density_kg_per_m3 = 300.0 }
"#,
        )
        .unwrap();
        let merged = lib.with_overrides(&full, "design.toml").unwrap();
        assert_eq!(merged.for_level(2).unwrap().name, "Z");
    }
}
