//! The firmware side of the AYAB protocol, a carriage and the operator who pushes it, in
//! virtual time (nanoseconds since the mock started). Pure: bytes and time in, frames and
//! pass records out — the pty layer (`super`) does the IO.
//!
//! The firmware is modelled as the AYAB firmware's source and
//! `/work/shared/reference/brother-ayab-protocol.md` ("Observed on the firmware itself")
//! describe it, including what a host must cope with:
//! - a state change asked for by a command takes effect only after the firmware's next loop
//!   pass ([`DeviceOptions::loop_ns`]): `quit` and `reqInit` back to back get `cnfInit` `EF`;
//! - the first line request after `cnfStart` comes once per power-up (the `first run` flag is
//!   set only at boot); a board that knitted before requests line 0 only after a traversal;
//! - `quit` and `reqInit` leave state behind: the last hall sensor seen, the "worked on line"
//!   flag, and the encoder counter reset to 0 without a turn mark, so a used board can report
//!   ready past position 30 without one and request a line at once;
//! - it goes ready only past position 30 (28 at the left turn mark + 2 of slop) moving right,
//!   or below 225 moving left;
//! - every long-enough cnfLine is copied into the line buffer before its CRC and line number
//!   are checked; it re-requests a line only while a request is outstanding;
//! - a position report on every encoder step with continuous reporting (or every
//!   [`DeviceOptions::report_every`] steps, a documented rate option);
//! - 16 solenoids set as the carriage moves; on quit they keep their last state, so the rest
//!   of a pass gets a repeating 16-needle pattern;
//! - cnfInfo's 22nd byte is not initialised;
//! - after lastLine one more blank pass before it returns to init;
//! - a DTR pulse or a power cycle resets it: it boots (nothing answered) and starts afresh.
//!
//! The carriage: `phys` is its true position in encoder steps (the left turn mark at 28, the
//! right one at 227); the firmware's own counter (`enc`) only matches it after a turn mark.
//! A needle is selected when the carriage passes it if its solenoid (needle mod 16) is on at
//! that moment, so a row that arrives mid-pass, a corrupted row or frozen solenoids show up in
//! the pass record needle by needle.
//!
//! The operator ([`Operator`]): after a successful reqInit they move the carriage towards the
//! nearer turn mark, across it and back until the board is ready; they knit back and forth
//! over the working needles, turning just past the end-of-line margin; at every turn a careful
//! operator waits for the beep of an accepted line (for ever, or [`DeviceOptions::patience`]);
//! when the board stops mid-row (quit, reset, power loss, a cleared jam on a stopped board)
//! they push the carriage out of the needles.

use serde::Serialize;

use super::fault::{Fault, FaultKind, FaultPlan};
use crate::machine::brother::message::{crc8, DeviceMessage, DropCounts, HostMessage, IndState};
use crate::machine::brother::protocol::{
    carriage, direction, err, id, selection_offset, start_flags, FirmwareState, MachineSpec,
    API_VERSION, LEFT_HALL_POSITION, LINE_FLAG_LAST, RIGHT_HALL_POSITION,
};

/// The firmware goes ready this far past a turn mark (AYAB's GARTER_SLOP).
pub const READY_SLOP: i32 = 2;
/// Where the carriage rests at power-up: left of the left turn mark.
const PARK_POSITION: i32 = LEFT_HALL_POSITION - 8;
/// How far past a turn mark the operator goes before coming back during init.
const INIT_OVERSHOOT: i32 = 8;
/// How far past the end-of-line margin the operator pushes the carriage before turning.
const TURN_OVERSHOOT: i32 = 4;
/// The carriage cannot leave the bed (the u8 position counter's range).
const BED_END: i32 = 255;

/// One pass (a traversal of the working needles) the mock's carriage made.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct PassRecord {
    /// Traversals since the mock started.
    pub pass: u64,
    /// The firmware's line counter when the carriage entered the needles.
    pub line: u8,
    /// `"+"` left to right, `"-"` right to left.
    pub direction: String,
    /// Needles selected (to D) as the carriage passed them.
    pub selected: Vec<u16>,
    /// The carriage entered the needles before the board had accepted a row for this pass
    /// (or while the board was not knitting): the row is (partly) not the host's.
    pub late: bool,
    /// The pass was cut short (jam, quit, reset or power loss) and pushed out by hand.
    pub interrupted: bool,
}

/// What the device wants the IO layer to do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Output {
    /// Send this payload (SLIP-framed by the IO layer).
    Frame(Vec<u8>),
    /// A pass was knitted.
    Pass(PassRecord),
    /// Pull the plug now; plug back in after `ms` (then call [`Device::power_on`]).
    Unplug { ms: u64 },
    /// Hold every frame from here on back for `ms` and deliver them together later (a busy
    /// USB link or host).
    HoldOutput { ms: u64 },
}

/// Counters a test can check.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct DeviceStats {
    pub frames_received: u64,
    pub dropped_short: u64,
    pub dropped_unknown: u64,
    pub dropped_bad_crc: u64,
    pub dropped_by_fault: u64,
    /// Frames that arrived while the board was booting (or unpowered).
    pub dropped_while_booting: u64,
    /// cnfLine frames copied into the line buffer (before any check).
    pub lines_copied: u64,
    /// cnfLine frames with the requested number while no request was outstanding.
    pub duplicates_ignored: u64,
    pub rerequests: u64,
    pub lines_accepted: u64,
    /// cnfInit answers with `EF` (wrong machine state).
    pub init_refused_state: u64,
    /// reqInit frames accepted (cnfInit ok).
    pub inits_accepted: u64,
    /// cnfStart answers with `EF` (reqStart while the board was not ready).
    pub start_refused_state: u64,
    /// Jobs that ended with lastLine and went back to init.
    pub jobs_finished: u64,
    /// Resets by a DTR pulse.
    pub dtr_resets: u64,
    /// Boots (DTR resets and power-ups after a power cycle).
    pub boots: u64,
    /// Times the operator moved on without waiting for the beep.
    pub impatient_moves: u64,
    pub faults_fired: Vec<String>,
}

/// How the simulated board and operator behave.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceOptions {
    /// Carriage speed in needles (encoder steps) per second.
    pub speed: f64,
    /// With continuous reporting, a position report every this many encoder steps (1: every
    /// step, as the firmware does).
    pub report_every: u32,
    /// One pass of the firmware's main loop: a command's state change takes effect this long
    /// after it was received.
    pub loop_ns: u64,
    /// Time from a reset or power-up until the firmware answers.
    pub boot_ns: u64,
    /// The board resets when DTR is pulsed (an Arduino Uno's auto-reset); `false`: a board
    /// that ignores DTR.
    pub dtr_reset: bool,
    /// A careful operator waits at the turn for the beep of an accepted line; after this many
    /// ns they move on anyway (`None`: they wait as long as it takes).
    pub patience_ns: Option<u64>,
    /// The API version reported in cnfInfo.
    pub api: u8,
}

impl Default for DeviceOptions {
    fn default() -> DeviceOptions {
        DeviceOptions {
            speed: 150.0,
            report_every: 1,
            loop_ns: 1_000_000,
            boot_ns: 1_000_000_000,
            dtr_reset: true,
            patience_ns: None,
            api: API_VERSION,
        }
    }
}

/// A turn mark (hall sensor).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

/// What the operator is doing with the carriage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Operator {
    /// The carriage stands still.
    Resting,
    /// After reqInit: across the nearer turn mark and back until the board is ready.
    InitMove { crossed: bool },
    /// At a turn (or ready to start), waiting for the beep of an accepted line.
    /// `patience_ns`: this turn's own patience (a fault), else the operator's.
    WaitBeep {
        since_ns: u64,
        patience_ns: Option<u64>,
    },
    /// Knitting a traversal.
    Knitting,
    /// Stuck mid-row until the jam is cleared.
    Jammed,
    /// Pushing the carriage out of the needles after the board stopped mid-row.
    PushOut,
}

/// The simulated board, carriage and operator.
#[derive(Debug, Clone)]
pub struct Device {
    spec: MachineSpec,
    opts: DeviceOptions,
    step_ns: u64,
    faults: Vec<(Fault, bool)>,
    out: Vec<Output>,
    scheduled: Vec<(u64, Vec<u8>)>,
    pub stats: DeviceStats,
    info_noise: u8,

    // --- firmware (lost on reset) ---
    pub state: FirmwareState,
    /// A state change not yet applied, and when it applies.
    pending_state: Option<(FirmwareState, u64)>,
    /// Booting (or unpowered) until then: deaf and mute.
    boot_until: Option<u64>,
    powered: bool,
    first_run: bool,
    enc: u8,
    enc_dir: u8,
    fw_carriage: u8,
    hall_active: Option<Side>,
    last_hall: Option<Side>,
    start: i32,
    stop: i32,
    continuous: bool,
    counter: u8,
    /// Line requests since reqStart, across the u8 wrap (fault addressing).
    abs: u64,
    line_requested: bool,
    worked: bool,
    last_line: bool,
    line_buf: Vec<u8>,
    solenoids: [bool; 16],
    steps_since_report: u32,

    // --- the world ---
    phys: i32,
    dir: i32,
    pub operator: Operator,
    last_step_ns: u64,
    /// A line was accepted (the beep) since the carriage last entered the needles.
    beeped: bool,
    /// The next turn: the operator waits at most this long for the beep (a fault).
    impatient_turn: Option<u64>,
    /// Working needles physically in work (the last reqStart range).
    working: Option<(i32, i32)>,
    traversal: Option<Traversal>,
    traversals: u64,
    jam_cleared_at: Option<u64>,
    /// The board ended the job (lastLine done): the operator stops at the turn.
    end_of_job: bool,
}

/// A traversal of the working needles in progress.
#[derive(Debug, Clone)]
struct Traversal {
    dir: i32,
    line: u8,
    late: bool,
    interrupted: bool,
    selected: Vec<u16>,
}

impl Device {
    /// A powered-up device for `spec`.
    pub fn new(spec: MachineSpec, opts: DeviceOptions, faults: &FaultPlan) -> Device {
        let step_ns = (1e9 / opts.speed.max(1.0)).max(1.0) as u64;
        let mut d = Device {
            spec,
            opts,
            step_ns,
            faults: faults.faults.iter().map(|f| (*f, false)).collect(),
            out: Vec::new(),
            scheduled: Vec::new(),
            stats: DeviceStats::default(),
            info_noise: 0x5A,
            state: FirmwareState::WaitForMachine,
            pending_state: None,
            boot_until: None,
            powered: true,
            first_run: true,
            enc: 0,
            enc_dir: direction::UNKNOWN,
            fw_carriage: carriage::NONE,
            hall_active: None,
            last_hall: None,
            start: 0,
            stop: 0,
            continuous: false,
            counter: 255,
            abs: u64::MAX,
            line_requested: false,
            worked: false,
            last_line: false,
            line_buf: vec![0; spec.line_bytes()],
            solenoids: [false; 16],
            steps_since_report: 0,
            phys: PARK_POSITION,
            dir: 1,
            operator: Operator::Resting,
            last_step_ns: 0,
            beeped: false,
            impatient_turn: None,
            working: None,
            traversal: None,
            traversals: 0,
            jam_cleared_at: None,
            end_of_job: false,
        };
        d.boot_state();
        d
    }

    pub fn take_outputs(&mut self) -> Vec<Output> {
        std::mem::take(&mut self.out)
    }

    pub fn is_jammed(&self) -> bool {
        self.operator == Operator::Jammed
    }

    /// Is the firmware booting or unpowered?
    pub fn is_booting(&self) -> bool {
        !self.powered || self.boot_until.is_some()
    }

    /// The operator frees the carriage: on a board still knitting the row goes on, otherwise
    /// they push the carriage out of the needles.
    pub fn clear_jam(&mut self, now: u64) {
        if self.operator != Operator::Jammed {
            return;
        }
        self.jam_cleared_at = Some(now);
        self.last_step_ns = now;
        self.operator = if self.state == FirmwareState::Knit && !self.is_booting() {
            Operator::Knitting
        } else {
            if let Some(t) = self.traversal.as_mut() {
                t.interrupted = true;
            }
            Operator::PushOut
        };
    }

    /// DTR was pulsed: reset if the board resets on DTR.
    pub fn dtr_pulse(&mut self, now: u64) {
        if !self.opts.dtr_reset || !self.powered {
            return;
        }
        self.stats.dtr_resets += 1;
        self.reboot(now);
    }

    /// The power goes: the firmware stops, the solenoids drop out.
    pub fn power_off(&mut self, now: u64) {
        self.powered = false;
        self.solenoids = [false; 16];
        self.scheduled.clear();
        self.board_stopped_mid_row(now);
    }

    /// Power returns (after an unplug): the firmware boots afresh.
    pub fn power_on(&mut self, now: u64) {
        self.powered = true;
        self.reboot(now);
    }

    fn reboot(&mut self, now: u64) {
        self.stats.boots += 1;
        self.solenoids = [false; 16];
        self.scheduled.clear();
        self.pending_state = None;
        self.boot_until = Some(now + self.opts.boot_ns);
        self.board_stopped_mid_row(now);
    }

    /// The power-up state of every firmware variable.
    fn boot_state(&mut self) {
        self.state = FirmwareState::WaitForMachine;
        self.pending_state = None;
        self.first_run = true;
        self.enc = 0;
        self.enc_dir = direction::UNKNOWN;
        self.fw_carriage = carriage::NONE;
        self.hall_active = None;
        self.last_hall = None;
        self.continuous = false;
        self.counter = 255;
        self.line_requested = false;
        self.worked = false;
        self.last_line = false;
        self.line_buf.iter_mut().for_each(|b| *b = 0);
        self.solenoids = [false; 16];
    }

    /// The board no longer drives the row: a moving carriage is pushed out by hand.
    fn board_stopped_mid_row(&mut self, now: u64) {
        match self.operator {
            Operator::Knitting => {
                if let Some(t) = self.traversal.as_mut() {
                    t.interrupted = true;
                }
                self.operator = Operator::PushOut;
                self.last_step_ns = now;
            }
            Operator::InitMove { .. } | Operator::WaitBeep { .. } => {
                self.operator = Operator::Resting;
            }
            _ => {}
        }
    }

    fn send(&mut self, msg: DeviceMessage) {
        if self.is_booting() {
            return;
        }
        self.out.push(Output::Frame(msg.payload()));
    }

    /// Fires the first unfired fault matching `pred` on line `line`.
    fn take_fault(&mut self, line: u64, pred: impl Fn(FaultKind) -> bool) -> Option<FaultKind> {
        let (fault, fired) = self
            .faults
            .iter_mut()
            .find(|(f, fired)| !*fired && f.line == line && pred(f.kind))?;
        *fired = true;
        let kind = fault.kind;
        self.stats.faults_fired.push(fault.to_string());
        Some(kind)
    }

    fn set_state_later(&mut self, state: FirmwareState, now: u64) {
        self.pending_state = Some((state, now + self.opts.loop_ns));
    }

    /// Applies a pending state change and the boot end once their time has come, and runs
    /// what the firmware's loop does on entering a state.
    fn apply_due(&mut self, now: u64) {
        if let Some(t) = self.boot_until {
            if now >= t && self.powered {
                self.boot_until = None;
                self.boot_state();
            }
        }
        if self.is_booting() {
            return;
        }
        if let Some((state, at)) = self.pending_state {
            if now >= at {
                self.pending_state = None;
                self.enter(state, now);
            }
        }
    }

    fn enter(&mut self, state: FirmwareState, now: u64) {
        let was = self.state;
        self.state = state;
        match state {
            FirmwareState::Init if was == FirmwareState::WaitForMachine => {
                // The operator reads "move the carriage across a turn mark".
                if matches!(self.operator, Operator::Resting | Operator::WaitBeep { .. }) {
                    self.start_init_move(now);
                }
                self.check_ready();
            }
            FirmwareState::Knit => {
                if self.first_run {
                    self.first_run = false;
                    self.request_line(now);
                }
                if matches!(self.operator, Operator::Resting) {
                    self.operator = Operator::WaitBeep {
                        since_ns: now,
                        patience_ns: None,
                    };
                }
            }
            FirmwareState::WaitForMachine => {
                // quit: the solenoids keep their state; a carriage in the needles is pushed
                // out by the operator (the board no longer drives the row).
                self.board_stopped_mid_row(now);
            }
            _ => {}
        }
    }

    /// Towards the nearer turn mark, across it and back.
    fn start_init_move(&mut self, now: u64) {
        self.operator = Operator::InitMove { crossed: false };
        self.dir = if self.phys <= (LEFT_HALL_POSITION + RIGHT_HALL_POSITION) / 2 {
            -1
        } else {
            1
        };
        self.last_step_ns = now;
    }

    fn fw_needle(&self) -> Option<i32> {
        let offset = if self.fw_carriage == carriage::NONE || self.enc_dir == direction::UNKNOWN {
            0
        } else {
            selection_offset(self.enc_dir, self.fw_carriage)
        };
        let pos = i32::from(self.enc);
        match self.enc_dir {
            direction::RIGHT if pos >= offset => Some(pos - offset),
            direction::LEFT if pos <= BED_END - offset => Some(pos - offset),
            _ => None,
        }
    }

    fn phys_dir_byte(&self) -> u8 {
        if self.dir > 0 {
            direction::RIGHT
        } else {
            direction::LEFT
        }
    }

    /// The needle under the carriage's selector (physically).
    fn phys_needle(&self) -> i32 {
        self.phys - selection_offset(self.phys_dir_byte(), carriage::K)
    }

    fn ind_state(&mut self, error: u8) {
        let hall = |side: Side, active: Option<Side>| if active == Some(side) { 700 } else { 0 };
        let s = IndState {
            err: error,
            fsm_state: self.state as u8,
            hall_left: hall(Side::Left, self.hall_active),
            hall_right: hall(Side::Right, self.hall_active),
            carriage: self.fw_carriage,
            position: self.enc,
            direction: self.enc_dir,
        };
        self.send(DeviceMessage::IndState(s));
        self.steps_since_report = 0;
    }

    /// A payload from the host, received at `now` (call [`Device::advance`] first).
    pub fn on_payload(&mut self, now: u64, payload: &[u8]) {
        self.stats.frames_received += 1;
        self.apply_due(now);
        if self.is_booting() {
            self.stats.dropped_while_booting += 1;
            return;
        }
        let Some(&msg_id) = payload.first() else {
            return;
        };
        if msg_id == id::CNF_LINE {
            self.on_cnf_line(now, payload);
            return;
        }
        let msg = match HostMessage::decode(payload, self.spec.line_bytes()) {
            Ok(msg) => msg,
            Err(e) => {
                self.count_drop(&e);
                if let crate::machine::brother::message::DecodeError::BadCrc { id, .. } = e {
                    match id {
                        id::REQ_INIT => self.send(DeviceMessage::CnfInit {
                            err: err::CHECKSUM_ERROR,
                        }),
                        id::REQ_START => self.send(DeviceMessage::CnfStart {
                            err: err::CHECKSUM_ERROR,
                        }),
                        _ => {}
                    }
                }
                return;
            }
        };
        match msg {
            HostMessage::ReqInfo => {
                // strncpy leaves the 22nd byte as whatever was on the stack.
                self.info_noise = self.info_noise.wrapping_mul(37).wrapping_add(11);
                let mut p = DeviceMessage::CnfInfo {
                    api: self.opts.api,
                    major: 1,
                    minor: 0,
                    patch: 0,
                    suffix: "knitd-mock".to_string(),
                }
                .payload();
                if let Some(last) = p.last_mut() {
                    *last = self.info_noise;
                }
                if !self.is_booting() {
                    self.out.push(Output::Frame(p));
                }
            }
            HostMessage::ReqTest => {
                let ok = matches!(
                    self.state,
                    FirmwareState::WaitForMachine | FirmwareState::Init | FirmwareState::Ready
                );
                if ok {
                    self.set_state_later(FirmwareState::Test, now);
                }
                self.send(DeviceMessage::CnfTest {
                    err: if ok {
                        err::OK
                    } else {
                        err::WRONG_MACHINE_STATE
                    },
                });
            }
            HostMessage::Quit => self.set_state_later(FirmwareState::WaitForMachine, now),
            HostMessage::ReqInit { machine } => {
                self.line_buf.iter_mut().for_each(|b| *b = 0);
                if self.state != FirmwareState::WaitForMachine {
                    self.stats.init_refused_state += 1;
                    self.send(DeviceMessage::CnfInit {
                        err: err::WRONG_MACHINE_STATE,
                    });
                } else if machine != self.spec.code {
                    self.send(DeviceMessage::CnfInit {
                        err: err::MACHINE_TYPE_INVALID,
                    });
                } else {
                    // Encoders::init: the counter restarts at 0, the carriage is unknown; the
                    // last hall sensor seen and the knit flags are not touched.
                    self.enc = 0;
                    self.enc_dir = direction::UNKNOWN;
                    self.fw_carriage = carriage::NONE;
                    self.hall_active = None;
                    self.set_state_later(FirmwareState::Init, now);
                    let n = self.stats.inits_accepted;
                    self.stats.inits_accepted += 1;
                    if let Some(FaultKind::SlowInit { ms }) =
                        self.take_fault(n, |k| matches!(k, FaultKind::SlowInit { .. }))
                    {
                        self.out.push(Output::HoldOutput { ms });
                    }
                    self.send(DeviceMessage::CnfInit { err: err::OK });
                }
            }
            HostMessage::ReqStart {
                start_needle,
                stop_needle,
                flags,
            } => {
                self.line_buf.iter_mut().for_each(|b| *b = 0);
                if self.state != FirmwareState::Ready {
                    self.stats.start_refused_state += 1;
                    self.send(DeviceMessage::CnfStart {
                        err: err::WRONG_MACHINE_STATE,
                    });
                } else if start_needle >= stop_needle
                    || u16::from(stop_needle) >= self.spec.needle_count
                {
                    self.send(DeviceMessage::CnfStart {
                        err: err::NEEDLE_VALUE_INVALID,
                    });
                } else {
                    self.start = i32::from(start_needle);
                    self.stop = i32::from(stop_needle);
                    self.working = Some((self.start, self.stop));
                    self.continuous = flags & start_flags::CONTINUOUS_REPORTING != 0;
                    self.counter = 255;
                    self.abs = u64::MAX;
                    self.line_requested = false;
                    self.last_line = false;
                    // The operator waits for a new beep.
                    self.beeped = false;
                    self.set_state_later(FirmwareState::Knit, now);
                    self.send(DeviceMessage::CnfStart { err: err::OK });
                }
            }
            HostMessage::CnfLine { .. } => {}
        }
    }

    fn count_drop(&mut self, e: &crate::machine::brother::message::DecodeError) {
        let mut counts = DropCounts::default();
        counts.count(e);
        self.stats.dropped_short += counts.short;
        self.stats.dropped_unknown += counts.unknown_id;
        self.stats.dropped_bad_crc += counts.bad_crc;
    }

    /// h_cnfLine: copy into the line buffer first, then check the CRC, then the line number.
    fn on_cnf_line(&mut self, _now: u64, payload: &[u8]) {
        let lb = self.spec.line_bytes();
        let mut payload = payload.to_vec();
        if payload.len() >= lb + 5 && payload[1] == self.counter && self.line_requested {
            match self.take_fault(self.abs, |k| {
                matches!(k, FaultKind::DropFrame | FaultKind::CorruptCrc)
            }) {
                Some(FaultKind::DropFrame) => {
                    self.stats.dropped_by_fault += 1;
                    return;
                }
                Some(_) => {
                    // A bit flipped on the wire, in the middle of the working needles.
                    let mid = ((self.start + self.stop) / 2).max(0) as usize;
                    if let Some(b) = payload.get_mut(4 + mid / 8) {
                        *b ^= 1 << (mid % 8);
                    }
                }
                None => {}
            }
        }
        if payload.len() < lb + 5 {
            self.stats.dropped_short += 1;
            return;
        }
        self.line_buf.copy_from_slice(&payload[4..4 + lb]);
        self.stats.lines_copied += 1;
        if crc8(&payload[..4 + lb]) != payload[4 + lb] {
            self.stats.dropped_bad_crc += 1;
            return;
        }
        let (line, flags) = (payload[1], payload[3]);
        if !self.line_requested {
            if line == self.counter {
                self.stats.duplicates_ignored += 1;
            }
            return;
        }
        if line == self.counter {
            self.line_requested = false;
            self.stats.lines_accepted += 1;
            self.beeped = true;
            if flags & LINE_FLAG_LAST != 0 {
                self.last_line = true;
            }
        } else {
            self.stats.rerequests += 1;
            self.send(DeviceMessage::ReqLine {
                line: self.counter,
                err: err::OK,
            });
        }
    }

    /// reqLine(++counter).
    fn request_line(&mut self, now: u64) {
        self.counter = self.counter.wrapping_add(1);
        self.abs = self.abs.wrapping_add(1);
        self.line_requested = true;
        let line = self.abs;
        let req = DeviceMessage::ReqLine {
            line: self.counter,
            err: err::OK,
        };
        let kind = self.take_fault(line, |k| {
            matches!(
                k,
                FaultKind::DelayRequest { .. }
                    | FaultKind::SwallowRequest
                    | FaultKind::DuplicateRequest
                    | FaultKind::OutOfSequence
                    | FaultKind::SlowHost { .. }
            )
        });
        if let Some(FaultKind::Impatient { ms }) =
            self.take_fault(line, |k| matches!(k, FaultKind::Impatient { .. }))
        {
            self.impatient_turn = Some(ms * 1_000_000);
        }
        match kind {
            Some(FaultKind::DelayRequest { ms }) => {
                self.scheduled.push((now + ms * 1_000_000, req.payload()));
            }
            Some(FaultKind::SwallowRequest) => {}
            Some(FaultKind::DuplicateRequest) => {
                self.send(req.clone());
                self.send(req);
            }
            Some(FaultKind::OutOfSequence) => self.send(DeviceMessage::ReqLine {
                line: self.counter.wrapping_add(5),
                err: err::OK,
            }),
            Some(FaultKind::SlowHost { ms }) => {
                self.out.push(Output::HoldOutput { ms });
                self.impatient_turn = Some(0);
                self.send(req);
            }
            _ => self.send(req),
        }
    }

    fn can_move(&self) -> bool {
        match self.operator {
            Operator::InitMove { .. } | Operator::Knitting | Operator::PushOut => true,
            Operator::WaitBeep { .. } | Operator::Resting | Operator::Jammed => false,
        }
    }

    /// When [`Device::advance`] next has something to do.
    pub fn next_wakeup(&self) -> Option<u64> {
        let mut t: Option<u64> = None;
        let mut at = |x: u64| t = Some(t.map_or(x, |y: u64| y.min(x)));
        if self.can_move() {
            at(self.last_step_ns + self.step_ns);
        }
        if let Operator::WaitBeep {
            since_ns,
            patience_ns,
        } = self.operator
        {
            if self.beeped && self.state == FirmwareState::Knit && !self.is_booting() {
                // The beep came: the operator goes at once.
                at(self.last_step_ns);
            } else if let Some(p) = patience_ns.or(self.opts.patience_ns) {
                at(since_ns + p);
            }
        }
        if let Some((_, a)) = self.pending_state {
            at(a);
        }
        if let Some(b) = self.boot_until {
            at(b);
        }
        for (s, _) in &self.scheduled {
            at(*s);
        }
        t
    }

    /// Moves the carriage and runs the firmware up to `now`.
    pub fn advance(&mut self, now: u64) {
        loop {
            self.apply_due(now);
            self.check_operator(now);
            if !(self.can_move() && self.last_step_ns + self.step_ns <= now) {
                break;
            }
            self.last_step_ns += self.step_ns;
            let t = self.last_step_ns;
            // State changes due before this step happen first.
            self.apply_due(t);
            self.step(t);
        }
        if !self.can_move() {
            // Time spent standing still is not owed as steps later.
            self.last_step_ns = now;
        }
        let (due, later): (Vec<_>, Vec<_>) = self.scheduled.drain(..).partition(|(t, _)| *t <= now);
        self.scheduled = later;
        for (_, payload) in due {
            if !self.is_booting() {
                self.out.push(Output::Frame(payload));
            }
        }
    }

    /// The operator's decisions that do not need a step: start after the beep, run out of
    /// patience.
    fn check_operator(&mut self, now: u64) {
        if let Operator::WaitBeep {
            since_ns,
            patience_ns,
        } = self.operator
        {
            let knitting = self.state == FirmwareState::Knit && !self.is_booting();
            let out_of_patience = patience_ns
                .or(self.opts.patience_ns)
                .is_some_and(|p| now >= since_ns + p);
            if (knitting && self.beeped) || out_of_patience {
                if !(knitting && self.beeped) {
                    self.stats.impatient_moves += 1;
                }
                self.operator = Operator::Knitting;
                self.last_step_ns = now;
                // Towards the other side of the working needles.
                if let Some((lo, hi)) = self.working {
                    let n = self.phys_needle();
                    if n < lo {
                        self.dir = 1;
                    } else if n > hi {
                        self.dir = -1;
                    }
                }
            }
        }
    }

    fn step(&mut self, now: u64) {
        if let Operator::InitMove { crossed } = self.operator {
            let mark = if self.dir < 0 {
                LEFT_HALL_POSITION
            } else {
                RIGHT_HALL_POSITION
            };
            let beyond = (self.phys - mark) * self.dir;
            if (crossed && beyond >= INIT_OVERSHOOT) || self.phys <= 0 || self.phys >= BED_END {
                self.dir = -self.dir;
            } else if beyond >= 0 && !crossed {
                self.operator = Operator::InitMove { crossed: true };
            }
        }
        self.phys = (self.phys + self.dir).clamp(0, BED_END);
        if !self.is_booting() {
            self.encoder_step();
            self.firmware_on_step(now);
        }
        self.select_physically(now);
    }

    /// The encoder interrupt: the counter, the direction, the turn marks.
    fn encoder_step(&mut self) {
        self.enc_dir = self.phys_dir_byte();
        if self.dir > 0 {
            self.enc = self.enc.saturating_add(1);
        } else {
            self.enc = self.enc.saturating_sub(1);
        }
        self.hall_active = None;
        if self.phys == LEFT_HALL_POSITION {
            self.hall_active = Some(Side::Left);
            self.fw_carriage = carriage::K;
            self.enc = LEFT_HALL_POSITION as u8;
        } else if self.phys == RIGHT_HALL_POSITION {
            self.hall_active = Some(Side::Right);
            self.fw_carriage = carriage::K;
            self.enc = RIGHT_HALL_POSITION as u8;
        }
    }

    /// What the firmware's loop does when the position changed.
    fn firmware_on_step(&mut self, now: u64) {
        match self.state {
            FirmwareState::Init => self.check_ready(),
            FirmwareState::Knit => self.knit_step(now),
            _ => {}
        }
    }

    /// isReady: past the left turn mark moving right, or the right one moving left.
    fn check_ready(&mut self) {
        if self.state != FirmwareState::Init {
            return;
        }
        if let Some(h) = self.hall_active {
            self.last_hall = Some(h);
        }
        let pos = i32::from(self.enc);
        let passed_left = self.enc_dir == direction::RIGHT
            && self.last_hall == Some(Side::Left)
            && pos > LEFT_HALL_POSITION + READY_SLOP;
        let passed_right = self.enc_dir == direction::LEFT
            && self.last_hall == Some(Side::Right)
            && pos < RIGHT_HALL_POSITION - READY_SLOP;
        if passed_left || passed_right {
            self.solenoids = [false; 16];
            self.ind_state(err::OK);
            self.state = FirmwareState::Ready;
            if matches!(self.operator, Operator::InitMove { .. }) {
                self.operator = Operator::Resting;
            }
        }
    }

    fn knit_step(&mut self, now: u64) {
        if self.continuous {
            self.steps_since_report += 1;
            if self.steps_since_report >= self.opts.report_every.max(1) {
                self.ind_state(err::OK);
            }
        }
        let Some(pixel) = self.fw_needle() else {
            return;
        };
        let margin = i32::from(self.spec.end_of_line_margin);
        let solenoid = pixel.rem_euclid(16) as usize;
        if pixel >= self.start - margin && pixel <= self.stop + margin {
            if pixel >= self.start && pixel <= self.stop {
                self.worked = true;
            }
            let n = pixel as usize;
            self.solenoids[solenoid] = self
                .line_buf
                .get(n / 8)
                .is_some_and(|b| b >> (n % 8) & 1 == 1);
            return;
        }
        self.solenoids[solenoid] = false;
        if self.worked {
            self.worked = false;
            if !self.line_requested && !self.last_line {
                self.request_line(now);
            } else if self.last_line {
                // stopKnitting: beep, solenoids off, back to init (no message).
                self.state = FirmwareState::Init;
                self.solenoids = [false; 16];
                self.last_line = false;
                self.stats.jobs_finished += 1;
                self.end_of_job = true;
                self.check_ready();
            }
        }
    }

    /// The carriage passes a needle: it is selected if its solenoid is on.
    fn select_physically(&mut self, now: u64) {
        let Some((lo, hi)) = self.working else {
            return;
        };
        let n = self.phys_needle();
        let inside = n >= lo && n <= hi;
        if inside && self.traversal.is_none() {
            let entering_from = if self.dir > 0 { n == lo } else { n == hi };
            if entering_from {
                let knitting = self.state == FirmwareState::Knit && !self.is_booting();
                self.traversal = Some(Traversal {
                    dir: self.dir,
                    line: self.counter,
                    late: !knitting || self.line_requested,
                    interrupted: self.operator == Operator::PushOut,
                    selected: Vec::new(),
                });
                self.beeped = false;
            }
        }
        if let Some(t) = self.traversal.as_mut() {
            if inside && t.dir == self.dir && self.solenoids[n.rem_euclid(16) as usize] {
                t.selected.push(n as u16);
            }
            if self.operator == Operator::PushOut {
                t.interrupted = true;
            }
        }
        // Jam or unplug mid-row.
        if inside && self.operator == Operator::Knitting && n == (lo + hi) / 2 {
            if let Some(t) = self.traversal.as_ref() {
                let accepted = !self.line_requested && self.state == FirmwareState::Knit;
                if accepted && !t.late && !self.last_line {
                    let line = self.abs;
                    match self.take_fault(line, |k| {
                        matches!(k, FaultKind::Jam | FaultKind::Unplug { .. })
                    }) {
                        Some(FaultKind::Jam) => self.operator = Operator::Jammed,
                        Some(FaultKind::Unplug { ms }) => {
                            self.out.push(Output::Unplug { ms });
                            self.power_off(now);
                        }
                        _ => {}
                    }
                }
            }
        }
        // Working needles at the edge of the bed (0 or 199): the carriage stops at the end of
        // the bed, past the firmware's end-of-line margin but short of the overshoot.
        let margin = i32::from(self.spec.end_of_line_margin) + TURN_OVERSHOOT;
        let past = if self.dir > 0 {
            n > hi + margin || self.phys >= BED_END
        } else {
            n < lo - margin || self.phys <= 0
        };
        if past {
            if let Some(t) = self.traversal.take() {
                if t.dir == self.dir {
                    self.finish_traversal(t);
                } else {
                    self.traversal = Some(t);
                }
            }
            self.turn(now);
        }
    }

    fn finish_traversal(&mut self, mut t: Traversal) {
        t.selected.sort_unstable();
        t.selected.dedup();
        let record = PassRecord {
            pass: self.traversals,
            line: t.line,
            direction: if t.dir > 0 { "+" } else { "-" }.to_string(),
            selected: t.selected,
            late: t.late,
            interrupted: t.interrupted,
        };
        self.traversals += 1;
        self.out.push(Output::Pass(record));
    }

    /// The carriage is past the end-of-line margin: turn, and wait for the beep (or stop).
    fn turn(&mut self, now: u64) {
        match self.operator {
            Operator::Knitting => {
                self.dir = -self.dir;
                if self.end_of_job {
                    self.end_of_job = false;
                    self.operator = Operator::Resting;
                } else {
                    let patience_ns = self.impatient_turn.take();
                    self.operator = Operator::WaitBeep {
                        since_ns: now,
                        patience_ns,
                    };
                }
            }
            Operator::PushOut => {
                self.dir = -self.dir;
                self.operator = Operator::Resting;
                if self.state == FirmwareState::Init && !self.is_booting() {
                    // A reqInit came while the carriage was being pushed out.
                    self.start_init_move(now);
                }
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> MachineSpec {
        MachineSpec::from_code(1).unwrap()
    }

    fn opts() -> DeviceOptions {
        DeviceOptions {
            speed: 100_000.0,
            boot_ns: 1_000_000,
            ..DeviceOptions::default()
        }
    }

    fn frames(out: &[Output]) -> Vec<DeviceMessage> {
        out.iter()
            .filter_map(|o| match o {
                Output::Frame(p) => DeviceMessage::decode(p).ok(),
                _ => None,
            })
            .collect()
    }

    fn passes(out: &[Output]) -> Vec<PassRecord> {
        out.iter()
            .filter_map(|o| match o {
                Output::Pass(p) => Some(p.clone()),
                _ => None,
            })
            .collect()
    }

    fn line(n: u8, data: Vec<u8>, flags: u8) -> Vec<u8> {
        HostMessage::CnfLine {
            line: n,
            color: 0,
            flags,
            data,
        }
        .payload()
    }

    /// Runs the device until `until`, answering every request with a row that selects needle
    /// 60 + line (and lastLine from `last` on).
    fn drive(dev: &mut Device, from: u64, until: u64, answer: bool, last: u8) -> Vec<Output> {
        let mut all = Vec::new();
        let mut now = from;
        while now < until {
            now = dev.next_wakeup().unwrap_or(until).min(until).max(now + 1);
            dev.advance(now);
            let out = dev.take_outputs();
            for msg in frames(&out) {
                if let (true, DeviceMessage::ReqLine { line: n, .. }) = (answer, msg) {
                    let mut data = vec![0u8; 25];
                    let needle = 60 + usize::from(n);
                    if n < last {
                        data[needle / 8] |= 1 << (needle % 8);
                    }
                    let flags = if n >= last { LINE_FLAG_LAST } else { 0 };
                    dev.on_payload(now, &line(n, data, flags));
                }
            }
            all.extend(out);
            all.extend(dev.take_outputs());
        }
        all
    }

    const MS: u64 = 1_000_000;

    /// reqInit, the operator's move across the turn mark, reqStart over 60..139.
    fn start(dev: &mut Device, at: u64) -> (Vec<Output>, u64) {
        dev.on_payload(at, &HostMessage::Quit.payload());
        dev.on_payload(at + 5 * MS, &HostMessage::ReqInit { machine: 1 }.payload());
        let mut out = dev.take_outputs();
        out.extend(drive(dev, at + 5 * MS, at + 40 * MS, false, 255));
        dev.on_payload(
            at + 40 * MS,
            &HostMessage::ReqStart {
                start_needle: 60,
                stop_needle: 139,
                flags: 1,
            }
            .payload(),
        );
        out.extend(dev.take_outputs());
        (out, at + 40 * MS)
    }

    #[test]
    fn ready_only_past_thirty_then_the_first_request_once_per_power_up() {
        let mut dev = Device::new(spec(), opts(), &FaultPlan::none());
        let (out, t) = start(&mut dev, 0);
        let msgs = frames(&out);
        assert_eq!(msgs[0], DeviceMessage::CnfInit { err: 0 });
        let ready = msgs
            .iter()
            .find_map(|m| match m {
                DeviceMessage::IndState(s) if s.err == 0 => Some(*s),
                _ => None,
            })
            .expect("ready report");
        assert_eq!((ready.position, ready.direction), (31, direction::RIGHT));
        assert_eq!(ready.fsm_state, FirmwareState::Init as u8);
        // The first request comes a loop pass after cnfStart; knit 4 lines and the lastLine
        // row, then a second job on the same board.
        let out = drive(&mut dev, t, t + 200 * MS, true, 4);
        assert_eq!(
            frames(&out).first(),
            Some(&DeviceMessage::ReqLine { line: 0, err: 0 })
        );
        let p = passes(&out);
        assert_eq!(p.len(), 5, "4 rows and the blank end pass: {p:?}");
        for (i, r) in p[..4].iter().enumerate() {
            assert_eq!(r.selected, vec![60 + i as u16], "pass {i}");
            assert!(!r.late);
        }
        assert_eq!(dev.stats.jobs_finished, 1);
        let (out, t2) = start(&mut dev, t + 200 * MS);
        assert!(frames(&out).contains(&DeviceMessage::CnfStart { err: 0 }));
        let out = drive(&mut dev, t2, t2 + 50 * MS, false, 255);
        assert!(
            !frames(&out)
                .iter()
                .any(|m| matches!(m, DeviceMessage::ReqLine { .. })),
            "no first request on a used board"
        );
    }

    #[test]
    fn back_to_back_quit_and_init_get_ef() {
        let mut dev = Device::new(spec(), opts(), &FaultPlan::none());
        let (_, t) = start(&mut dev, 0);
        dev.advance(t + 3 * MS);
        dev.take_outputs();
        dev.on_payload(t + 3 * MS, &HostMessage::Quit.payload());
        dev.on_payload(t + 3 * MS, &HostMessage::ReqInit { machine: 1 }.payload());
        assert_eq!(
            frames(&dev.take_outputs()),
            vec![DeviceMessage::CnfInit { err: 0xEF }]
        );
        dev.on_payload(t + 5 * MS, &HostMessage::ReqInit { machine: 1 }.payload());
        assert_eq!(
            frames(&dev.take_outputs()),
            vec![DeviceMessage::CnfInit { err: 0 }]
        );
    }

    #[test]
    fn a_long_enough_frame_is_copied_before_the_crc_check() {
        let mut dev = Device::new(spec(), opts(), &FaultPlan::none());
        let (_, t) = start(&mut dev, 0);
        dev.advance(t + 3 * MS);
        dev.take_outputs();
        let mut data = vec![0u8; 25];
        data[12] = 0x10; // needle 100
        let mut bad = line(0, data, 0);
        let last = bad.len() - 1;
        bad[last] ^= 0xFF;
        dev.on_payload(t + 3 * MS, &bad);
        assert_eq!(dev.stats.dropped_bad_crc, 1);
        assert_eq!(dev.line_buf[12], 0x10, "the corrupted row is in the buffer");
        assert!(dev.line_requested, "but not accepted");
        // A wrong line number while a request is out: re-requested; none out: ignored.
        dev.on_payload(t + 3 * MS, &line(7, vec![0; 25], 0));
        assert_eq!(
            frames(&dev.take_outputs()),
            vec![DeviceMessage::ReqLine { line: 0, err: 0 }]
        );
        dev.on_payload(t + 3 * MS, &line(0, vec![0; 25], 0));
        dev.on_payload(t + 3 * MS, &line(9, vec![0xFF; 25], 0));
        assert!(
            dev.take_outputs().is_empty(),
            "no re-request without a request out"
        );
        assert_eq!(dev.line_buf[0], 0xFF, "copied all the same");
    }

    #[test]
    fn the_whole_bed_is_knitted_both_ways() {
        // Needle 199 moving right is position 241; the margin ends at 253, two steps short of
        // the bed's end: the operator turns there.
        let mut dev = Device::new(spec(), opts(), &FaultPlan::none());
        dev.on_payload(0, &HostMessage::ReqInit { machine: 1 }.payload());
        drive(&mut dev, 0, 40 * MS, false, 255);
        dev.on_payload(
            40 * MS,
            &HostMessage::ReqStart {
                start_needle: 0,
                stop_needle: 199,
                flags: 1,
            }
            .payload(),
        );
        let out = drive(&mut dev, 40 * MS, 400 * MS, true, 6);
        let p = passes(&out);
        assert_eq!(p.len(), 7, "6 rows and the blank end pass: {p:?}");
        let dirs: Vec<&str> = p.iter().map(|r| r.direction.as_str()).collect();
        assert_eq!(dirs, ["+", "-", "+", "-", "+", "-", "+"]);
        assert_eq!(dev.stats.jobs_finished, 1);
    }

    #[test]
    fn quit_freezes_the_solenoids_for_the_rest_of_the_pass() {
        // Slow enough that the quit (applied after a loop pass) lands mid-row.
        let slow = DeviceOptions {
            speed: 5_000.0,
            ..opts()
        };
        let mut dev = Device::new(spec(), slow, &FaultPlan::none());
        let (_, t) = start(&mut dev, 0);
        dev.advance(t + 3 * MS);
        dev.take_outputs();
        // Every needle of the row selected, then quit while the carriage is in the needles.
        dev.on_payload(t + 3 * MS, &line(0, vec![0xFF; 25], 0));
        let mut now = t + 3 * MS;
        while !(dev.traversal.is_some() && dev.phys_needle() >= 70) {
            now += dev.step_ns;
            dev.advance(now);
        }
        // Needles 60..=69 were set; after quit the solenoids keep the last 16 states.
        dev.on_payload(now, &HostMessage::Quit.payload());
        let out = drive(&mut dev, now, now + 100 * MS, false, 255);
        let p = passes(&out);
        assert_eq!(p.len(), 1);
        assert!(p[0].interrupted);
        let sel = &p[0].selected;
        assert!(sel.len() > 40, "the frozen pattern goes on: {sel:?}");
        assert_eq!(dev.state, FirmwareState::WaitForMachine);
    }

    #[test]
    fn info_has_an_uninitialised_last_byte() {
        let mut dev = Device::new(spec(), opts(), &FaultPlan::none());
        dev.on_payload(0, &HostMessage::ReqInfo.payload());
        dev.on_payload(0, &HostMessage::ReqInfo.payload());
        let out = dev.take_outputs();
        let raw: Vec<&Vec<u8>> = out
            .iter()
            .filter_map(|o| match o {
                Output::Frame(p) => Some(p),
                _ => None,
            })
            .collect();
        assert_eq!(raw[0].len(), 22);
        assert_ne!(raw[0][21], raw[1][21]);
        assert!(matches!(
            DeviceMessage::decode(raw[0]),
            Ok(DeviceMessage::CnfInfo { api: 6, .. })
        ));
    }

    #[test]
    fn a_dtr_pulse_reboots_a_board_that_resets_on_dtr() {
        let mut dev = Device::new(spec(), opts(), &FaultPlan::none());
        let (_, t) = start(&mut dev, 0);
        dev.dtr_pulse(t);
        assert!(dev.is_booting());
        dev.on_payload(t, &HostMessage::ReqInfo.payload());
        assert!(dev.take_outputs().is_empty(), "deaf while booting");
        dev.advance(t + 2 * MS);
        assert_eq!(dev.state, FirmwareState::WaitForMachine);
        assert!(dev.first_run);
        let mut deaf = Device::new(
            spec(),
            DeviceOptions {
                dtr_reset: false,
                ..opts()
            },
            &FaultPlan::none(),
        );
        deaf.dtr_pulse(0);
        assert!(!deaf.is_booting());
    }
}
