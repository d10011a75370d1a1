//! Design bundles: a folder with a `design.toml` and the files it names; loading and validation.
//!
//! Loading is the edge where user files enter the pipeline, so everything is checked here and
//! every rejection is one sentence naming the file and the place (see [`DesignError`]). What comes
//! out, a [`Design`], is plain data the pure pipeline stages can trust.

mod body;
pub mod elastic;
mod error;
pub mod material;
mod options;
mod paths;
mod source;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use error::DesignError;
pub use options::{BadOption, CompensateOptions, Placement, SeamMode};
pub use paths::{read_design_file, resolve_in_bundle, MAX_DESIGN_FILE_BYTES};
pub use source::FieldSource;

/// Largest `design.toml` (a real one is a few kilobytes).
pub const MAX_DESIGN_TOML_BYTES: u64 = 1024 * 1024;

use crate::material::PatternOverride;
use crate::mesh::seam::Seam;
use crate::mesh::TriMesh;
use elastic::{ElasticDesign, ElasticFile};
use material::MaterialSpec;

/// The file name of a design's description inside its bundle.
pub const DESIGN_FILE: &str = "design.toml";

/// A loaded, validated design.
#[derive(Debug, Clone)]
pub struct Design {
    pub name: String,
    /// The bundle folder the design was loaded from.
    pub dir: PathBuf,
    /// The surface that is knitted: the garment as given, opened along its seams (`[garment]
    /// cut`) when it is a tube. A topological disk.
    pub garment: TriMesh,
    /// The garment as worn (a tube keeps its seam closed): what the body simulation dresses.
    /// Same triangles as `garment` in the same order; `garment` only has more vertices.
    pub worn: TriMesh,
    /// For each vertex of `garment`, its vertex in `worn`.
    pub worn_vertex: Vec<u32>,
    /// The seams `garment` was opened along (empty for a garment that is already a disk).
    pub seams: Vec<Seam>,
    /// `[elastic]`: the body motion the material levels are designed for.
    pub elastic: Option<ElasticDesign>,
    pub knitting: KnittingSettings,
    pub material: MaterialSpec,
    /// `[patterns]`: overrides merged over the pattern library (see `docs/patterns.md`).
    pub pattern_overrides: BTreeMap<String, PatternOverride>,
    pub tiling: TilingSettings,
    /// `[compensation]`: whether to build the inverse geometry, and its iteration limits.
    pub compensation: CompensateOptions,
    pub machine: MachineSettings,
}

/// `[tiling]` of `design.toml`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TilingSettings {
    /// `"mst"` (seams along a minimal spanning tree, the default) or `"bfs"` (plain flooding).
    #[serde(default)]
    pub seams: SeamMode,
    /// Tie the floating yarn in at the middle of every float longer than the machine allows.
    #[serde(default)]
    pub break_long_floats: bool,
    /// Draw the tiling's seams on `knitting_map.png` (and list the seam edges in `report.json`).
    #[serde(default)]
    pub show_seams: bool,
}

/// `[knitting]` of `design.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnittingSettings {
    /// s_w: spacing of the wale curves (course direction), mm.
    pub stitch_width_mm: f64,
    /// s_h: sample length along a wale curve (wale direction), mm.
    pub stitch_height_mm: f64,
    /// Where the geodesic field starts.
    pub source: FieldSource,
    /// Spread short-row apexes apart (paper §4.3). On by default.
    #[serde(default = "yes")]
    pub apex_diffusion: bool,
}

fn yes() -> bool {
    true
}

/// `[machine]` of `design.toml`: which outputs to make and how to place the map on the bed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineSettings {
    /// Outputs to write: a Brother profile name (e.g. `"kh868"`) for a needle stream,
    /// `"shima-dat"` for a DAT file, `"knitout"` for a knitout program.
    #[serde(default = "default_targets")]
    pub targets: Vec<String>,
    /// Where wale 0 sits on a Brother bed: `"centered"` or `{ needle = k }`.
    #[serde(default)]
    pub placement: Placement,
    /// V-bed profile used for knitout and DAT.
    #[serde(default = "default_vbed")]
    pub vbed: String,
}

impl Default for MachineSettings {
    fn default() -> Self {
        MachineSettings {
            targets: default_targets(),
            placement: Placement::default(),
            vbed: default_vbed(),
        }
    }
}

fn default_targets() -> Vec<String> {
    vec![
        "kh868".to_string(),
        "knitout".to_string(),
        "shima-dat".to_string(),
    ]
}

fn default_vbed() -> String {
    "shima-svr093".to_string()
}

/// The raw `design.toml`, before the garment is built and the values are checked.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DesignFile {
    name: String,
    #[serde(default)]
    #[allow(dead_code)] // documented, free text for people
    description: Option<String>,
    garment: toml::Table,
    knitting: KnittingSettings,
    #[serde(default)]
    material: MaterialSpec,
    #[serde(default)]
    patterns: BTreeMap<String, PatternOverride>,
    #[serde(default)]
    tiling: TilingSettings,
    #[serde(default)]
    compensation: CompensateOptions,
    #[serde(default)]
    machine: MachineSettings,
    #[serde(default)]
    elastic: Option<ElasticFile>,
}

/// Loads a design from its bundle folder or from the path of its `design.toml`.
pub fn load(path: &Path) -> Result<Design, DesignError> {
    let (dir, toml_path) = if path.is_dir() {
        (path.to_path_buf(), path.join(DESIGN_FILE))
    } else {
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        (dir, path.to_path_buf())
    };
    // design.toml obeys the bundle rule like every file it names: a symlink may not lead
    // out of the folder.
    let toml_name = toml_path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or(DESIGN_FILE);
    resolve_in_bundle(&toml_path, &dir, "design", toml_name)?;
    let text = read_design_file(&toml_path, MAX_DESIGN_TOML_BYTES)?;
    let file: DesignFile = parse_toml(&toml_path, &text)?;
    check_name(&toml_path, &file.name)?;
    let builtin = match &file.elastic {
        Some(e) => {
            e.check_values(&toml_path)?;
            e.builtin_body(&toml_path)?
                .map(|body| (body, e.fit_offset_mm()))
        }
        None => None,
    };
    let built = garment::build(
        &toml_path,
        &dir,
        &file.garment,
        builtin.as_ref().map(|(b, o)| (b, *o)),
    )?;
    let garment = built.opened.mesh;
    validate::stitch_sizes(&toml_path, &garment, &file.knitting)?;
    validate::source_on_surface(&toml_path, &garment, &file.knitting.source)?;
    validate::material(&toml_path, &garment, &file.material)?;
    validate::targets(&toml_path, &file.machine)?;
    validate::compensation(&toml_path, &file.compensation)?;
    let elastic = file
        .elastic
        .as_ref()
        .map(|e| e.build(&toml_path, &dir, &built.worn, &file.material))
        .transpose()?;
    Ok(Design {
        name: file.name,
        dir,
        garment,
        worn: built.worn,
        worn_vertex: built.opened.origin,
        seams: built.opened.seams,
        elastic,
        knitting: file.knitting,
        material: file.material,
        pattern_overrides: file.patterns,
        tiling: file.tiling,
        compensation: file.compensation,
        machine: file.machine,
    })
}

/// Parses TOML into `T`, turning errors into a [`DesignError::Toml`] with line and column.
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(
    path: &Path,
    text: &str,
) -> Result<T, DesignError> {
    toml::from_str(text).map_err(|e: toml::de::Error| {
        let (line, column) = e
            .span()
            .map(|span| line_column(text, span.start))
            .unwrap_or((1, 1));
        DesignError::Toml {
            path: path.to_path_buf(),
            line,
            column,
            message: e.message().to_string(),
        }
    })
}

/// 1-based line and column of byte offset `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// Design names become folder and file names in the daemon: keep them portable.
fn check_name(path: &Path, name: &str) -> Result<(), DesignError> {
    let portable = !name.is_empty()
        && name.len() <= 64
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if portable {
        Ok(())
    } else {
        Err(DesignError::InvalidValue {
            path: path.to_path_buf(),
            key: "name".into(),
            problem: format!("{name:?}, which is not a portable name"),
            help: "use 1 to 64 letters, digits, '-', '_' or '.', not starting with '.'".into(),
        })
    }
}

mod garment;
mod validate;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_column_counts_from_one() {
        let text = "a = 1\nb = = 2\n";
        assert_eq!(line_column(text, 0), (1, 1));
        assert_eq!(line_column(text, 10), (2, 5));
    }

    #[test]
    fn toml_errors_name_the_line() {
        let path = Path::new("x/design.toml");
        let err = parse_toml::<DesignFile>(path, "name = \"a\"\n[garment\n").unwrap_err();
        match err {
            DesignError::Toml { line, .. } => assert_eq!(line, 2),
            other => panic!("unexpected {other}"),
        }
    }

    #[test]
    fn unportable_names_are_refused() {
        let path = Path::new("design.toml");
        assert!(check_name(path, "hemisphere-demo_2.v1").is_ok());
        for bad in ["", "../x", "a b", ".hidden", "ü"] {
            assert!(check_name(path, bad).is_err(), "{bad:?}");
        }
    }
}
