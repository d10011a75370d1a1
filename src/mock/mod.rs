//! The mock machine: the firmware side of the AYAB protocol on a pseudo-terminal.
//!
//! [`MockMachine::start`] opens a pty (and optionally a stable symlink to it), then runs the
//! simulated board and carriage ([`device::Device`]) on its own thread, so it works the same
//! from a test, the daemon's demo or `knitd mock`. The host talks to it through the real
//! serial code path. It records every pass it knitted (`record`, JSONL) and every frame with
//! its timing (`transcript`, JSONL) for [`replay`].

pub mod device;
pub mod fault;
pub mod pty;
pub mod replay;
pub mod transcript;

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::mpsc;

pub use device::{DeviceOptions, DeviceStats, PassRecord};
pub use fault::{Fault, FaultKind, FaultPlan};

use crate::machine::brother::protocol::{
    id, FirmwareState, MachineSpec, FIRMWARE_MAX_ENCODED_FRAME,
};
use crate::machine::brother::slip::{self, SlipDecoder};
use device::{Device, Output};
use pty::{relink, Pty};
use transcript::{Transcript, TranscriptEntry};

/// What the mock simulates.
#[derive(Debug, Clone)]
pub struct MockConfig {
    /// AYAB machine code (1 for the KH868 board: 200 needles, 25-byte lines).
    pub machine_code: u8,
    /// Carriage speed in needles per second (a person knits at about 100–200).
    pub speed: f64,
    pub faults: FaultPlan,
    /// Write one JSON object per knitted pass here.
    pub record: Option<PathBuf>,
    /// Keep a symlink here pointing at the current pty (it moves on unplug/replug).
    pub link: Option<PathBuf>,
    /// Write every frame with its timing here (for replay).
    pub transcript: Option<PathBuf>,
    /// With continuous reporting, a position report every this many encoder steps. 1 is what
    /// the firmware does; more is a rate option for very fast simulated carriages.
    pub report_every: u32,
    /// The board resets when the host pulses DTR (an Arduino Uno does); `false` simulates a
    /// board that ignores DTR (it needs a power cycle instead).
    pub dtr_reset: bool,
    /// Time from a reset or power-up until the firmware answers (an Uno's bootloader waits
    /// about a second).
    pub boot: Duration,
    /// A careful operator waits at every turn for the beep of an accepted line; after this
    /// long they move on anyway (`None`: they wait as long as it takes).
    pub patience: Option<Duration>,
    /// Ask for real-time scheduling for the mock's thread (the bench: the device side must
    /// not be what is slow on a busy host).
    pub realtime: bool,
    /// The API version the firmware reports in cnfInfo (6: AYAB 1.0). Another value simulates a
    /// board flashed with a firmware whose frames this driver does not know.
    pub api: u8,
}

impl Default for MockConfig {
    fn default() -> MockConfig {
        MockConfig {
            machine_code: 1,
            speed: 150.0,
            faults: FaultPlan::none(),
            record: None,
            link: None,
            transcript: None,
            report_every: 1,
            dtr_reset: true,
            boot: Duration::from_millis(1000),
            patience: None,
            realtime: false,
            api: crate::machine::brother::protocol::API_VERSION,
        }
    }
}

impl MockConfig {
    fn device_options(&self) -> DeviceOptions {
        DeviceOptions {
            speed: self.speed,
            report_every: self.report_every.max(1),
            boot_ns: self.boot.as_nanos() as u64,
            dtr_reset: self.dtr_reset,
            patience_ns: self.patience.map(|p| p.as_nanos() as u64),
            api: self.api,
            ..DeviceOptions::default()
        }
    }
}

/// Errors of the mock machine.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum MockError {
    #[error("cannot set up a pseudo-terminal: {detail}")]
    #[diagnostic(help(
        "the system may be out of ptys (see /proc/sys/kernel/pty/max), or /dev/pts is not mounted"
    ))]
    Pty { detail: String },
    #[error("cannot create the link {path}: {detail}")]
    #[diagnostic(help("check that the folder exists and is writable"))]
    Link { path: PathBuf, detail: String },
    #[error("cannot write {path}: {detail}")]
    #[diagnostic(help("check that the folder exists and is writable"))]
    Output { path: PathBuf, detail: String },
    #[error("machine code {0} is not an AYAB machine (0, 1 or 2)")]
    #[diagnostic(help(
        "use 1 for the KH868 board and KH-930/940/965i, 0 for KH-910/950i, 2 for KH-270"
    ))]
    Machine(u8),
    #[error("the mock's thread did not start: {0}")]
    #[diagnostic(help("this is a bug; run again with RUST_LOG=debug"))]
    Thread(String),
}

/// What the mock has done so far.
#[derive(Debug, Clone)]
pub struct MockStatus {
    /// The current pty slave (changes after an unplug).
    pub pty_path: PathBuf,
    pub state: FirmwareState,
    pub passes: Vec<PassRecord>,
    pub stats: DeviceStats,
    /// reqLine written → matching cnfLine read, per answered request.
    pub response_times: Vec<Duration>,
    pub unplugs: u32,
    pub jammed: bool,
    /// The board is booting (after a reset or power-up) or unpowered.
    pub booting: bool,
    /// The mock loop has ended (stopped, or an IO error: see `error`).
    pub stopped: bool,
    pub error: Option<String>,
}

enum Control {
    ClearJam,
    PowerCycle { off: Duration },
    Stop,
}

/// A running mock machine. Dropping it stops the mock and removes its link.
pub struct MockMachine {
    status: Arc<Mutex<MockStatus>>,
    control: mpsc::UnboundedSender<Control>,
    link: Option<PathBuf>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl MockMachine {
    /// Opens the pty and starts the mock on its own thread.
    pub fn start(config: MockConfig) -> Result<MockMachine, MockError> {
        let spec = MachineSpec::from_code(config.machine_code)
            .ok_or(MockError::Machine(config.machine_code))?;
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let (control, control_rx) = mpsc::unbounded_channel();
        let link = config.link.clone();
        let thread = std::thread::Builder::new()
            .name("knitd-mock".into())
            .spawn(move || {
                if config.realtime {
                    if let Err(e) = crate::machine::brother::realtime::raise_current_thread() {
                        tracing::debug!(error = %e, "the mock runs at normal priority");
                    }
                }
                let runtime = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = ready_tx.send(Err(MockError::Thread(e.to_string())));
                        return;
                    }
                };
                runtime.block_on(run(config, spec, control_rx, ready_tx));
            })
            .map_err(|e| MockError::Thread(e.to_string()))?;
        let status = ready_rx
            .recv()
            .map_err(|e| MockError::Thread(e.to_string()))??;
        Ok(MockMachine {
            status,
            control,
            link,
            thread: Some(thread),
        })
    }

    /// The path a host should open: the link if there is one, else the pty.
    pub fn port(&self) -> PathBuf {
        self.link.clone().unwrap_or_else(|| self.status().pty_path)
    }

    pub fn status(&self) -> MockStatus {
        lock(&self.status).clone()
    }

    /// The operator frees a jammed carriage.
    pub fn clear_jam(&self) {
        let _ = self.control.send(Control::ClearJam);
    }

    /// The operator unplugs the board and plugs it back in after `off` (its pty goes away
    /// and a new one appears; the board boots afresh).
    pub fn power_cycle(&self, off: Duration) {
        let _ = self.control.send(Control::PowerCycle { off });
    }

    /// Polls the status until `pred` holds or `timeout` passes; returns whether it held.
    pub fn wait_until(&self, timeout: Duration, pred: impl Fn(&MockStatus) -> bool) -> bool {
        let end = Instant::now() + timeout;
        loop {
            if pred(&lock(&self.status)) {
                return true;
            }
            if Instant::now() >= end {
                return false;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Stops the mock and waits for its thread.
    pub fn stop(mut self) -> MockStatus {
        self.shutdown();
        self.status()
    }

    fn shutdown(&mut self) {
        let _ = self.control.send(Control::Stop);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(link) = &self.link {
            let _ = std::fs::remove_file(link);
        }
    }
}

impl Drop for MockMachine {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn lock(status: &Mutex<MockStatus>) -> std::sync::MutexGuard<'_, MockStatus> {
    // A panic while holding the lock leaves plain data behind; keep using it.
    status.lock().unwrap_or_else(|p| p.into_inner())
}

fn open_output(path: &Option<PathBuf>) -> Result<Option<BufWriter<File>>, MockError> {
    path.as_ref()
        .map(|p| {
            File::create(p)
                .map(BufWriter::new)
                .map_err(|e| MockError::Output {
                    path: p.clone(),
                    detail: e.to_string(),
                })
        })
        .transpose()
}

fn open_pty(link: &Option<PathBuf>) -> Result<Pty, MockError> {
    let pty = Pty::open()?;
    if let Some(link) = link {
        relink(link, &pty.slave_path)?;
    }
    Ok(pty)
}

/// No host has the slave open: check again after this.
const HOST_ABSENT_POLL: Duration = Duration::from_millis(5);
/// How often the mock looks at the host's DTR line (the slave's output speed).
const DTR_POLL: Duration = Duration::from_millis(2);
/// Device output the host has not read yet is kept up to this size, then dropped (a host
/// that holds the port open without reading).
const MAX_UNREAD: usize = 4 << 20;

/// Device output on its way to the host: held back (slow-host fault), then queued until the
/// pty takes it.
struct Outbox {
    held: Vec<u8>,
    hold_until: Option<tokio::time::Instant>,
    queued: Vec<u8>,
    dropped: u64,
}

impl Outbox {
    fn push(&mut self, bytes: &[u8]) {
        let target = if self.hold_until.is_some() {
            &mut self.held
        } else {
            &mut self.queued
        };
        if target.len() + bytes.len() > MAX_UNREAD {
            self.dropped += bytes.len() as u64;
            return;
        }
        target.extend_from_slice(bytes);
    }

    fn release_due(&mut self, now: tokio::time::Instant) {
        if self.hold_until.is_some_and(|t| now >= t) {
            self.hold_until = None;
            let held = std::mem::take(&mut self.held);
            self.push(&held);
        }
    }

    fn clear(&mut self) {
        self.held.clear();
        self.queued.clear();
        self.hold_until = None;
    }

    /// Writes what the pty takes now.
    fn flush(&mut self, pty: &Pty) {
        while !self.queued.is_empty() {
            match pty.try_write(&self.queued) {
                Ok(0) => return,
                Ok(n) => {
                    self.queued.drain(..n);
                }
                Err(_) => {
                    // No host: bytes nobody reads are lost, as on a real serial line.
                    self.queued.clear();
                    return;
                }
            }
        }
    }
}

async fn sleep_until_opt(t: Option<tokio::time::Instant>) {
    match t {
        Some(t) => tokio::time::sleep_until(t).await,
        None => std::future::pending().await,
    }
}

async fn run(
    config: MockConfig,
    spec: MachineSpec,
    mut control: mpsc::UnboundedReceiver<Control>,
    ready: std::sync::mpsc::Sender<Result<Arc<Mutex<MockStatus>>, MockError>>,
) {
    let setup = (|| {
        let pty = open_pty(&config.link)?;
        let record = open_output(&config.record)?;
        let transcript = open_output(&config.transcript)?;
        Ok::<_, MockError>((pty, record, transcript))
    })();
    let (mut pty, mut record, transcript) = match setup {
        Ok(s) => s,
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    let status = Arc::new(Mutex::new(MockStatus {
        pty_path: pty.slave_path.clone(),
        state: FirmwareState::WaitForMachine,
        passes: Vec::new(),
        stats: DeviceStats::default(),
        response_times: Vec::new(),
        unplugs: 0,
        jammed: false,
        booting: false,
        stopped: false,
        error: None,
    }));
    let _ = ready.send(Ok(status.clone()));

    let t0 = Instant::now();
    let now_ns = || t0.elapsed().as_nanos() as u64;
    let mut transcript = Transcript::new(transcript);
    let mut device = Device::new(spec, config.device_options(), &config.faults);
    let mut slip = SlipDecoder::new(FIRMWARE_MAX_ENCODED_FRAME);
    let mut requested_at: [Option<Instant>; 256] = [None; 256];
    let mut host_absent_until: Option<tokio::time::Instant> = None;
    let mut outbox = Outbox {
        held: Vec::new(),
        hold_until: None,
        queued: Vec::new(),
        dropped: 0,
    };
    let mut dtr_was_low = false;
    let mut next_dtr_poll = tokio::time::Instant::now();
    let mut buf = [0u8; 1024];
    let mut error = None;

    'main: loop {
        let wake = device
            .next_wakeup()
            .map(|ns| tokio::time::Instant::from_std(t0 + Duration::from_nanos(ns)));
        let may_read = host_absent_until.is_none_or(|t| tokio::time::Instant::now() >= t);
        let dtr_poll = may_read.then_some(next_dtr_poll);
        let want_write = !outbox.queued.is_empty();
        let mut got = 0;
        tokio::select! {
            r = pty.read(&mut buf), if may_read => match r {
                Ok(n) if n > 0 => { got = n; host_absent_until = None; }
                other => {
                    // EIO or end of file: no host has the slave open, poll for one. Stale
                    // readiness alone (`Other`) only needs a fresh registration.
                    let stale = matches!(&other, Err(e) if e.kind() == std::io::ErrorKind::Other);
                    if !stale {
                        host_absent_until = Some(tokio::time::Instant::now() + HOST_ABSENT_POLL);
                        outbox.clear();
                    }
                    if let Err(e) = pty.reregister() {
                        lock(&status).error = Some(format!("pty: {e}"));
                        break 'main;
                    }
                }
            },
            w = pty.writable(), if want_write && may_read => {
                if w.is_err() {
                    outbox.queued.clear();
                }
            }
            _ = sleep_until_opt(host_absent_until), if !may_read => {}
            _ = sleep_until_opt(wake) => {}
            _ = sleep_until_opt(outbox.hold_until) => {}
            _ = sleep_until_opt(dtr_poll) => {}
            c = control.recv() => match c {
                Some(Control::ClearJam) => device.clear_jam(now_ns()),
                Some(Control::PowerCycle { off }) => {
                    device.advance(now_ns());
                    device.power_off(now_ns());
                    if let Err(e) = replug(&mut pty, &mut device, &config, &status, off, now_ns).await {
                        lock(&status).error = Some(e.to_string());
                        break 'main;
                    }
                    slip = SlipDecoder::new(FIRMWARE_MAX_ENCODED_FRAME);
                    requested_at = [None; 256];
                    host_absent_until = None;
                    outbox.clear();
                    dtr_was_low = false;
                }
                Some(Control::Stop) | None => break 'main,
            },
        }
        let now = now_ns();
        if tokio::time::Instant::now() >= next_dtr_poll {
            next_dtr_poll = tokio::time::Instant::now() + DTR_POLL;
            let low = pty.dtr_low();
            if dtr_was_low && !low {
                // DTR asserted again after a drop: the auto-reset edge.
                device.advance(now);
                device.dtr_pulse(now);
                slip = SlipDecoder::new(FIRMWARE_MAX_ENCODED_FRAME);
                requested_at = [None; 256];
                outbox.clear();
            }
            dtr_was_low = low;
        }
        device.advance(now);
        if got > 0 {
            let received_at = Instant::now();
            for payload in slip.push_collect(&buf[..got]) {
                transcript.push(TranscriptEntry::host(now / 1000, &payload));
                if payload.first() == Some(&id::CNF_LINE) && !device.is_booting() {
                    if let Some(at) = payload
                        .get(1)
                        .and_then(|&l| requested_at[l as usize].take())
                    {
                        lock(&status).response_times.push(received_at - at);
                    }
                }
                device.on_payload(now, &payload);
            }
        }
        let mut unplug_for = None;
        let mut frames = Vec::new();
        for out in device.take_outputs() {
            match out {
                Output::Frame(payload) => {
                    transcript.push(TranscriptEntry::device(now / 1000, &payload));
                    if payload.first() == Some(&id::REQ_LINE) && outbox.hold_until.is_none() {
                        if let Some(&line) = payload.get(1) {
                            requested_at[line as usize] = Some(Instant::now());
                        }
                    }
                    slip::encode_into(&payload, &mut frames);
                }
                Output::HoldOutput { ms } => {
                    outbox.push(&frames);
                    frames.clear();
                    outbox.hold_until =
                        Some(tokio::time::Instant::now() + Duration::from_millis(ms));
                }
                Output::Pass(p) => {
                    if let Some(w) = record.as_mut() {
                        let line = serde_json::to_string(&p).unwrap_or_default();
                        if let Err(e) = writeln!(w, "{line}").and_then(|_| w.flush()) {
                            error = Some(format!("pass record: {e}"));
                        }
                    }
                    lock(&status).passes.push(p);
                }
                Output::Unplug { ms } => unplug_for = Some(Duration::from_millis(ms)),
            }
        }
        outbox.push(&frames);
        outbox.release_due(tokio::time::Instant::now());
        // The status first: a host that reads these bytes and then asks the mock (a test
        // checking that the board ended the job when the driver returned) sees the state the
        // bytes came from, not the one before.
        publish(&status, &device, &error);
        if host_absent_until.is_none() {
            outbox.flush(&pty);
        }
        if let Some(off) = unplug_for {
            // The board already lost power (the device model said so).
            if let Err(e) = replug(&mut pty, &mut device, &config, &status, off, now_ns).await {
                lock(&status).error = Some(e.to_string());
                break 'main;
            }
            slip = SlipDecoder::new(FIRMWARE_MAX_ENCODED_FRAME);
            requested_at = [None; 256];
            host_absent_until = None;
            outbox.clear();
            dtr_was_low = false;
        }
        publish(&status, &device, &error);
    }
    if let Err(e) = transcript.finish() {
        lock(&status).error = Some(format!("transcript: {e}"));
    }
    lock(&status).stopped = true;
}

/// Copies the device's state into the status a test or the CLI reads.
fn publish(status: &Mutex<MockStatus>, device: &Device, error: &Option<String>) {
    let mut s = lock(status);
    s.state = device.state;
    s.stats = device.stats.clone();
    s.jammed = device.is_jammed();
    s.booting = device.is_booting();
    if error.is_some() {
        s.error = error.clone();
    }
}

/// The board is unpowered and its pty gone for `off`, then it comes back and boots.
async fn replug(
    pty: &mut Pty,
    device: &mut Device,
    config: &MockConfig,
    status: &Mutex<MockStatus>,
    off: Duration,
    now_ns: impl Fn() -> u64,
) -> Result<(), MockError> {
    let fresh = open_pty(&None)?;
    let old = std::mem::replace(pty, fresh);
    drop(old);
    if let Some(link) = &config.link {
        let _ = std::fs::remove_file(link);
    }
    lock(status).unplugs += 1;
    // The operator may still push the carriage while the power is off; what it knits is
    // reported by the main loop (only pass records come out of an unpowered board).
    let end = Instant::now() + off;
    while Instant::now() < end {
        tokio::time::sleep(Duration::from_millis(1).min(end - Instant::now())).await;
        device.advance(now_ns());
    }
    if let Some(link) = &config.link {
        relink(link, &pty.slave_path)?;
    }
    device.power_on(now_ns());
    lock(status).pty_path = pty.slave_path.clone();
    Ok(())
}

/// Reads a pass record file written by the mock.
pub fn read_pass_records(path: &Path) -> std::io::Result<Vec<PassRecord>> {
    #[derive(serde::Deserialize)]
    struct Rec {
        pass: u64,
        line: u8,
        direction: String,
        selected: Vec<u16>,
        late: bool,
        #[serde(default)]
        interrupted: bool,
    }
    let text = std::fs::read_to_string(path)?;
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let r: Rec = serde_json::from_str(l).map_err(std::io::Error::other)?;
            Ok(PassRecord {
                pass: r.pass,
                line: r.line,
                direction: r.direction,
                selected: r.selected,
                late: r.late,
                interrupted: r.interrupted,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::brother::message::{DeviceMessage, HostMessage};
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio_serial::SerialPortBuilderExt;

    #[tokio::test]
    async fn tokio_serial_opens_the_slave_and_init_reports_the_carriage() {
        let m = MockMachine::start(MockConfig {
            speed: 10_000.0,
            ..MockConfig::default()
        })
        .unwrap();
        let path = m.status().pty_path;
        // No host yet: the mock polls; then one opens the port.
        tokio::time::sleep(Duration::from_millis(30)).await;
        let mut port = tokio_serial::new(path.to_string_lossy(), 115_200)
            .open_native_async()
            .unwrap();
        // quit, then reqInit once the firmware's loop has applied it (back to back: EF).
        AsyncWriteExt::write_all(&mut port, &HostMessage::Quit.frame())
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
        AsyncWriteExt::write_all(&mut port, &HostMessage::ReqInit { machine: 1 }.frame())
            .await
            .unwrap();
        let mut slip = SlipDecoder::new(512);
        let mut got = Vec::new();
        let mut buf = [0u8; 256];
        let deadline = tokio::time::Instant::now() + Duration::from_secs(3);
        while got.len() < 2 {
            let n = tokio::time::timeout_at(deadline, port.read(&mut buf))
                .await
                .unwrap_or_else(|_| panic!("the mock answers: got {got:?}, {:?}", m.status().stats))
                .unwrap();
            for p in slip.push_collect(&buf[..n]) {
                got.push(DeviceMessage::decode(&p).unwrap());
            }
        }
        assert_eq!(got[0], DeviceMessage::CnfInit { err: 0 });
        assert!(matches!(got[1], DeviceMessage::IndState(s) if s.err == 0));
    }
}
