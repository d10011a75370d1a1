//! Machine profiles (`config/machines.toml`): what a back-end needs to know about a machine.

use serde::{Deserialize, Serialize};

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
