//! How the driver gets a board into a known-fresh state before a job.
//!
//! The AYAB firmware keeps state across jobs that `quit` and `reqInit` do not clear (observed
//! on the firmware itself, see `firmware-protocols/ayab-api-v6.md` §3): it sends the first line
//! request only once per power-up, and leftover flags can make it report ready without a turn
//! mark and count a line as knitted during the positioning move. Only a reset or a power cycle
//! gives a clean board, so the driver resets the board every time it opens the port for a
//! job (the start, and every reconnect: the board's state is then unknown).

use std::str::FromStr;
use std::time::Duration;

use serde::{Deserialize, Serialize};

/// How the board is reset before a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ResetMethod {
    /// Pulse DTR on open (an Arduino Uno's auto-reset), then wait for the boot. The default.
    #[default]
    Dtr,
    /// For boards that do not reset on DTR (no auto-reset capacitor, the reset jumper cut, a
    /// Mega with auto-reset disabled): before each job the operator is asked to switch the
    /// board off and on (unplug and replug its USB cable) and to confirm.
    PowerCycle,
    /// No reset. Only for a board that was just powered up: a used board knits the second job
    /// wrong. The driver still notices a board that does not send its first line request and
    /// asks for a power cycle.
    None,
}

impl FromStr for ResetMethod {
    type Err = String;

    fn from_str(s: &str) -> Result<ResetMethod, String> {
        match s {
            "dtr" => Ok(ResetMethod::Dtr),
            "power-cycle" => Ok(ResetMethod::PowerCycle),
            "none" => Ok(ResetMethod::None),
            other => Err(format!(
                "unknown reset method `{other}`: use dtr, power-cycle or none"
            )),
        }
    }
}

impl std::fmt::Display for ResetMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ResetMethod::Dtr => "dtr",
            ResetMethod::PowerCycle => "power-cycle",
            ResetMethod::None => "none",
        })
    }
}

/// The board reset of a job.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BoardOptions {
    pub reset: ResetMethod,
    /// How long DTR is held low.
    pub dtr_pulse: Duration,
    /// How long the board needs after a reset before the firmware answers (an Uno's
    /// bootloader waits about a second for an upload first). The handshake retries after it.
    pub boot: Duration,
}

impl Default for BoardOptions {
    fn default() -> BoardOptions {
        BoardOptions {
            reset: ResetMethod::Dtr,
            dtr_pulse: Duration::from_millis(100),
            boot: Duration::from_millis(2000),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reset_methods_parse_and_print() {
        for m in [ResetMethod::Dtr, ResetMethod::PowerCycle, ResetMethod::None] {
            assert_eq!(m.to_string().parse::<ResetMethod>(), Ok(m));
        }
        assert!("reboot".parse::<ResetMethod>().is_err());
        assert_eq!(
            serde_json::to_string(&ResetMethod::PowerCycle).unwrap(),
            "\"power-cycle\""
        );
    }
}
