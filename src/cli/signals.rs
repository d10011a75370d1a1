//! Stopping a long-running command (`knitd serve`, `knitd demo --console`) on Ctrl-C or
//! SIGTERM, cleanly: the handlers are installed before the command says it is up, so a signal
//! sent the moment after is handled, not met by the default action that kills the process.

use tokio::signal::unix::{signal, Signal, SignalKind};

/// SIGTERM and SIGINT, listened for from the moment this is made.
pub struct StopSignals {
    term: Signal,
    interrupt: Signal,
}

impl StopSignals {
    /// Installs both handlers (inside a tokio runtime).
    pub fn listen() -> miette::Result<StopSignals> {
        let term = signal(SignalKind::terminate())
            .map_err(|e| miette::miette!("cannot install the SIGTERM handler: {e}"))?;
        let interrupt = signal(SignalKind::interrupt())
            .map_err(|e| miette::miette!("cannot install the SIGINT handler: {e}"))?;
        Ok(StopSignals { term, interrupt })
    }

    /// Until one of them arrives.
    pub async fn wait(mut self) {
        tokio::select! {
            _ = self.term.recv() => {}
            _ = self.interrupt.recv() => {}
        }
    }
}
