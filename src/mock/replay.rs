//! Replays a recorded transcript against a host: the device's frames are sent in their
//! recorded order, each after the host frames recorded before it have arrived, and every host
//! frame must equal the recorded one. Repeats of a host frame sent since the last device frame
//! (retries, re-sends) are tolerated. A regression test: the driver must still say exactly what it said.

use std::path::PathBuf;
use std::time::Duration;

use super::pty::{relink, Pty};
use super::transcript::{From, TranscriptEntry};
use crate::machine::brother::slip::{self, SlipDecoder};

/// How a replay went.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReplayReport {
    pub host_frames_matched: usize,
    pub device_frames_sent: usize,
    pub repeats_tolerated: usize,
}

/// Drops host entries that repeat the previous host entry with no device frame between.
fn collapse(entries: &[TranscriptEntry]) -> Vec<(From, Vec<u8>)> {
    let mut out: Vec<(From, Vec<u8>)> = Vec::new();
    for e in entries {
        let Some(p) = e.payload() else { continue };
        if e.from == From::Host {
            if let Some((From::Host, last)) = out.last() {
                if *last == p {
                    continue;
                }
            }
        }
        out.push((e.from, p));
    }
    out
}

/// A replay running on its own thread.
pub struct Replay {
    pub link: PathBuf,
    thread: std::thread::JoinHandle<Result<ReplayReport, String>>,
}

impl Replay {
    /// Opens a pty linked at `link` and starts replaying `entries`; `idle` is how long to wait
    /// for a host frame before failing.
    pub fn start(
        entries: &[TranscriptEntry],
        link: PathBuf,
        idle: Duration,
    ) -> Result<Replay, String> {
        let script = collapse(entries);
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let link2 = link.clone();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .map_err(|e| e.to_string())?;
            rt.block_on(async move {
                let pty = match Pty::open().and_then(|p| relink(&link2, &p.slave_path).map(|_| p)) {
                    Ok(p) => {
                        let _ = ready_tx.send(Ok(()));
                        p
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e.to_string()));
                        return Err(e.to_string());
                    }
                };
                run(pty, script, idle).await
            })
        });
        ready_rx.recv().map_err(|e| e.to_string()).and_then(|r| r)?;
        Ok(Replay { link, thread })
    }

    /// Waits for the replay to end.
    pub fn join(self) -> Result<ReplayReport, String> {
        let r = self
            .thread
            .join()
            .map_err(|_| "the replay thread panicked".to_string())?;
        let _ = std::fs::remove_file(&self.link);
        r
    }
}

async fn run(
    mut pty: Pty,
    script: Vec<(From, Vec<u8>)>,
    idle: Duration,
) -> Result<ReplayReport, String> {
    let mut report = ReplayReport {
        host_frames_matched: 0,
        device_frames_sent: 0,
        repeats_tolerated: 0,
    };
    let mut slip = SlipDecoder::new(1024);
    let mut received: std::collections::VecDeque<Vec<u8>> = Default::default();
    // The host frames matched since the last device frame: a retry or re-send repeats one of
    // them (a line re-send is the cnfLine and its reqInfo).
    let mut burst: Vec<Vec<u8>> = Vec::new();
    let mut device_since_host = false;
    let mut buf = [0u8; 512];
    let hex = |b: &[u8]| b.iter().map(|x| format!("{x:02x}")).collect::<String>();
    let mut i = 0;
    let mut outcome = Ok(());
    'script: while i < script.len() {
        let (from, payload) = &script[i];
        if *from == From::Device {
            pty.write(&slip::encode(payload));
            report.device_frames_sent += 1;
            device_since_host = true;
            i += 1;
            continue;
        }
        let got = loop {
            if let Some(p) = received.pop_front() {
                break p;
            }
            match tokio::time::timeout(idle, pty.read(&mut buf)).await {
                Ok(Ok(n)) if n > 0 => received.extend(slip.push_collect(&buf[..n])),
                // No host yet (EIO until the slave is opened): poll.
                Ok(_) => {
                    if let Err(e) = pty.reregister() {
                        outcome = Err(e.to_string());
                        break 'script;
                    }
                    tokio::time::sleep(Duration::from_millis(5)).await
                }
                Err(_) => {
                    outcome = Err(format!(
                        "entry {i}: no host frame within {} ms, expected {}",
                        idle.as_millis(),
                        hex(payload)
                    ));
                    break 'script;
                }
            }
        };
        if got == *payload {
            report.host_frames_matched += 1;
            if std::mem::take(&mut device_since_host) {
                burst.clear();
            }
            burst.push(got);
            i += 1;
        } else if burst.contains(&got) {
            report.repeats_tolerated += 1;
        } else {
            outcome = Err(format!(
                "entry {i}: the host sent {}, the transcript has {}",
                hex(&got),
                hex(payload)
            ));
            break 'script;
        }
    }
    // Stay on the line until the host closes its end (or goes quiet): closing the master
    // hangs the slave up, and the host would lose the last frames before reading them — or,
    // after a mismatch, reconnect for a long while instead of stopping.
    loop {
        match tokio::time::timeout(idle, pty.read(&mut buf)).await {
            Ok(Ok(n)) if n > 0 => {
                for p in slip.push_collect(&buf[..n]) {
                    if outcome.is_ok() && !burst.contains(&p) {
                        outcome = Err(format!("after the last entry: the host sent {}", hex(&p)));
                    } else {
                        report.repeats_tolerated += 1;
                    }
                }
            }
            // Closed by the host, or nothing more within `idle`.
            Ok(_) | Err(_) => break,
        }
    }
    outcome.map(|()| report)
}
