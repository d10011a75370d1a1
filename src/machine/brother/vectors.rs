//! Codec tests driven by `firmware-protocols/test-vectors.txt`.

use std::collections::HashMap;

use super::message::{DecodeError, DeviceMessage, HostMessage, IndState};
use super::slip::SlipDecoder;

const VECTORS: &str = include_str!("../../../firmware-protocols/test-vectors.txt");

fn hex_bytes(text: &str) -> Vec<u8> {
    let compact: String = text.chars().filter(|c| !c.is_whitespace()).collect();
    (0..compact.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&compact[i..i + 2], 16).expect("vector hex is valid"))
        .collect()
}

struct Meaning<'a> {
    name: &'a str,
    fields: HashMap<&'a str, &'a str>,
}

impl Meaning<'_> {
    fn num(&self, key: &str) -> u16 {
        self.fields[key].parse().expect("vector field is a number")
    }
    fn u8(&self, key: &str) -> u8 {
        u8::try_from(self.num(key)).expect("vector field fits a byte")
    }
}

fn parse_meaning(text: &str) -> Meaning<'_> {
    let mut parts = text.split_whitespace();
    let name = parts.next().expect("vector has a meaning");
    let fields = parts
        .filter_map(|p| p.split_once('='))
        .collect::<HashMap<_, _>>();
    Meaning { name, fields }
}

fn host_message(m: &Meaning) -> HostMessage {
    match m.name {
        "reqInfo" => HostMessage::ReqInfo,
        "reqTest" => HostMessage::ReqTest,
        "quit" => HostMessage::Quit,
        "reqInit" => HostMessage::ReqInit {
            machine: m.u8("machine"),
        },
        "reqStart" => HostMessage::ReqStart {
            start_needle: m.u8("start"),
            stop_needle: m.u8("stop"),
            flags: m.u8("flags"),
        },
        "cnfLine" => HostMessage::CnfLine {
            line: m.u8("line"),
            color: m.u8("color"),
            flags: m.u8("flags"),
            data: hex_bytes(m.fields["data"]),
        },
        other => panic!("unknown host vector {other}"),
    }
}

fn device_message(m: &Meaning) -> DeviceMessage {
    match m.name {
        "cnfInfo" => DeviceMessage::CnfInfo {
            api: m.u8("api"),
            major: m.u8("major"),
            minor: m.u8("minor"),
            patch: m.u8("patch"),
            suffix: m.fields["suffix"].to_string(),
        },
        "cnfInit" => DeviceMessage::CnfInit { err: m.u8("err") },
        "cnfStart" => DeviceMessage::CnfStart { err: m.u8("err") },
        "cnfTest" => DeviceMessage::CnfTest { err: m.u8("err") },
        "reqLine" => DeviceMessage::ReqLine {
            line: m.u8("line"),
            err: m.u8("err"),
        },
        "indState" => DeviceMessage::IndState(IndState {
            err: m.u8("err"),
            fsm_state: m.u8("state"),
            hall_left: m.num("hall_left"),
            hall_right: m.num("hall_right"),
            carriage: m.u8("carriage"),
            position: m.u8("position"),
            direction: m.u8("direction"),
        }),
        "testRes" => DeviceMessage::TestRes(m.fields["text"].replace('_', " ")),
        other => panic!("unknown device vector {other}"),
    }
}

fn drop_reason(err: &DecodeError) -> &'static str {
    match err {
        DecodeError::Empty => "empty",
        DecodeError::Short { .. } => "short",
        DecodeError::UnknownId(_) => "unknown",
        DecodeError::BadCrc { .. } => "bad-crc",
    }
}

#[test]
fn every_vector_holds() {
    let mut checked = 0;
    for (n, line) in VECTORS.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = line.split('|').map(str::trim).collect();
        assert_eq!(cols.len(), 4, "line {}: four columns", n + 1);
        let (dir, mode, frame, meaning) = (cols[0], cols[1], hex_bytes(cols[2]), cols[3]);
        let mut slip = SlipDecoder::new(1024);
        let payloads = slip.push_collect(&frame);
        assert_eq!(payloads.len(), 1, "line {}: one frame", n + 1);
        let payload = &payloads[0];
        let m = parse_meaning(meaning);
        let line_bytes = m.fields.get("bytes").map_or(25, |b| b.parse().unwrap());
        if m.name == "drop" {
            let reason = m
                .fields
                .keys()
                .next()
                .copied()
                .unwrap_or_else(|| meaning.split_whitespace().nth(1).expect("drop reason"));
            let err = match dir {
                "H" => HostMessage::decode(payload, line_bytes).unwrap_err(),
                _ => DeviceMessage::decode(payload).unwrap_err(),
            };
            assert_eq!(drop_reason(&err), reason, "line {}", n + 1);
        } else if dir == "H" {
            let msg = host_message(&m);
            assert_eq!(
                HostMessage::decode(payload, line_bytes),
                Ok(msg.clone()),
                "line {}",
                n + 1
            );
            if mode == "encode" {
                assert_eq!(msg.frame(), frame, "line {}", n + 1);
            }
        } else {
            let msg = device_message(&m);
            assert_eq!(
                DeviceMessage::decode(payload),
                Ok(msg.clone()),
                "line {}",
                n + 1
            );
            if mode == "encode" {
                assert_eq!(msg.frame(), frame, "line {}", n + 1);
            }
        }
        checked += 1;
    }
    assert!(checked >= 20, "only {checked} vectors read");
}
