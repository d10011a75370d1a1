//! Fault injection: what the mock does wrong, and on which line.
//!
//! Written `kind@line` or `kind@line:millis`, e.g. `corrupt-crc@7`, `delay-req@9:300`,
//! `unplug@40:500`. `line` counts line requests from 0 since reqStart (across the u8 wrap);
//! each fault fires once.

use std::fmt;
use std::str::FromStr;

/// One kind of fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// The host's first cnfLine for the line is lost on the wire.
    DropFrame,
    /// The host's first cnfLine for the line arrives with a wrong CRC (dropped silently).
    CorruptCrc,
    /// The device sends the line request `ms` late.
    DelayRequest { ms: u64 },
    /// The device never sends this line request.
    SwallowRequest,
    /// The device sends the line request twice.
    DuplicateRequest,
    /// The device sends the request with a wrong line number (line + 5).
    OutOfSequence,
    /// The board is unplugged mid-row, and plugged back in after `ms`.
    Unplug { ms: u64 },
    /// The carriage stops mid-row and stays stuck until cleared.
    Jam,
    /// A busy host or USB link: every device frame from this request on is held back `ms`
    /// and delivered together in a later read, and the operator does not wait for the beep on
    /// this pass (the carriage enters the needles before the row can arrive).
    SlowHost { ms: u64 },
    /// The operator waits at most `ms` for the beep before this line's pass (0: not at all),
    /// then enters the needles with whatever the board holds.
    Impatient { ms: u64 },
    /// A busy host during init: every device frame from the cnfInit on is held back `ms`.
    /// Here `line` counts accepted reqInit frames since the mock started (0: the first), not
    /// line requests.
    SlowInit { ms: u64 },
}

/// One planned fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fault {
    pub kind: FaultKind,
    pub line: u64,
}

/// Every fault of a mock run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FaultPlan {
    pub faults: Vec<Fault>,
}

impl FaultPlan {
    pub fn none() -> FaultPlan {
        FaultPlan::default()
    }

    pub fn with(mut self, kind: FaultKind, line: u64) -> FaultPlan {
        self.faults.push(Fault { kind, line });
        self
    }
}

/// A fault spec that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error, miette::Diagnostic)]
#[error("bad fault `{spec}`: {reason}")]
#[diagnostic(help(
    "write kind@line or kind@line:millis; kinds: drop-frame, corrupt-crc, delay-req:MS, \
     swallow-req, dup-req, out-of-sequence, unplug:MS, jam, slow-host:MS, impatient:MS, \
     slow-init:MS (line = the n-th accepted reqInit)"
))]
pub struct FaultParseError {
    pub spec: String,
    pub reason: String,
}

impl FromStr for Fault {
    type Err = FaultParseError;

    fn from_str(spec: &str) -> Result<Fault, FaultParseError> {
        let fail = |reason: &str| FaultParseError {
            spec: spec.to_string(),
            reason: reason.to_string(),
        };
        let (kind, rest) = spec.split_once('@').ok_or_else(|| fail("no `@line`"))?;
        let (line, ms) = match rest.split_once(':') {
            Some((l, ms)) => (l, Some(ms)),
            None => (rest, None),
        };
        let line: u64 = line.parse().map_err(|_| fail("the line is not a number"))?;
        let ms = ms
            .map(|m| {
                m.parse::<u64>()
                    .map_err(|_| fail("the delay is not a number of ms"))
            })
            .transpose()?;
        let kind = match kind {
            "drop-frame" => FaultKind::DropFrame,
            "corrupt-crc" => FaultKind::CorruptCrc,
            "delay-req" => FaultKind::DelayRequest {
                ms: ms.unwrap_or(500),
            },
            "swallow-req" => FaultKind::SwallowRequest,
            "dup-req" => FaultKind::DuplicateRequest,
            "out-of-sequence" => FaultKind::OutOfSequence,
            "unplug" => FaultKind::Unplug {
                ms: ms.unwrap_or(500),
            },
            "jam" => FaultKind::Jam,
            "impatient" => FaultKind::Impatient {
                ms: ms.unwrap_or(0),
            },
            "slow-host" => FaultKind::SlowHost {
                ms: ms.unwrap_or(370),
            },
            "slow-init" => FaultKind::SlowInit {
                ms: ms.unwrap_or(300),
            },
            _ => return Err(fail("unknown kind")),
        };
        Ok(Fault { kind, line })
    }
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let line = self.line;
        match self.kind {
            FaultKind::DropFrame => write!(f, "drop-frame@{line}"),
            FaultKind::CorruptCrc => write!(f, "corrupt-crc@{line}"),
            FaultKind::DelayRequest { ms } => write!(f, "delay-req@{line}:{ms}"),
            FaultKind::SwallowRequest => write!(f, "swallow-req@{line}"),
            FaultKind::DuplicateRequest => write!(f, "dup-req@{line}"),
            FaultKind::OutOfSequence => write!(f, "out-of-sequence@{line}"),
            FaultKind::Unplug { ms } => write!(f, "unplug@{line}:{ms}"),
            FaultKind::Jam => write!(f, "jam@{line}"),
            FaultKind::SlowHost { ms } => write!(f, "slow-host@{line}:{ms}"),
            FaultKind::Impatient { ms } => write!(f, "impatient@{line}:{ms}"),
            FaultKind::SlowInit { ms } => write!(f, "slow-init@{line}:{ms}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_prints_back() {
        for spec in [
            "drop-frame@3",
            "corrupt-crc@7",
            "delay-req@9:300",
            "swallow-req@4",
            "dup-req@2",
            "out-of-sequence@6",
            "unplug@40:500",
            "jam@12",
            "slow-host@8:370",
            "impatient@5:100",
            "slow-init@0:300",
        ] {
            let f: Fault = spec.parse().unwrap();
            assert_eq!(f.to_string(), spec);
        }
        assert!("jam".parse::<Fault>().is_err());
        assert!("melt@3".parse::<Fault>().is_err());
        assert!("jam@x".parse::<Fault>().is_err());
    }
}
