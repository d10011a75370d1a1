//! AYAB API v6 messages: encoding and tolerant decoding of both directions.
//!
//! Tolerant means: a message at least its minimum length is accepted and extra trailing bytes
//! are ignored (a newer firmware branch appends a CRC and more fields to device messages);
//! short, unknown or bad-CRC messages are reported as [`DecodeError`] for the caller to drop
//! and count — never to stop on.

use crc::{Crc, CRC_8_MAXIM_DOW};

use super::protocol::id;
use super::slip;

/// AYAB's CRC-8 (Dallas/Maxim 1-Wire: reflected poly 0x8C, init 0, no final XOR).
const CRC8: Crc<u8> = Crc::<u8>::new(&CRC_8_MAXIM_DOW);

/// CRC-8/MAXIM of `bytes`.
pub fn crc8(bytes: &[u8]) -> u8 {
    CRC8.checksum(bytes)
}

/// A message from the host to the device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HostMessage {
    ReqInfo,
    ReqInit {
        machine: u8,
    },
    ReqStart {
        start_needle: u8,
        stop_needle: u8,
        flags: u8,
    },
    CnfLine {
        line: u8,
        color: u8,
        flags: u8,
        data: Vec<u8>,
    },
    ReqTest,
    /// Test command 0x2F: back to wait-for-machine from any state.
    Quit,
}

/// A message from the device to the host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DeviceMessage {
    CnfInfo {
        api: u8,
        major: u8,
        minor: u8,
        patch: u8,
        suffix: String,
    },
    CnfInit {
        err: u8,
    },
    CnfStart {
        err: u8,
    },
    ReqLine {
        line: u8,
        err: u8,
    },
    IndState(IndState),
    CnfTest {
        err: u8,
    },
    TestRes(String),
}

/// The device's state report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IndState {
    pub err: u8,
    pub fsm_state: u8,
    pub hall_left: u16,
    pub hall_right: u16,
    pub carriage: u8,
    pub position: u8,
    pub direction: u8,
}

/// Why a payload was not a usable message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error, miette::Diagnostic)]
pub enum DecodeError {
    #[error("empty frame")]
    #[diagnostic(help("empty SLIP frames are padding; they carry nothing"))]
    Empty,
    #[error("message 0x{id:02X} is {len} bytes, at least {min} expected")]
    #[diagnostic(help("the frame was cut short on the wire; the sender repeats it"))]
    Short { id: u8, len: usize, min: usize },
    #[error("unknown message id 0x{0:02X}")]
    #[diagnostic(help("line noise or a newer firmware message; it is ignored"))]
    UnknownId(u8),
    #[error("message 0x{id:02X} has CRC 0x{found:02X}, expected 0x{expected:02X}")]
    #[diagnostic(help("the frame was corrupted on the wire; the sender repeats it"))]
    BadCrc { id: u8, expected: u8, found: u8 },
}

fn check_len(payload: &[u8], min: usize) -> Result<(), DecodeError> {
    if payload.len() < min {
        return Err(DecodeError::Short {
            id: payload[0],
            len: payload.len(),
            min,
        });
    }
    Ok(())
}

/// Checks the CRC at `payload[body_len]` over `payload[..body_len]`.
fn check_crc(payload: &[u8], body_len: usize) -> Result<(), DecodeError> {
    let expected = crc8(&payload[..body_len]);
    let found = payload[body_len];
    if expected != found {
        return Err(DecodeError::BadCrc {
            id: payload[0],
            expected,
            found,
        });
    }
    Ok(())
}

fn with_crc(mut body: Vec<u8>) -> Vec<u8> {
    body.push(crc8(&body));
    body
}

impl HostMessage {
    /// The unframed payload, CRC included where the protocol has one.
    pub fn payload(&self) -> Vec<u8> {
        match self {
            HostMessage::ReqInfo => vec![id::REQ_INFO],
            HostMessage::ReqInit { machine } => with_crc(vec![id::REQ_INIT, *machine]),
            HostMessage::ReqStart {
                start_needle,
                stop_needle,
                flags,
            } => with_crc(vec![id::REQ_START, *start_needle, *stop_needle, *flags]),
            HostMessage::CnfLine {
                line,
                color,
                flags,
                data,
            } => {
                let mut body = Vec::with_capacity(5 + data.len());
                body.extend_from_slice(&[id::CNF_LINE, *line, *color, *flags]);
                body.extend_from_slice(data);
                with_crc(body)
            }
            HostMessage::ReqTest => vec![id::REQ_TEST],
            HostMessage::Quit => vec![id::QUIT],
        }
    }

    /// The SLIP frame as written to the wire.
    pub fn frame(&self) -> Vec<u8> {
        slip::encode(&self.payload())
    }

    /// Decodes a payload received by the device; `line_bytes` is the machine's cnfLine data
    /// size (25 or 14).
    pub fn decode(payload: &[u8], line_bytes: usize) -> Result<HostMessage, DecodeError> {
        let Some(&first) = payload.first() else {
            return Err(DecodeError::Empty);
        };
        match first {
            id::REQ_INFO => Ok(HostMessage::ReqInfo),
            id::REQ_TEST => Ok(HostMessage::ReqTest),
            id::QUIT => Ok(HostMessage::Quit),
            id::REQ_INIT => {
                check_len(payload, 3)?;
                check_crc(payload, 2)?;
                Ok(HostMessage::ReqInit {
                    machine: payload[1],
                })
            }
            id::REQ_START => {
                check_len(payload, 5)?;
                check_crc(payload, 4)?;
                Ok(HostMessage::ReqStart {
                    start_needle: payload[1],
                    stop_needle: payload[2],
                    flags: payload[3],
                })
            }
            id::CNF_LINE => {
                let body = 4 + line_bytes;
                check_len(payload, body + 1)?;
                check_crc(payload, body)?;
                Ok(HostMessage::CnfLine {
                    line: payload[1],
                    color: payload[2],
                    flags: payload[3],
                    data: payload[4..body].to_vec(),
                })
            }
            other => Err(DecodeError::UnknownId(other)),
        }
    }
}

impl DeviceMessage {
    /// The unframed payload as the main-branch firmware sends it (no CRC).
    pub fn payload(&self) -> Vec<u8> {
        match self {
            DeviceMessage::CnfInfo {
                api,
                major,
                minor,
                patch,
                suffix,
            } => {
                let mut out = vec![id::CNF_INFO, *api, *major, *minor, *patch];
                let mut s = [0u8; 16];
                for (dst, src) in s.iter_mut().zip(suffix.bytes().take(15)) {
                    *dst = src;
                }
                out.extend_from_slice(&s);
                out.push(0);
                out
            }
            DeviceMessage::CnfInit { err } => vec![id::CNF_INIT, *err],
            DeviceMessage::CnfStart { err } => vec![id::CNF_START, *err],
            DeviceMessage::ReqLine { line, err } => vec![id::REQ_LINE, *line, *err],
            DeviceMessage::IndState(s) => vec![
                id::IND_STATE,
                s.err,
                s.fsm_state,
                (s.hall_left >> 8) as u8,
                s.hall_left as u8,
                (s.hall_right >> 8) as u8,
                s.hall_right as u8,
                s.carriage,
                s.position,
                s.direction,
            ],
            DeviceMessage::CnfTest { err } => vec![id::CNF_TEST, *err],
            DeviceMessage::TestRes(text) => {
                let mut out = vec![id::TEST_RES];
                out.extend_from_slice(text.as_bytes());
                out
            }
        }
    }

    pub fn frame(&self) -> Vec<u8> {
        slip::encode(&self.payload())
    }

    /// Decodes a payload received by the host.
    pub fn decode(payload: &[u8]) -> Result<DeviceMessage, DecodeError> {
        let Some(&first) = payload.first() else {
            return Err(DecodeError::Empty);
        };
        match first {
            id::CNF_INFO => {
                // Older v6 firmware stops after the patch byte; the suffix is optional.
                check_len(payload, 5)?;
                let suffix_bytes = payload.get(5..payload.len().min(21)).unwrap_or(&[]);
                let end = suffix_bytes
                    .iter()
                    .position(|&b| b == 0)
                    .unwrap_or(suffix_bytes.len());
                Ok(DeviceMessage::CnfInfo {
                    api: payload[1],
                    major: payload[2],
                    minor: payload[3],
                    patch: payload[4],
                    suffix: String::from_utf8_lossy(&suffix_bytes[..end]).into_owned(),
                })
            }
            id::CNF_INIT => {
                check_len(payload, 2)?;
                Ok(DeviceMessage::CnfInit { err: payload[1] })
            }
            id::CNF_START => {
                check_len(payload, 2)?;
                Ok(DeviceMessage::CnfStart { err: payload[1] })
            }
            id::REQ_LINE => {
                check_len(payload, 3)?;
                Ok(DeviceMessage::ReqLine {
                    line: payload[1],
                    err: payload[2],
                })
            }
            id::IND_STATE => {
                check_len(payload, 10)?;
                Ok(DeviceMessage::IndState(IndState {
                    err: payload[1],
                    fsm_state: payload[2],
                    hall_left: u16::from_be_bytes([payload[3], payload[4]]),
                    hall_right: u16::from_be_bytes([payload[5], payload[6]]),
                    carriage: payload[7],
                    position: payload[8],
                    direction: payload[9],
                }))
            }
            id::CNF_TEST => {
                check_len(payload, 2)?;
                Ok(DeviceMessage::CnfTest { err: payload[1] })
            }
            id::TEST_RES => Ok(DeviceMessage::TestRes(
                String::from_utf8_lossy(&payload[1..]).into_owned(),
            )),
            other => Err(DecodeError::UnknownId(other)),
        }
    }
}

/// Counts of received payloads that were dropped, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DropCounts {
    pub short: u64,
    pub unknown_id: u64,
    pub bad_crc: u64,
}

impl DropCounts {
    pub fn count(&mut self, err: &DecodeError) {
        match err {
            DecodeError::Empty => {}
            DecodeError::Short { .. } => self.short += 1,
            DecodeError::UnknownId(_) => self.unknown_id += 1,
            DecodeError::BadCrc { .. } => self.bad_crc += 1,
        }
    }

    pub fn total(&self) -> u64 {
        self.short + self.unknown_id + self.bad_crc
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn firmware_text_is_printed_without_control_characters() {
        // A suffix that would clear the operator's terminal and ring its bell.
        let mut payload = vec![id::CNF_INFO, 255, 1, 2, 3];
        payload.extend_from_slice(b"\x1b[2J\x07ok");
        payload.push(0);
        let Ok(DeviceMessage::CnfInfo { api, suffix, .. }) = DeviceMessage::decode(&payload) else {
            panic!("cnfInfo decodes");
        };
        assert_eq!(api, 255);
        // What the session prints of it.
        assert_eq!(crate::text::printable(&suffix), "\\u{1b}[2J\\u{7}ok");
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc8(b"123456789"), 0xA1);
    }

    #[test]
    fn device_messages_accept_trailing_bytes() {
        let mut p = DeviceMessage::ReqLine { line: 7, err: 0 }.payload();
        p.extend_from_slice(&[0xAA, 0xBB]);
        assert_eq!(
            DeviceMessage::decode(&p),
            Ok(DeviceMessage::ReqLine { line: 7, err: 0 })
        );
    }

    #[test]
    fn short_and_unknown_are_reported() {
        assert!(matches!(
            DeviceMessage::decode(&[0x84, 0, 1]),
            Err(DecodeError::Short { id: 0x84, .. })
        ));
        assert_eq!(
            DeviceMessage::decode(&[0x99]),
            Err(DecodeError::UnknownId(0x99))
        );
        assert_eq!(DeviceMessage::decode(&[]), Err(DecodeError::Empty));
    }

    #[test]
    fn host_crc_is_checked() {
        let mut p = HostMessage::ReqInit { machine: 1 }.payload();
        p[2] ^= 0x55;
        assert!(matches!(
            HostMessage::decode(&p, 25),
            Err(DecodeError::BadCrc { id: 0x05, .. })
        ));
    }

    fn host_message() -> impl Strategy<Value = HostMessage> {
        prop_oneof![
            Just(HostMessage::ReqInfo),
            Just(HostMessage::ReqTest),
            Just(HostMessage::Quit),
            any::<u8>().prop_map(|machine| HostMessage::ReqInit { machine }),
            (any::<u8>(), any::<u8>(), any::<u8>()).prop_map(|(a, b, f)| HostMessage::ReqStart {
                start_needle: a,
                stop_needle: b,
                flags: f
            }),
            (
                any::<u8>(),
                any::<u8>(),
                any::<u8>(),
                proptest::collection::vec(any::<u8>(), 25)
            )
                .prop_map(|(line, color, flags, data)| HostMessage::CnfLine {
                    line,
                    color,
                    flags,
                    data
                }),
        ]
    }

    fn device_message() -> impl Strategy<Value = DeviceMessage> {
        prop_oneof![
            (
                any::<u8>(),
                any::<u8>(),
                any::<u8>(),
                any::<u8>(),
                "[a-z0-9.-]{0,15}"
            )
                .prop_map(|(api, major, minor, patch, suffix)| {
                    DeviceMessage::CnfInfo {
                        api,
                        major,
                        minor,
                        patch,
                        suffix,
                    }
                }),
            any::<u8>().prop_map(|err| DeviceMessage::CnfInit { err }),
            any::<u8>().prop_map(|err| DeviceMessage::CnfStart { err }),
            any::<u8>().prop_map(|err| DeviceMessage::CnfTest { err }),
            (any::<u8>(), any::<u8>()).prop_map(|(line, err)| DeviceMessage::ReqLine { line, err }),
            (
                any::<[u8; 3]>(),
                any::<u16>(),
                any::<u16>(),
                any::<[u8; 2]>(),
            )
                .prop_map(|(a, hl, hr, b)| DeviceMessage::IndState(IndState {
                    err: a[0],
                    fsm_state: a[1],
                    hall_left: hl,
                    hall_right: hr,
                    carriage: a[2],
                    position: b[0],
                    direction: b[1],
                })),
            "[ -~]{0,30}".prop_map(DeviceMessage::TestRes),
        ]
    }

    proptest! {
        #[test]
        fn host_round_trip(msg in host_message()) {
            prop_assert_eq!(HostMessage::decode(&msg.payload(), 25), Ok(msg));
        }

        #[test]
        fn device_round_trip(msg in device_message()) {
            prop_assert_eq!(DeviceMessage::decode(&msg.payload()), Ok(msg));
        }

        #[test]
        fn arbitrary_payloads_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..64)) {
            let _ = DeviceMessage::decode(&bytes);
            let _ = HostMessage::decode(&bytes, 25);
            let _ = HostMessage::decode(&bytes, 14);
        }
    }
}
