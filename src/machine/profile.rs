//! Machine profiles (`config/machines.toml`): what a back-end needs to know about a machine.
//!
//! The bundled catalogue is compiled in ([`builtin`], [`MachineCatalog::bundled`]), so planning
//! needs no file; a site may keep its own copy and load it with [`MachineCatalog::from_toml`].

use serde::{Deserialize, Serialize};

/// The bundled `config/machines.toml`.
pub const BUNDLED_MACHINES_TOML: &str = include_str!("../../config/machines.toml");

/// The family of a machine, which decides the back-end that drives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MachineKind {
    /// Brother single-bed machine driven by needle-selection streams (KH868 board, AYAB KH-9xx).
    BrotherSingleBed,
    /// Industrial V-bed (Shima Seiki), driven by DAT / knitout files.
    VBed,
}

/// One machine profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MachineProfile {
    /// Profile name, e.g. `"kh868"`.
    pub name: String,
    pub kind: MachineKind,
    pub needle_count: u16,
    /// Needle pitch in millimetres (4.5 on a standard-gauge Brother).
    pub gauge_mm: f64,
    /// Longest float (in stitches) the machine knits reliably.
    pub max_float: u32,
    /// AYAB machine code sent in reqInit (0 KH-910/950i, 1 KH-900/930/940/965i and the KH868
    /// board, 2 KH-270); `None` for machines not driven over AYAB.
    #[serde(default)]
    pub ayab_machine_code: Option<u8>,
    /// Yarn in feeder A (not selected needles) and feeder B (selected needles).
    #[serde(default = "default_feeder_a")]
    pub feeder_a: String,
    #[serde(default = "default_feeder_b")]
    pub feeder_b: String,
}

fn default_feeder_a() -> String {
    "firm".to_string()
}

fn default_feeder_b() -> String {
    "soft".to_string()
}

/// V-bed settings of a profile (`[machine.vbed]`): carriers, stitch numbers, the waste-yarn
/// start and end, and the knitting techniques the knitout writer uses (`config/machines.toml`
/// documents each field).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VBedSettings {
    /// `;;Machine:` header of knitout.
    pub machine_header: String,
    /// Needles per inch (`;;Gauge:`).
    pub gauge: u32,
    /// Every carrier of the machine (`;;Carriers:`).
    pub carriers: Vec<u8>,
    pub firm_carrier: u8,
    pub soft_carrier: u8,
    /// Stitch numbers (`x-stitch-number`, DAT option bar R6) of the garment's firm and soft
    /// yarns and of the waste yarn and draw thread.
    #[serde(default = "default_firm_stitch")]
    pub firm_stitch: u8,
    #[serde(default = "default_soft_stitch")]
    pub soft_stitch: u8,
    #[serde(default = "default_waste_stitch")]
    pub waste_stitch: u8,
    /// `;;Yarn-N:` values (`plies-weight colour`) of the firm and soft yarns.
    #[serde(default = "default_firm_yarn")]
    pub firm_yarn: String,
    #[serde(default = "default_soft_yarn")]
    pub soft_yarn: String,
    /// Carrier of the waste yarn: the waste section before the garment and the rows after it.
    #[serde(default = "default_waste_carrier")]
    pub waste_carrier: u8,
    /// Courses of waste yarn knitted on empty needles before the draw thread.
    #[serde(default = "default_waste_start_courses")]
    pub waste_start_courses: u32,
    /// Rows of waste yarn after the last course (0: drop straight after the last course).
    #[serde(default = "default_waste_rows")]
    pub waste_rows: u32,
    #[serde(default = "default_waste_yarn")]
    pub waste_yarn: String,
    /// Carrier of the draw thread: one course between the waste section and the garment,
    /// pulled out to release the garment's first course.
    #[serde(default = "default_draw_carrier")]
    pub draw_carrier: u8,
    #[serde(default = "default_draw_yarn")]
    pub draw_yarn: String,
    /// A tuck on the held neighbour at every short-row turn, so the turn leaves no hole.
    #[serde(default = "default_true")]
    pub tuck_at_turns: bool,
    /// Knit loops a yarn makes before its yarn-inserting hook is released.
    #[serde(default = "default_hook_release_loops")]
    pub hook_release_loops: u32,
}

fn default_true() -> bool {
    true
}

fn default_firm_stitch() -> u8 {
    61
}

fn default_soft_stitch() -> u8 {
    55
}

fn default_waste_stitch() -> u8 {
    70
}

fn default_waste_carrier() -> u8 {
    1
}

fn default_waste_start_courses() -> u32 {
    10
}

fn default_waste_rows() -> u32 {
    8
}

fn default_waste_yarn() -> String {
    "1-40 red".to_string()
}

fn default_draw_carrier() -> u8 {
    2
}

fn default_draw_yarn() -> String {
    "1-40 white".to_string()
}

fn default_hook_release_loops() -> u32 {
    8
}

// The seed paper's yarns: 40S cotton (firm, light blue) and 75D rubber (soft, white).
fn default_firm_yarn() -> String {
    "1-40 lightblue".to_string()
}

fn default_soft_yarn() -> String {
    "1-75 white".to_string()
}

/// The fewest knit loops after which a yarn-inserting hook may be released: a yarn held by
/// fewer does not stay in the fabric.
pub const MIN_LOOPS_BEFORE_RELEASE: u32 = 2;

/// Upper bound of the row and loop counts of `[machine.vbed]` (waste courses, waste rows,
/// loops before a hook release): a profile asking more is a typing error.
pub const MAX_SETUP_ROWS: u32 = 200;

impl Default for VBedSettings {
    /// The seed paper's Shima SVR093.
    fn default() -> Self {
        VBedSettings {
            machine_header: "SVR093".to_string(),
            gauge: 14,
            carriers: (1..=10).collect(),
            firm_carrier: 3,
            soft_carrier: 4,
            firm_stitch: default_firm_stitch(),
            soft_stitch: default_soft_stitch(),
            waste_stitch: default_waste_stitch(),
            firm_yarn: default_firm_yarn(),
            soft_yarn: default_soft_yarn(),
            waste_carrier: default_waste_carrier(),
            waste_start_courses: default_waste_start_courses(),
            waste_rows: default_waste_rows(),
            waste_yarn: default_waste_yarn(),
            draw_carrier: default_draw_carrier(),
            draw_yarn: default_draw_yarn(),
            tuck_at_turns: true,
            hook_release_loops: default_hook_release_loops(),
        }
    }
}

/// One `[[machine]]` of `machines.toml`: the profile and the settings only some kinds use.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MachineEntry {
    #[serde(flatten)]
    pub profile: MachineProfile,
    /// Brother carriage that knits the stream (`"K"`).
    #[serde(default)]
    pub carriage: Option<String>,
    #[serde(default)]
    pub vbed: Option<VBedSettings>,
}

/// All machine profiles of a `machines.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MachineCatalog {
    #[serde(rename = "machine")]
    pub machines: Vec<MachineEntry>,
}

/// Errors of reading machine profiles.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum ProfileError {
    #[error("{file}: {source}")]
    #[diagnostic(help(
        "each machine is a [[machine]] table with name, kind, needle_count, gauge_mm and max_float"
    ))]
    Toml {
        file: String,
        #[source]
        source: Box<toml::de::Error>,
    },

    #[error("{file}: machine `{name}` is defined twice")]
    #[diagnostic(help("profile names must be unique; rename or remove one of them"))]
    Duplicate { file: String, name: String },

    #[error("{file}: machine `{name}`: {reason}")]
    #[diagnostic(help("fix that machine's entry; config/machines.toml documents every field"))]
    Invalid {
        file: String,
        name: String,
        reason: String,
    },

    #[error("no machine profile named `{name}` (known: {known})")]
    #[diagnostic(help("use one of the known names, or add a [[machine]] to machines.toml"))]
    Unknown { name: String, known: String },
}

impl MachineCatalog {
    /// Parses and checks a `machines.toml`; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<MachineCatalog, ProfileError> {
        let catalog: MachineCatalog = toml::from_str(text).map_err(|e| ProfileError::Toml {
            file: file.to_string(),
            source: Box::new(e),
        })?;
        catalog.check(file)?;
        Ok(catalog)
    }

    /// The catalogue compiled into knitd.
    pub fn bundled() -> MachineCatalog {
        // The bundled file is checked by the unit tests below; failing here is a build defect.
        MachineCatalog::from_toml(BUNDLED_MACHINES_TOML, "config/machines.toml")
            .expect("bundled config/machines.toml is valid")
    }

    /// The entry named `name`.
    pub fn entry(&self, name: &str) -> Result<&MachineEntry, ProfileError> {
        self.machines
            .iter()
            .find(|m| m.profile.name == name)
            .ok_or_else(|| ProfileError::Unknown {
                name: name.to_string(),
                known: self
                    .machines
                    .iter()
                    .map(|m| m.profile.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// The profile named `name`.
    pub fn profile(&self, name: &str) -> Result<&MachineProfile, ProfileError> {
        self.entry(name).map(|e| &e.profile)
    }

    fn check(&self, file: &str) -> Result<(), ProfileError> {
        let mut names = std::collections::BTreeSet::new();
        for m in &self.machines {
            let p = &m.profile;
            let invalid = |reason: String| ProfileError::Invalid {
                file: file.to_string(),
                name: p.name.clone(),
                reason,
            };
            if !names.insert(p.name.as_str()) {
                return Err(ProfileError::Duplicate {
                    file: file.to_string(),
                    name: p.name.clone(),
                });
            }
            if p.needle_count == 0 {
                return Err(invalid("needle_count must be at least 1".to_string()));
            }
            if !(p.gauge_mm.is_finite() && p.gauge_mm > 0.0) {
                return Err(invalid(format!(
                    "gauge_mm {} is not a positive length",
                    p.gauge_mm
                )));
            }
            match p.kind {
                MachineKind::BrotherSingleBed => {
                    for (feeder, yarn) in [("feeder_a", &p.feeder_a), ("feeder_b", &p.feeder_b)] {
                        if yarn != "firm" && yarn != "soft" {
                            return Err(invalid(format!(
                                "{feeder} = {yarn:?}, expected \"firm\" or \"soft\""
                            )));
                        }
                    }
                    if p.feeder_a == p.feeder_b {
                        return Err(invalid(
                            "feeder_a and feeder_b hold the same yarn".to_string(),
                        ));
                    }
                }
                MachineKind::VBed => {
                    if let Some(v) = &m.vbed {
                        let four = [
                            v.firm_carrier,
                            v.soft_carrier,
                            v.waste_carrier,
                            v.draw_carrier,
                        ];
                        if (0..4).any(|i| four[i + 1..].contains(&four[i])) {
                            return Err(invalid(
                                "firm_carrier, soft_carrier, waste_carrier and draw_carrier must differ"
                                    .to_string(),
                            ));
                        }
                        for c in four {
                            if !v.carriers.contains(&c) {
                                return Err(invalid(format!("carrier {c} is not in carriers")));
                            }
                        }
                        for (name, value) in [
                            ("hook_release_loops", v.hook_release_loops),
                            ("waste_start_courses", v.waste_start_courses),
                            ("waste_rows", v.waste_rows),
                        ] {
                            if value > MAX_SETUP_ROWS {
                                return Err(invalid(format!(
                                    "{name} = {value}: at most {MAX_SETUP_ROWS}"
                                )));
                            }
                        }
                        if v.hook_release_loops < MIN_LOOPS_BEFORE_RELEASE {
                            return Err(invalid(format!(
                                "hook_release_loops = {}: a yarn must knit at least {MIN_LOOPS_BEFORE_RELEASE} loops before its hook is released",
                                v.hook_release_loops
                            )));
                        }
                    }
                }
            }
        }
        Ok(())
    }
}

/// The bundled profile named `name` (`"kh868"`, `"kh910"`, …, `"shima-svr093"`).
pub fn builtin(name: &str) -> Result<MachineProfile, ProfileError> {
    MachineCatalog::bundled().profile(name).cloned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bundled_catalogue_has_the_documented_machines() {
        let cat = MachineCatalog::bundled();
        let kh868 = cat.profile("kh868").unwrap();
        assert_eq!(kh868.needle_count, 200);
        assert_eq!(kh868.gauge_mm, 4.5);
        assert_eq!(kh868.ayab_machine_code, Some(1));
        assert_eq!(
            (kh868.feeder_a.as_str(), kh868.feeder_b.as_str()),
            ("firm", "soft")
        );
        for name in ["kh910", "kh930", "kh940", "kh950i", "kh965i", "kh270"] {
            assert_eq!(
                cat.profile(name).unwrap().kind,
                MachineKind::BrotherSingleBed
            );
        }
        assert_eq!(cat.profile("kh270").unwrap().needle_count, 112);
        let svr = cat.entry("shima-svr093").unwrap();
        assert_eq!(svr.profile.kind, MachineKind::VBed);
        assert!(svr.profile.max_float < 12);
        let v = svr.vbed.as_ref().unwrap();
        assert_eq!(v.carriers, (1..=10).collect::<Vec<u8>>());
        assert_eq!(v.gauge, 14);
    }

    #[test]
    fn unknown_and_bad_profiles_are_explained() {
        let err = builtin("kh999").unwrap_err();
        assert!(err.to_string().contains("kh868"));
        let bad = "[[machine]]\nname = \"x\"\nkind = \"brother-single-bed\"\nneedle_count = 200\ngauge_mm = 4.5\nmax_float = 5\nfeeder_a = \"soft\"\n";
        let err = MachineCatalog::from_toml(bad, "m.toml").unwrap_err();
        assert!(matches!(err, ProfileError::Invalid { .. }), "{err}");
        let err = MachineCatalog::from_toml("[[machine]]\nname = 3\n", "m.toml").unwrap_err();
        assert!(err.to_string().starts_with("m.toml"));
    }
}
