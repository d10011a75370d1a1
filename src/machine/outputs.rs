//! The machine targets a design asks for (`[machine]` of `design.toml`) and the files they
//! produce.
//!
//! [`render_targets`] is pure: a knitting map in, file names and bytes out.
//! [`write_outputs`] is the IO edge: it writes each file atomically (temporary file, fsync,
//! rename) through [`crate::atomic::write_atomic`], so a crash or a full disk never leaves a
//! half file under a final name.
//!
//! ```toml
//! [machine]
//! targets = ["kh868", "shima-dat", "knitout"]   # Brother profile names, "shima-dat", "knitout"
//! placement = "centered"                         # or { needle = 40 }: wale 0 on needle index 40
//! vbed = "shima-svr093"                          # V-bed profile for "shima-dat" and "knitout"
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::knitmap::KnittingMap;
use crate::machine::knitout::{self, KnitoutError};
use crate::machine::profile::{MachineCatalog, MachineKind, ProfileError};
use crate::machine::shima::{self, DatError};
use crate::machine::stream::{NeedleStream, Placement, StreamError};

/// Target name of the Shima DAT output.
pub const TARGET_SHIMA_DAT: &str = "shima-dat";
/// Target name of the knitout output.
pub const TARGET_KNITOUT: &str = "knitout";

/// `[machine]` of `design.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineSection {
    /// What to write: Brother profile names (`"kh868"`, …), `"shima-dat"`, `"knitout"`.
    #[serde(default = "default_targets")]
    pub targets: Vec<String>,
    /// Where wale 0 sits on a Brother bed.
    #[serde(default)]
    pub placement: Placement,
    /// The V-bed profile used for `"shima-dat"` and `"knitout"`.
    #[serde(default = "default_vbed")]
    pub vbed: String,
}

fn default_targets() -> Vec<String> {
    vec!["kh868".to_string()]
}

fn default_vbed() -> String {
    "shima-svr093".to_string()
}

impl Default for MachineSection {
    fn default() -> Self {
        MachineSection {
            targets: default_targets(),
            placement: Placement::default(),
            vbed: default_vbed(),
        }
    }
}

/// One output file: its name inside the plan folder and its bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutputFile {
    pub name: String,
    pub bytes: Vec<u8>,
}

/// Errors of producing or writing machine outputs.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum OutputError {
    #[error("machine target `{target}`: {source}")]
    #[diagnostic(help(
        "targets are Brother profile names from machines.toml, \"shima-dat\" or \"knitout\""
    ))]
    Profile {
        target: String,
        #[source]
        source: ProfileError,
    },

    #[error("machine target `{target}` names the V-bed profile `{machine}`; use \"shima-dat\" or \"knitout\" for V-beds")]
    #[diagnostic(help(
        "set [machine] vbed = \"{machine}\" and list \"shima-dat\" / \"knitout\" in targets"
    ))]
    NotBrother { target: String, machine: String },

    #[error("machine target `{target}` is listed twice")]
    #[diagnostic(help("list each target once in [machine] targets"))]
    Duplicate { target: String },

    #[error("machine target `{target}`: {source}")]
    #[diagnostic(help("the help of the cause below says what to change"))]
    Stream {
        target: String,
        #[source]
        #[diagnostic_source]
        source: StreamError,
    },

    #[error(transparent)]
    #[diagnostic(transparent)]
    Knitout(#[from] KnitoutError),

    #[error(transparent)]
    #[diagnostic(transparent)]
    Dat(#[from] DatError),

    #[error("cannot write {path}: {source}")]
    #[diagnostic(help("check that the plan folder exists, is writable and the disk is not full; the previous file, if any, is untouched"))]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// The files of every target in `section`, in target order. Brother targets give
/// `needles.jsonl` and `instructions.txt` (the first one; later ones add `-<name>`),
/// `"knitout"` gives `program.k`, `"shima-dat"` gives `program.dat`.
pub fn render_targets(
    map: &KnittingMap,
    section: &MachineSection,
    catalog: &MachineCatalog,
) -> Result<Vec<OutputFile>, OutputError> {
    let mut files = Vec::new();
    let mut brother_seen = false;
    let mut knitout_program = None;
    for (i, target) in section.targets.iter().enumerate() {
        if section.targets[..i].contains(target) {
            return Err(OutputError::Duplicate {
                target: target.clone(),
            });
        }
        match target.as_str() {
            TARGET_KNITOUT | TARGET_SHIMA_DAT => {
                let (program, vbed) = match &knitout_program {
                    Some(p) => p,
                    None => knitout_program.insert(vbed_program(map, section, catalog, target)?),
                };
                if target == TARGET_KNITOUT {
                    files.push(OutputFile {
                        name: "program.k".to_string(),
                        bytes: program.to_text().into_bytes(),
                    });
                } else {
                    files.push(OutputFile {
                        name: "program.dat".to_string(),
                        bytes: shima::write_dat(program, vbed)?,
                    });
                }
            }
            name => {
                let profile = catalog
                    .profile(name)
                    .map_err(|source| OutputError::Profile {
                        target: target.clone(),
                        source,
                    })?;
                if profile.kind != MachineKind::BrotherSingleBed {
                    return Err(OutputError::NotBrother {
                        target: target.clone(),
                        machine: name.to_string(),
                    });
                }
                let stream =
                    NeedleStream::from_map(map, profile, section.placement).map_err(|source| {
                        OutputError::Stream {
                            target: target.clone(),
                            source,
                        }
                    })?;
                let suffix = if brother_seen {
                    format!("-{name}")
                } else {
                    String::new()
                };
                brother_seen = true;
                files.push(OutputFile {
                    name: format!("needles{suffix}.jsonl"),
                    bytes: stream.to_jsonl().into_bytes(),
                });
                files.push(OutputFile {
                    name: format!("instructions{suffix}.txt"),
                    bytes: stream.instruction_sheet().into_bytes(),
                });
            }
        }
    }
    Ok(files)
}

fn vbed_program(
    map: &KnittingMap,
    section: &MachineSection,
    catalog: &MachineCatalog,
    target: &str,
) -> Result<
    (
        knitout::KnitoutProgram,
        crate::machine::profile::VBedSettings,
    ),
    OutputError,
> {
    let entry = catalog
        .entry(&section.vbed)
        .map_err(|source| OutputError::Profile {
            target: target.to_string(),
            source,
        })?;
    let vbed = entry
        .vbed
        .clone()
        .ok_or_else(|| KnitoutError::NoVBedSettings {
            machine: entry.profile.name.clone(),
        })?;
    let program = knitout::from_map(map, &entry.profile, &vbed)?;
    Ok((program, vbed))
}

/// Writes `files` into `dir` atomically, one by one; returns their paths.
pub fn write_outputs(dir: &Path, files: &[OutputFile]) -> Result<Vec<PathBuf>, OutputError> {
    files
        .iter()
        .map(|f| {
            let path = dir.join(&f.name);
            crate::atomic::write_atomic(&path, &f.bytes).map_err(|source| OutputError::Write {
                path: path.clone(),
                source,
            })?;
            Ok(path)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::synthetic;

    #[test]
    fn section_parses_from_toml_with_defaults() {
        let s: MachineSection = toml::from_str(
            "targets = [\"kh868\", \"shima-dat\", \"knitout\"]\nplacement = { needle = 40 }\n",
        )
        .unwrap();
        assert_eq!(s.placement, Placement::Needle(40));
        assert_eq!(s.vbed, "shima-svr093");
        let d: MachineSection = toml::from_str("").unwrap();
        assert_eq!(d, MachineSection::default());
        let c: MachineSection = toml::from_str("placement = \"centered\"").unwrap();
        assert_eq!(c.placement, Placement::Centered);
        assert!(toml::from_str::<MachineSection>("target = []").is_err());
    }

    #[test]
    fn renders_every_target_and_names_files() {
        let map = synthetic::rectangle(10, 4, synthetic::birdseye);
        let section = MachineSection {
            targets: ["kh868", "shima-dat", "knitout", "kh270"]
                .map(String::from)
                .to_vec(),
            ..MachineSection::default()
        };
        let files = render_targets(&map, &section, &MachineCatalog::bundled()).unwrap();
        let names: Vec<_> = files.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "needles.jsonl",
                "instructions.txt",
                "program.dat",
                "program.k",
                "needles-kh270.jsonl",
                "instructions-kh270.txt"
            ]
        );
        let dir = tempfile::tempdir().unwrap();
        let paths = write_outputs(dir.path(), &files).unwrap();
        for (p, f) in paths.iter().zip(&files) {
            assert_eq!(std::fs::read(p).unwrap(), f.bytes);
        }
    }

    #[test]
    fn bad_targets_are_explained() {
        let map = synthetic::rectangle(4, 2, synthetic::birdseye);
        let cat = MachineCatalog::bundled();
        let with = |t: &[&str]| MachineSection {
            targets: t.iter().map(|s| s.to_string()).collect(),
            ..MachineSection::default()
        };
        assert!(matches!(
            render_targets(&map, &with(&["kh999"]), &cat),
            Err(OutputError::Profile { .. })
        ));
        assert!(matches!(
            render_targets(&map, &with(&["shima-svr093"]), &cat),
            Err(OutputError::NotBrother { .. })
        ));
        assert!(matches!(
            render_targets(&map, &with(&["knitout", "knitout"]), &cat),
            Err(OutputError::Duplicate { .. })
        ));
        let wide = synthetic::rectangle(250, 1, |_, _| crate::knitmap::Yarn::Firm);
        let err = render_targets(&wide, &with(&["kh868"]), &cat).unwrap_err();
        assert!(err.to_string().contains("250") && err.to_string().contains("200"));
    }

    #[test]
    fn failed_write_names_the_path() {
        let files = vec![OutputFile {
            name: "program.k".to_string(),
            bytes: b"x".to_vec(),
        }];
        let err = write_outputs(Path::new("/nonexistent/knitd-plan"), &files).unwrap_err();
        assert!(err
            .to_string()
            .contains("/nonexistent/knitd-plan/program.k"));
    }
}
