//! Constants of the AYAB API v6 wire protocol and the machines it drives.
//! The full specification is `firmware-protocols/ayab-api-v6.md`.

/// Serial speed of every AYAB board (8N1, no flow control).
pub const BAUD_RATE: u32 = 115_200;
/// The API version this driver speaks; older firmware is refused.
pub const API_VERSION: u8 = 6;
/// The firmware's receive buffer: a frame of more encoded bytes is dropped silently.
pub const FIRMWARE_MAX_ENCODED_FRAME: usize = 63;

/// Message ids.
pub mod id {
    pub const REQ_START: u8 = 0x01;
    pub const REQ_INFO: u8 = 0x03;
    pub const REQ_TEST: u8 = 0x04;
    pub const REQ_INIT: u8 = 0x05;
    pub const QUIT: u8 = 0x2F;
    pub const CNF_LINE: u8 = 0x42;
    pub const CNF_START: u8 = 0xC1;
    pub const CNF_INFO: u8 = 0xC3;
    pub const CNF_TEST: u8 = 0xC4;
    pub const CNF_INIT: u8 = 0xC5;
    pub const REQ_LINE: u8 = 0x82;
    pub const IND_STATE: u8 = 0x84;
    pub const TEST_RES: u8 = 0xEE;
}

/// reqStart flag bits.
pub mod start_flags {
    /// The device sends indState continuously while knitting.
    pub const CONTINUOUS_REPORTING: u8 = 0x01;
    pub const BEEPER: u8 = 0x02;
}

/// cnfLine flag bit: this is the blank row after the last real one.
pub const LINE_FLAG_LAST: u8 = 0x01;

/// Error codes the firmware reports (only zero vs non-zero is meant to matter).
pub mod err {
    pub const OK: u8 = 0x00;
    pub const EXPECTED_LONGER_MESSAGE: u8 = 0x01;
    pub const UNRECOGNIZED_MSGID: u8 = 0x02;
    pub const UNEXPECTED_MSGID: u8 = 0x03;
    pub const CHECKSUM_ERROR: u8 = 0x04;
    pub const MACHINE_TYPE_INVALID: u8 = 0x10;
    pub const NEEDLE_VALUE_INVALID: u8 = 0x11;
    pub const NO_CARRIAGE: u8 = 0x21;
    pub const WRONG_MACHINE_STATE: u8 = 0xEF;
}

/// Firmware state machine states, as reported in indState.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum FirmwareState {
    WaitForMachine = 0,
    Init = 1,
    Ready = 2,
    Knit = 3,
    Test = 4,
    Error = 5,
}

impl FirmwareState {
    pub fn from_byte(b: u8) -> Option<FirmwareState> {
        Some(match b {
            0 => FirmwareState::WaitForMachine,
            1 => FirmwareState::Init,
            2 => FirmwareState::Ready,
            3 => FirmwareState::Knit,
            4 => FirmwareState::Test,
            5 => FirmwareState::Error,
            _ => return None,
        })
    }
}

/// Carriage direction byte of indState.
pub mod direction {
    pub const LEFT: u8 = 0;
    pub const RIGHT: u8 = 1;
    pub const UNKNOWN: u8 = 0xFF;
}

/// Carriage type byte of indState.
pub mod carriage {
    pub const K: u8 = 0;
    pub const L: u8 = 1;
    pub const G: u8 = 2;
    pub const NONE: u8 = 0xFF;
}

/// Position counter value at the left hall sensor (carriage moving right).
pub const LEFT_HALL_POSITION: i32 = 28;
/// Position counter value at the right hall sensor (carriage moving left), 200-needle beds.
pub const RIGHT_HALL_POSITION: i32 = 227;

/// START_OFFSET: the needle under selection is `position - offset`; it depends on the carriage
/// and its direction (KH-910/930 figures; the KH868 board and the KH-270 use the same table).
pub fn selection_offset(direction: u8, carriage_type: u8) -> i32 {
    match (direction, carriage_type) {
        (self::direction::RIGHT, self::carriage::L | self::carriage::G) => 32,
        (self::direction::RIGHT, _) => 42,
        (_, self::carriage::L) => 24,
        (_, self::carriage::G) => 48,
        _ => 16,
    }
}

/// The needle under selection for an indState report, when the carriage and direction are known.
pub fn needle_under_selection(position: u8, direction: u8, carriage_type: u8) -> Option<i32> {
    if direction == self::direction::UNKNOWN || carriage_type == self::carriage::NONE {
        return None;
    }
    Some(i32::from(position) - selection_offset(direction, carriage_type))
}

/// What the protocol needs to know about one AYAB machine code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MachineSpec {
    /// The code sent in reqInit.
    pub code: u8,
    pub needle_count: u16,
    /// How far past the working range the needle must travel before the next line is
    /// requested.
    pub end_of_line_margin: u16,
}

impl MachineSpec {
    /// Bytes of line data in cnfLine (one bit per needle).
    pub fn line_bytes(&self) -> usize {
        usize::from(self.needle_count).div_ceil(8)
    }

    /// The spec of machine code `code`, if the protocol knows it.
    pub fn from_code(code: u8) -> Option<MachineSpec> {
        match code {
            0 | 1 => Some(MachineSpec {
                code,
                needle_count: 200,
                end_of_line_margin: 12,
            }),
            2 => Some(MachineSpec {
                code,
                needle_count: 112,
                end_of_line_margin: 6,
            }),
            _ => None,
        }
    }

    /// The spec for a machine profile name as written in a needle stream's header: the
    /// profile's `ayab_machine_code` in the bundled `config/machines.toml` (the one table of
    /// which machine speaks which code), case-insensitive. `None` for an unknown name or a
    /// machine not driven over AYAB.
    pub fn from_machine_name(name: &str) -> Option<MachineSpec> {
        let profile = crate::machine::profile::builtin(&name.to_ascii_lowercase()).ok()?;
        MachineSpec::from_code(profile.ayab_machine_code?)
    }

    /// The names of the bundled profiles driven over AYAB (for help texts).
    pub fn machine_names() -> Vec<String> {
        crate::machine::profile::MachineCatalog::bundled()
            .machines
            .into_iter()
            .filter(|m| m.profile.ayab_machine_code.is_some())
            .map(|m| m.profile.name)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn machine_names_map_to_codes_and_line_sizes() {
        let kh868 = MachineSpec::from_machine_name("KH868").unwrap();
        assert_eq!((kh868.code, kh868.line_bytes()), (1, 25));
        assert_eq!(MachineSpec::from_machine_name("kh910").unwrap().code, 0);
        let kh270 = MachineSpec::from_machine_name("kh270").unwrap();
        assert_eq!((kh270.code, kh270.line_bytes()), (2, 14));
        assert!(MachineSpec::from_machine_name("svr093").is_none());
        assert!(MachineSpec::from_machine_name("shima-svr093").is_none());
        assert!(MachineSpec::from_code(3).is_none());
    }

    #[test]
    fn every_bundled_ayab_profile_agrees_with_its_code() {
        let catalog = crate::machine::profile::MachineCatalog::bundled();
        for m in &catalog.machines {
            let Some(code) = m.profile.ayab_machine_code else {
                continue;
            };
            let spec = MachineSpec::from_code(code)
                .unwrap_or_else(|| panic!("{}: unknown AYAB code {code}", m.profile.name));
            assert_eq!(
                spec.needle_count, m.profile.needle_count,
                "{}: needles of code {code}",
                m.profile.name
            );
            assert_eq!(MachineSpec::from_machine_name(&m.profile.name), Some(spec));
        }
        assert!(MachineSpec::machine_names().contains(&"kh868".to_string()));
    }
}
