//! The machine targets a design asks for (`[machine]` of `design.toml`) and the files they
//! produce.
//!
//! [`render_targets`] is pure: a knitting map in, file names and bytes out.
//! [`write_outputs`] is the IO edge: it writes each file atomically (temporary file, fsync,
//! rename) through [`crate::atomic::write_atomic`], so a crash or a full disk never leaves a
//! half file under a final name.
//!
//! The targets come from `[machine]` of `design.toml` (`crate::design::MachineSettings`):
//!
//! ```toml
//! [machine]
//! targets = ["kh868", "shima-dat", "knitout"]   # Brother profile names, "shima-dat", "knitout"
//! placement = "centered"                         # or { needle = 40 }: wale 0 on needle index 40
//! vbed = "shima-svr093"                          # V-bed profile for "shima-dat" and "knitout"
//! ```

use std::path::{Path, PathBuf};

use crate::knitmap::KnittingMap;
use crate::machine::knitout::{self, KnitoutError};
use crate::machine::profile::{MachineCatalog, MachineKind, ProfileError};
use crate::machine::shima::{self, DatError};
use crate::machine::stream::{NeedleStream, Placement, StreamError};

/// Target name of the Shima DAT output.
pub const TARGET_SHIMA_DAT: &str = "shima-dat";
/// Target name of the knitout output.
pub const TARGET_KNITOUT: &str = "knitout";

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

/// The files of every target, in target order. Brother targets give
/// `needles.jsonl` and `instructions.txt` (the first one; later ones add `-<name>`),
/// `"knitout"` gives `program.k`, `"shima-dat"` gives `program.dat`.
pub fn render_targets(
    map: &KnittingMap,
    targets: &[String],
    placement: Placement,
    vbed: &str,
    catalog: &MachineCatalog,
) -> Result<Vec<OutputFile>, OutputError> {
    let mut files = Vec::new();
    let mut brother_seen = false;
    let mut knitout_program = None;
    for (i, target) in targets.iter().enumerate() {
        if targets[..i].contains(target) {
            return Err(OutputError::Duplicate {
                target: target.clone(),
            });
        }
        match target.as_str() {
            TARGET_KNITOUT | TARGET_SHIMA_DAT => {
                let program = match &knitout_program {
                    Some(p) => p,
                    None => knitout_program.insert(vbed_program(map, vbed, catalog, target)?),
                };
                if target == TARGET_KNITOUT {
                    files.push(OutputFile {
                        name: "program.k".to_string(),
                        bytes: program.to_text().into_bytes(),
                    });
                } else {
                    files.push(OutputFile {
                        name: "program.dat".to_string(),
                        bytes: shima::write_dat(program)?,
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
                let stream = NeedleStream::from_map(map, profile, placement).map_err(|source| {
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
    vbed: &str,
    catalog: &MachineCatalog,
    target: &str,
) -> Result<knitout::KnitoutProgram, OutputError> {
    let entry = catalog.entry(vbed).map_err(|source| OutputError::Profile {
        target: target.to_string(),
        source,
    })?;
    let vbed = entry
        .vbed
        .clone()
        .ok_or_else(|| KnitoutError::NoVBedSettings {
            machine: entry.profile.name.clone(),
        })?;
    Ok(knitout::from_map(map, &entry.profile, &vbed)?)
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
    fn renders_every_target_and_names_files() {
        let map = synthetic::rectangle(10, 4, synthetic::birdseye);
        let targets = ["kh868", "shima-dat", "knitout", "kh270"].map(String::from);
        let cat = MachineCatalog::bundled();
        let files =
            render_targets(&map, &targets, Placement::Centered, "shima-svr093", &cat).unwrap();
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
        let run = |map: &KnittingMap, t: &[&str], vbed: &str| {
            let targets: Vec<String> = t.iter().map(|s| s.to_string()).collect();
            render_targets(map, &targets, Placement::Centered, vbed, &cat)
        };
        assert!(matches!(
            run(&map, &["kh999"], "shima-svr093"),
            Err(OutputError::Profile { .. })
        ));
        assert!(matches!(
            run(&map, &["shima-svr093"], "shima-svr093"),
            Err(OutputError::NotBrother { .. })
        ));
        assert!(matches!(
            run(&map, &["knitout", "knitout"], "shima-svr093"),
            Err(OutputError::Duplicate { .. })
        ));
        assert!(matches!(
            run(&map, &["knitout"], "kh868"),
            Err(OutputError::Knitout(_))
        ));
        let wide = synthetic::rectangle(250, 1, |_, _| crate::knitmap::Yarn::Firm);
        let err = run(&wide, &["kh868"], "shima-svr093").unwrap_err();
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
