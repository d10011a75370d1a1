//! The firmware side of the AYAB protocol and a carriage model, in virtual time (nanoseconds
//! since the mock started). Pure: bytes and time in, frames and pass records out — the pty
//! layer (`super::pty`) does the IO.
//!
//! The carriage sweeps back and forth over the working range at `speed` needles per second.
//! Like a careful operator it waits at the turn for the next line (unless a `slow-host`
//! fault says otherwise). What it selects is recorded needle by needle as it passes them, so
//! a late line shows up as a pass that starts with the previous row's pattern.

use serde::Serialize;

use super::fault::{Fault, FaultKind, FaultPlan};
use crate::machine::brother::message::{DeviceMessage, DropCounts, HostMessage, IndState};
use crate::machine::brother::protocol::{
    carriage, direction, err, selection_offset, start_flags, FirmwareState, MachineSpec,
    API_VERSION, LEFT_HALL_POSITION, LINE_FLAG_LAST,
};

/// Continuous reporting sends an indState every this many carriage steps (besides entering
/// and leaving the working range).
const REPORT_EVERY: u32 = 32;
/// Where the operator puts the carriage after reqInit: left of the left hall sensor.
const PARK_POSITION: i32 = LEFT_HALL_POSITION - 8;
/// How far into the range the carriage is when a held-back (slow-host) request is released.
const SLOW_HOST_DEPTH: i32 = 4;

/// One pass the mock knitted.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct PassRecord {
    /// Line requests since reqStart (across the u8 wrap) — the device's own pass count.
    pub pass: u64,
    /// The line number on the wire.
    pub line: u8,
    /// `"+"` left to right, `"-"` right to left.
    pub direction: String,
    /// Needles selected (to D) as the carriage passed them.
    pub selected: Vec<u16>,
    /// The line arrived after the carriage entered the working range.
    pub late: bool,
}

/// What the device wants the IO layer to do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Output {
    /// Send this payload (SLIP-framed by the IO layer).
    Frame(Vec<u8>),
    /// A pass was knitted.
    Pass(PassRecord),
    /// Pull the plug now; plug back in after `ms` (then call [`Device::power_cycle`]).
    Unplug { ms: u64 },
}

/// Counters a test can check.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct DeviceStats {
    pub frames_received: u64,
    pub dropped_short: u64,
    pub dropped_unknown: u64,
    pub dropped_bad_crc: u64,
    pub dropped_by_fault: u64,
    pub duplicates_ignored: u64,
    pub rerequests: u64,
    pub lines_accepted: u64,
    /// Jobs that ended with lastLine and went back to init.
    pub jobs_finished: u64,
    pub faults_fired: Vec<String>,
}

/// The simulated board and carriage.
#[derive(Debug, Clone)]
pub struct Device {
    spec: MachineSpec,
    step_ns: u64,
    faults: Vec<(Fault, bool)>,
    pub state: FirmwareState,
    // Knit session.
    start: i32,
    stop: i32,
    continuous: bool,
    counter: u8,
    abs: u64,
    accepted: bool,
    data: Vec<u8>,
    last_line: bool,
    worked: bool,
    late: bool,
    selected: Vec<u16>,
    /// A request held back by a slow-host fault, released inside the range.
    held_request: bool,
    impatient: bool,
    // Carriage.
    pos: i32,
    dir: u8,
    moving: bool,
    waiting_for_line: bool,
    jammed: bool,
    last_step_ns: u64,
    steps_since_report: u32,
    out: Vec<Output>,
    scheduled: Vec<(u64, Vec<u8>)>,
    pub stats: DeviceStats,
}

impl Device {
    /// A device for `spec` whose carriage moves `speed` needles per second.
    pub fn new(spec: MachineSpec, speed: f64, faults: &FaultPlan) -> Device {
        let step_ns = (1e9 / speed.max(1.0)).max(1.0) as u64;
        Device {
            spec,
            step_ns,
            faults: faults.faults.iter().map(|f| (*f, false)).collect(),
            state: FirmwareState::WaitForMachine,
            start: 0,
            stop: 0,
            continuous: false,
            counter: 255,
            abs: 0,
            accepted: false,
            data: vec![0; spec.line_bytes()],
            last_line: false,
            worked: false,
            late: false,
            selected: Vec::new(),
            held_request: false,
            impatient: false,
            pos: PARK_POSITION,
            dir: direction::RIGHT,
            moving: false,
            waiting_for_line: false,
            jammed: false,
            last_step_ns: 0,
            steps_since_report: 0,
            out: Vec::new(),
            scheduled: Vec::new(),
            stats: DeviceStats::default(),
        }
    }

    pub fn take_outputs(&mut self) -> Vec<Output> {
        std::mem::take(&mut self.out)
    }

    pub fn is_jammed(&self) -> bool {
        self.jammed
    }

    /// The operator frees the carriage.
    pub fn clear_jam(&mut self, now: u64) {
        self.jammed = false;
        self.last_step_ns = now;
    }

    /// Power returns after an unplug: firmware state is lost, the carriage stays put.
    pub fn power_cycle(&mut self) {
        self.state = FirmwareState::WaitForMachine;
        self.moving = false;
        self.worked = false;
        self.accepted = false;
        self.last_line = false;
        self.held_request = false;
        self.scheduled.clear();
    }

    fn send(&mut self, msg: DeviceMessage) {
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

    fn needle(&self) -> i32 {
        self.pos - selection_offset(self.dir, carriage::K)
    }

    fn ind_state(&mut self, hall: u16) {
        let s = IndState {
            err: err::OK,
            fsm_state: self.state as u8,
            hall_left: hall,
            hall_right: 0,
            carriage: carriage::K,
            position: self.pos.clamp(0, 255) as u8,
            direction: self.dir,
        };
        self.send(DeviceMessage::IndState(s));
        self.steps_since_report = 0;
    }

    /// A payload from the host, received at `now` (call [`Device::advance`] first).
    pub fn on_payload(&mut self, now: u64, payload: &[u8]) {
        self.stats.frames_received += 1;
        let is_line_for = |d: &Device| {
            d.state == FirmwareState::Knit
                && payload.first() == Some(&0x42)
                && payload.get(1) == Some(&d.counter)
        };
        let mut payload = payload.to_vec();
        if is_line_for(self) {
            let line = self.abs;
            match self.take_fault(line, |k| {
                matches!(k, FaultKind::DropFrame | FaultKind::CorruptCrc)
            }) {
                Some(FaultKind::DropFrame) => {
                    self.stats.dropped_by_fault += 1;
                    return;
                }
                Some(_) => {
                    if let Some(crc) = payload.get_mut(4 + self.spec.line_bytes()) {
                        *crc ^= 0xA5;
                    }
                }
                None => {}
            }
        }
        let msg = match HostMessage::decode(&payload, self.spec.line_bytes()) {
            Ok(msg) => msg,
            Err(e) => {
                let mut counts = DropCounts::default();
                counts.count(&e);
                self.stats.dropped_short += counts.short;
                self.stats.dropped_unknown += counts.unknown_id;
                self.stats.dropped_bad_crc += counts.bad_crc;
                return;
            }
        };
        match msg {
            HostMessage::ReqInfo => self.send(DeviceMessage::CnfInfo {
                api: API_VERSION,
                major: 1,
                minor: 0,
                patch: 0,
                suffix: "knitd-mock".to_string(),
            }),
            HostMessage::ReqTest => {
                let ok = matches!(
                    self.state,
                    FirmwareState::WaitForMachine | FirmwareState::Ready | FirmwareState::Test
                );
                if ok {
                    self.state = FirmwareState::Test;
                }
                self.send(DeviceMessage::CnfTest {
                    err: if ok {
                        err::OK
                    } else {
                        err::WRONG_MACHINE_STATE
                    },
                });
            }
            HostMessage::Quit => {
                self.state = FirmwareState::WaitForMachine;
                self.moving = false;
                self.worked = false;
                self.held_request = false;
                self.scheduled.clear();
            }
            HostMessage::ReqInit { machine } => {
                if self.state != FirmwareState::WaitForMachine {
                    self.send(DeviceMessage::CnfInit {
                        err: err::WRONG_MACHINE_STATE,
                    });
                } else if machine != self.spec.code {
                    self.send(DeviceMessage::CnfInit {
                        err: err::MACHINE_TYPE_INVALID,
                    });
                } else {
                    self.send(DeviceMessage::CnfInit { err: err::OK });
                    self.state = FirmwareState::Init;
                    // The operator brings the carriage to the left turn mark and across it.
                    self.pos = PARK_POSITION;
                    self.dir = direction::RIGHT;
                    self.moving = true;
                    self.waiting_for_line = false;
                    self.last_step_ns = now;
                }
            }
            HostMessage::ReqStart {
                start_needle,
                stop_needle,
                flags,
            } => {
                if self.state != FirmwareState::Ready {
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
                    self.send(DeviceMessage::CnfStart { err: err::OK });
                    self.state = FirmwareState::Knit;
                    self.start = i32::from(start_needle);
                    self.stop = i32::from(stop_needle);
                    self.continuous = flags & start_flags::CONTINUOUS_REPORTING != 0;
                    self.counter = 255;
                    self.abs = u64::MAX;
                    self.data.iter_mut().for_each(|b| *b = 0);
                    self.last_line = false;
                    self.worked = false;
                    self.moving = true;
                    self.last_step_ns = now;
                    self.request_line(now);
                    self.waiting_for_line = !self.impatient;
                }
            }
            HostMessage::CnfLine {
                line, flags, data, ..
            } => {
                if self.state != FirmwareState::Knit {
                    return;
                }
                if line != self.counter && self.held_request {
                    // The request is still held back (slow-host fault): stay quiet.
                } else if line != self.counter {
                    self.stats.rerequests += 1;
                    self.send(DeviceMessage::ReqLine {
                        line: self.counter,
                        err: err::OK,
                    });
                } else if self.accepted || self.held_request {
                    self.stats.duplicates_ignored += 1;
                } else {
                    self.accepted = true;
                    self.stats.lines_accepted += 1;
                    self.data = data;
                    self.last_line = flags & LINE_FLAG_LAST != 0;
                    if self.waiting_for_line {
                        self.waiting_for_line = false;
                        self.last_step_ns = now;
                    }
                }
            }
        }
    }

    /// The counter increments before every request (255 → 0 for the first).
    fn request_line(&mut self, now: u64) {
        self.counter = self.counter.wrapping_add(1);
        self.abs = self.abs.wrapping_add(1);
        self.accepted = false;
        self.impatient = false;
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
                    | FaultKind::SlowHost
            )
        });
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
            Some(FaultKind::SlowHost) => {
                self.held_request = true;
                self.impatient = true;
            }
            _ => self.send(req),
        }
    }

    fn can_move(&self) -> bool {
        self.moving
            && !self.waiting_for_line
            && !self.jammed
            && matches!(self.state, FirmwareState::Init | FirmwareState::Knit)
    }

    /// Steps until the next step that may produce output.
    fn steps_to_event(&self) -> u64 {
        let mut best = u64::from(REPORT_EVERY.saturating_sub(self.steps_since_report).max(1));
        let d = if self.dir == direction::RIGHT { 1 } else { -1 };
        let here = match self.state {
            FirmwareState::Init => self.pos,
            _ => self.needle(),
        };
        let margin = i32::from(self.spec.end_of_line_margin);
        let mid = (self.start + self.stop) / 2;
        let targets: &[i32] = match self.state {
            FirmwareState::Init => &[LEFT_HALL_POSITION],
            _ => &[
                self.start,
                self.stop,
                self.start - margin - 1,
                self.stop + margin + 1,
                mid,
                self.start + SLOW_HOST_DEPTH,
                self.stop - SLOW_HOST_DEPTH,
            ],
        };
        for &t in targets {
            let dist = (t - here) * d;
            if dist > 0 {
                best = best.min(dist as u64);
            }
        }
        best
    }

    /// When [`Device::advance`] next has something to do.
    pub fn next_wakeup(&self) -> Option<u64> {
        let step = self
            .can_move()
            .then(|| self.last_step_ns + self.steps_to_event() * self.step_ns);
        let sched = self.scheduled.iter().map(|(t, _)| *t).min();
        match (step, sched) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Moves the carriage and releases scheduled frames up to `now`.
    pub fn advance(&mut self, now: u64) {
        while self.can_move() && self.last_step_ns + self.step_ns <= now {
            self.last_step_ns += self.step_ns;
            self.step(self.last_step_ns);
        }
        if !self.can_move() {
            // Time spent standing still is not owed as steps later.
            self.last_step_ns = now;
        }
        let (due, later): (Vec<_>, Vec<_>) = self.scheduled.drain(..).partition(|(t, _)| *t <= now);
        self.scheduled = later;
        for (_, payload) in due {
            self.out.push(Output::Frame(payload));
        }
    }

    fn step(&mut self, now: u64) {
        let d = if self.dir == direction::RIGHT { 1 } else { -1 };
        self.pos += d;
        self.steps_since_report += 1;
        match self.state {
            FirmwareState::Init
                if self.dir == direction::RIGHT && self.pos == LEFT_HALL_POSITION =>
            {
                // The left hall sensor sees a K carriage (reading above 600).
                self.ind_state(700);
                self.state = FirmwareState::Ready;
                self.moving = false;
            }
            FirmwareState::Knit => self.knit_step(now),
            _ => {}
        }
        if self.state == FirmwareState::Knit
            && self.continuous
            && self.steps_since_report >= REPORT_EVERY
        {
            self.ind_state(0);
        }
    }

    fn knit_step(&mut self, now: u64) {
        let needle = self.needle();
        let margin = i32::from(self.spec.end_of_line_margin);
        if (self.start..=self.stop).contains(&needle) {
            if !self.worked {
                self.worked = true;
                self.late = !self.accepted;
                self.selected.clear();
                if self.continuous {
                    self.ind_state(0);
                }
            }
            let n = needle as usize;
            if self.data.get(n / 8).is_some_and(|b| b >> (n % 8) & 1 == 1) {
                self.selected.push(needle as u16);
            }
            let depth = if self.dir == direction::RIGHT {
                needle - self.start
            } else {
                self.stop - needle
            };
            if self.held_request && depth >= SLOW_HOST_DEPTH {
                self.held_request = false;
                self.send(DeviceMessage::ReqLine {
                    line: self.counter,
                    err: err::OK,
                });
            }
            if needle == (self.start + self.stop) / 2 && self.accepted && !self.last_line {
                let line = self.abs;
                match self.take_fault(line, |k| {
                    matches!(k, FaultKind::Jam | FaultKind::Unplug { .. })
                }) {
                    Some(FaultKind::Jam) => self.jammed = true,
                    Some(FaultKind::Unplug { ms }) => {
                        self.out.push(Output::Unplug { ms });
                        self.moving = false;
                    }
                    _ => {}
                }
            }
            return;
        }
        let outside = needle < self.start - margin || needle > self.stop + margin;
        let moving_away = (self.dir == direction::RIGHT && needle > self.stop)
            || (self.dir == direction::LEFT && needle < self.start);
        if !(outside && moving_away) {
            return;
        }
        if self.worked {
            self.worked = false;
            if self.continuous {
                self.ind_state(0);
            }
            if self.last_line {
                // The blank row is done: solenoids off, beep, back to init, no message.
                self.state = FirmwareState::Init;
                self.moving = false;
                self.last_line = false;
                self.stats.jobs_finished += 1;
                return;
            }
            let mut selected = std::mem::take(&mut self.selected);
            selected.sort_unstable();
            selected.dedup();
            self.out.push(Output::Pass(PassRecord {
                pass: self.abs,
                line: self.counter,
                direction: if self.dir == direction::RIGHT {
                    "+"
                } else {
                    "-"
                }
                .to_string(),
                selected,
                late: self.late,
            }));
            self.request_line(now);
        }
        // Turn around; a careful operator waits here for the next line.
        self.dir = if self.dir == direction::RIGHT {
            direction::LEFT
        } else {
            direction::RIGHT
        };
        if !self.accepted && !self.impatient && !self.held_request {
            self.waiting_for_line = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::brother::slip::SlipDecoder;

    fn spec() -> MachineSpec {
        MachineSpec::from_code(1).unwrap()
    }

    fn frames(out: &[Output]) -> Vec<DeviceMessage> {
        out.iter()
            .filter_map(|o| match o {
                Output::Frame(p) => DeviceMessage::decode(p).ok(),
                _ => None,
            })
            .collect()
    }

    /// Runs the device to `until` ns, answering every request with `line_for(abs)`.
    fn drive(dev: &mut Device, until: u64, answer: bool) -> Vec<Output> {
        let mut all = Vec::new();
        let mut now = 0;
        while now < until {
            now = dev.next_wakeup().unwrap_or(until).min(until).max(now + 1);
            dev.advance(now);
            let out = dev.take_outputs();
            for msg in frames(&out) {
                if let (true, DeviceMessage::ReqLine { line, .. }) = (answer, msg) {
                    let mut data = vec![0u8; 25];
                    data[12] = line;
                    let cnf = HostMessage::CnfLine {
                        line,
                        color: 0,
                        flags: 0,
                        data,
                    };
                    dev.on_payload(now, &cnf.payload());
                }
            }
            all.extend(out);
            all.extend(dev.take_outputs());
        }
        all
    }

    fn start(dev: &mut Device) -> Vec<Output> {
        dev.on_payload(0, &HostMessage::ReqInit { machine: 1 }.payload());
        let mut out = drive(dev, 10_000_000, false);
        dev.on_payload(
            10_000_000,
            &HostMessage::ReqStart {
                start_needle: 90,
                stop_needle: 109,
                flags: 1,
            }
            .payload(),
        );
        out.extend(dev.take_outputs());
        out
    }

    #[test]
    fn init_waits_for_the_hall_sensor_then_requests_line_zero() {
        let mut dev = Device::new(spec(), 10_000.0, &FaultPlan::none());
        let out = start(&mut dev);
        let msgs = frames(&out);
        assert_eq!(msgs[0], DeviceMessage::CnfInit { err: 0 });
        assert!(matches!(
            msgs[1],
            DeviceMessage::IndState(IndState { err: 0, .. })
        ));
        assert_eq!(msgs[2], DeviceMessage::CnfStart { err: 0 });
        assert_eq!(msgs[3], DeviceMessage::ReqLine { line: 0, err: 0 });
        assert_eq!(dev.state, FirmwareState::Knit);
    }

    #[test]
    fn patient_carriage_knits_each_line_and_wraps_the_counter() {
        let mut dev = Device::new(spec(), 1_000_000.0, &FaultPlan::none());
        start(&mut dev);
        dev.advance(10_000_000);
        let mut data = vec![0u8; 25];
        data[12] = 0;
        dev.on_payload(
            10_000_000,
            &HostMessage::CnfLine {
                line: 0,
                color: 0,
                flags: 0,
                data,
            }
            .payload(),
        );
        let out = drive(&mut dev, 10_000_000 + 300 * 200_000, true);
        let passes: Vec<&PassRecord> = out
            .iter()
            .filter_map(|o| match o {
                Output::Pass(p) => Some(p),
                _ => None,
            })
            .collect();
        assert!(passes.len() > 260, "{} passes", passes.len());
        for (i, p) in passes.iter().enumerate() {
            assert_eq!(p.pass, i as u64);
            assert_eq!(p.line, i as u8);
            assert!(!p.late);
            // data[12] = line number: needles 96..=103 carry its bits.
            let expected: Vec<u16> = (96..=103)
                .filter(|n| (i as u8) >> (n - 96) & 1 == 1)
                .collect();
            assert_eq!(p.selected, expected, "pass {i}");
            assert_eq!(p.direction, if i % 2 == 0 { "+" } else { "-" });
        }
    }

    #[test]
    fn wrong_line_number_gets_a_rerequest_and_bad_crc_is_dropped() {
        let mut dev = Device::new(spec(), 10_000.0, &FaultPlan::none());
        start(&mut dev);
        let mut cnf = HostMessage::CnfLine {
            line: 3,
            color: 0,
            flags: 0,
            data: vec![0; 25],
        }
        .payload();
        dev.on_payload(1, &cnf);
        assert_eq!(
            frames(&dev.take_outputs()),
            vec![DeviceMessage::ReqLine { line: 0, err: 0 }]
        );
        cnf[1] = 0;
        let last = cnf.len() - 1;
        cnf[last] ^= 1;
        dev.on_payload(2, &cnf);
        assert!(dev.take_outputs().is_empty());
        assert_eq!(dev.stats.dropped_bad_crc, 1);
        let mut slip = SlipDecoder::new(63);
        assert!(slip.push_collect(&[0xC0, 0x42, 0xC0]).len() == 1);
    }
}
