//! Replays a recorded transcript against a host: the device's frames are sent in their
//! recorded order, each after the host frames recorded before it have arrived, and every host
//! frame must equal the recorded one. Repeats of the last host frame (retries, resends) are
//! tolerated. A regression test: the driver must still say exactly what it said.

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
    let mut last_host: Option<Vec<u8>> = None;
    let mut buf = [0u8; 512];
    let hex = |b: &[u8]| b.iter().map(|x| format!("{x:02x}")).collect::<String>();
    let mut i = 0;
    while i < script.len() {
        let (from, payload) = &script[i];
        if *from == From::Device {
            pty.write(&slip::encode(payload));
            report.device_frames_sent += 1;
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
                    pty.reregister().map_err(|e| e.to_string())?;
                    tokio::time::sleep(Duration::from_millis(5)).await
                }
                Err(_) => {
                    return Err(format!(
                        "entry {i}: no host frame within {} ms, expected {}",
                        idle.as_millis(),
                        hex(payload)
                    ))
                }
            }
        };
        if got == *payload {
            report.host_frames_matched += 1;
            last_host = Some(got);
            i += 1;
        } else if last_host.as_ref() == Some(&got) {
            report.repeats_tolerated += 1;
        } else {
            return Err(format!(
                "entry {i}: the host sent {}, the transcript has {}",
                hex(&got),
                hex(payload)
            ));
        }
    }
    Ok(report)
}
