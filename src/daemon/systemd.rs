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

async fn watchdog_loop(heartbeat: Arc<Heartbeat>, every: Duration, mut pat: impl FnMut()) {
    let mut last = heartbeat.count();
    let mut ticker = tokio::time::interval(every.max(Duration::from_millis(10)));
    ticker.tick().await;
    loop {
        ticker.tick().await;
        let now = heartbeat.count();
        if now != last {
            pat();
            last = now;
        } else {
            tracing::warn!("main loop made no progress; watchdog not patted");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU32;

    #[tokio::test(start_paused = true)]
    async fn watchdog_pats_only_after_progress() {
        let heartbeat = Arc::new(Heartbeat::default());
        let pats = Arc::new(AtomicU32::new(0));
        let counter = Arc::clone(&pats);
        let task = tokio::spawn(watchdog_loop(
            Arc::clone(&heartbeat),
            Duration::from_secs(1),
            move || {
                counter.fetch_add(1, Ordering::SeqCst);
            },
        ));
        tokio::time::sleep(Duration::from_millis(3500)).await;
        assert_eq!(pats.load(Ordering::SeqCst), 0, "stuck loop: no pats");
        heartbeat.beat();
        tokio::time::sleep(Duration::from_secs(1)).await;
        assert_eq!(pats.load(Ordering::SeqCst), 1);
        tokio::time::sleep(Duration::from_secs(3)).await;
        assert_eq!(pats.load(Ordering::SeqCst), 1);
        task.abort();
    }
}
