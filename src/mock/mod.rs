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

pub use device::{DeviceStats, PassRecord};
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
    /// The mock loop has ended (stopped, or an IO error: see `error`).
    pub stopped: bool,
    pub error: Option<String>,
}

enum Control {
    ClearJam,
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
        stopped: false,
        error: None,
    }));
    let _ = ready.send(Ok(status.clone()));

    let t0 = Instant::now();
    let now_ns = || t0.elapsed().as_nanos() as u64;
    let mut transcript = Transcript::new(transcript);
    let mut device = Device::new(spec, config.speed, &config.faults);
    let mut slip = SlipDecoder::new(FIRMWARE_MAX_ENCODED_FRAME);
    let mut requested_at: [Option<Instant>; 256] = [None; 256];
    let mut host_absent_until: Option<tokio::time::Instant> = None;
    let mut buf = [0u8; 1024];
    let mut error = None;

    'main: loop {
        let wake = device
            .next_wakeup()
            .map(|ns| tokio::time::Instant::from_std(t0 + Duration::from_nanos(ns)));
        let may_read = host_absent_until.is_none_or(|t| tokio::time::Instant::now() >= t);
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
                    }
                    if let Err(e) = pty.reregister() {
                        lock(&status).error = Some(format!("pty: {e}"));
                        break 'main;
                    }
                }
            },
            _ = async { match host_absent_until { Some(t) => tokio::time::sleep_until(t).await, None => std::future::pending().await } }, if !may_read => {}
            _ = async { match wake { Some(t) => tokio::time::sleep_until(t).await, None => std::future::pending().await } } => {}
            c = control.recv() => match c {
                Some(Control::ClearJam) => device.clear_jam(now_ns()),
                Some(Control::Stop) | None => break 'main,
            },
        }
        let now = now_ns();
        device.advance(now);
        if got > 0 {
            let received_at = Instant::now();
            for payload in slip.push_collect(&buf[..got]) {
                transcript.push(TranscriptEntry::host(now / 1000, &payload));
                if payload.first() == Some(&id::CNF_LINE) {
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
        for out in device.take_outputs() {
            match out {
                Output::Frame(payload) => {
                    transcript.push(TranscriptEntry::device(now / 1000, &payload));
                    if payload.first() == Some(&id::REQ_LINE) {
                        if let Some(&line) = payload.get(1) {
                            requested_at[line as usize] = Some(Instant::now());
                        }
                    }
                    pty.write(&slip::encode(&payload));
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
                Output::Unplug { ms } => {
                    drop(pty);
                    if let Some(link) = &config.link {
                        let _ = std::fs::remove_file(link);
                    }
                    lock(&status).unplugs += 1;
                    tokio::time::sleep(Duration::from_millis(ms)).await;
                    pty = match open_pty(&config.link) {
                        Ok(p) => p,
                        Err(e) => {
                            lock(&status).error = Some(e.to_string());
                            break 'main;
                        }
                    };
                    device.power_cycle();
                    slip = SlipDecoder::new(FIRMWARE_MAX_ENCODED_FRAME);
                    requested_at = [None; 256];
                    host_absent_until = None;
                    lock(&status).pty_path = pty.slave_path.clone();
                    break;
                }
            }
        }
        let mut s = lock(&status);
        s.state = device.state;
        s.stats = device.stats.clone();
        s.jammed = device.is_jammed();
        if error.is_some() {
            s.error = error.clone();
        }
    }
    if let Err(e) = transcript.finish() {
        lock(&status).error = Some(format!("transcript: {e}"));
    }
    lock(&status).stopped = true;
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
        let mut frames = HostMessage::Quit.frame();
        frames.extend(HostMessage::ReqInit { machine: 1 }.frame());
        AsyncWriteExt::write_all(&mut port, &frames).await.unwrap();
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
