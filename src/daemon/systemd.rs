//! systemd integration (`Type=notify`): READY once config, store and inbox scan are done,
//! STATUS lines, and a watchdog that only pats when the main loop has really made progress.
//! Outside systemd (no `NOTIFY_SOCKET`) every call is a no-op.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use sd_notify::NotifyState;

/// Counts main-loop iterations; the watchdog compares it between pats.
#[derive(Debug, Default)]
pub struct Heartbeat(AtomicU64);

impl Heartbeat {
    /// The main loop finished one iteration.
    pub fn beat(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }

    pub fn count(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

fn enabled() -> bool {
    std::env::var_os("NOTIFY_SOCKET").is_some()
}

fn send(states: &[NotifyState<'_>]) {
    if enabled() {
        if let Err(e) = sd_notify::notify(states) {
            tracing::warn!(error = %e, "cannot notify systemd");
        }
    }
}

/// `READY=1` with a first status line.
pub fn ready(status: &str) {
    send(&[NotifyState::Ready, NotifyState::Status(status)]);
}

/// `STATUS=…`.
pub fn status(status: &str) {
    send(&[NotifyState::Status(status)]);
}

/// `STOPPING=1`.
pub fn stopping() {
    send(&[NotifyState::Stopping, NotifyState::Status("stopping")]);
}

/// Spawns the watchdog task if systemd asked for one (`WatchdogSec=`): every half period it
/// sends `WATCHDOG=1`, but only if `heartbeat` moved since the last pat, so a stuck main loop
/// gets the service restarted.
pub fn spawn_watchdog(heartbeat: Arc<Heartbeat>) -> Option<tokio::task::JoinHandle<()>> {
    if !enabled() {
        return None;
    }
    let period = sd_notify::watchdog_enabled()?;
    Some(tokio::spawn(watchdog_loop(heartbeat, period / 2, || {
        send(&[NotifyState::Watchdog])
    })))
}

/// Decides whether to pat: only when the heartbeat moved since the last decision.
#[derive(Debug)]
struct ProgressGate {
    last: u64,
}

impl ProgressGate {
    fn should_pat(&mut self, count: u64) -> bool {
        let moved = count != self.last;
        self.last = count;
        moved
    }
}

async fn watchdog_loop(heartbeat: Arc<Heartbeat>, every: Duration, mut pat: impl FnMut()) {
    let mut gate = ProgressGate {
        last: heartbeat.count(),
    };
    let mut ticker = tokio::time::interval(every.max(Duration::from_millis(10)));
    ticker.tick().await;
    loop {
        ticker.tick().await;
        if gate.should_pat(heartbeat.count()) {
            pat();
        } else {
            tracing::warn!("main loop made no progress; watchdog not patted");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn watchdog_pats_only_after_progress() {
        let heartbeat = Heartbeat::default();
        let mut gate = ProgressGate {
            last: heartbeat.count(),
        };
        assert!(!gate.should_pat(heartbeat.count()), "stuck loop: no pat");
        heartbeat.beat();
        assert!(gate.should_pat(heartbeat.count()));
        assert!(!gate.should_pat(heartbeat.count()), "one beat, one pat");
        heartbeat.beat();
        heartbeat.beat();
        assert!(gate.should_pat(heartbeat.count()));
    }
}
