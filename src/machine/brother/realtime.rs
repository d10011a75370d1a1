//! Real-time scheduling for the threads that serve the serial line: a line must be answered
//! within one cnfLine's wire time (2.8 ms) even on a busy host, which a normal thread cannot
//! promise. The thread asks for SCHED_FIFO through util-linux's `chrt` (the crate forbids
//! unsafe code, so no direct system call); it needs root or CAP_SYS_NICE, and without them the
//! thread simply keeps its normal priority.

use std::process::{Command, Stdio};

/// The SCHED_FIFO priority asked for: above every normal thread, below the kernel's own.
pub const PRIORITY: u8 = 20;

/// Asks for SCHED_FIFO for the calling thread.
pub fn raise_current_thread() -> Result<(), String> {
    let tid = nix::unistd::gettid();
    let status = Command::new("chrt")
        .args(["-f", "-p", &PRIORITY.to_string(), &tid.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map_err(|e| format!("chrt: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("chrt refused ({status})"))
    }
}

/// Does the calling thread run under SCHED_FIFO?
pub fn is_realtime() -> bool {
    let tid = nix::unistd::gettid();
    std::fs::read_to_string(format!("/proc/self/task/{tid}/sched"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("policy"))
                .and_then(|l| l.split(':').nth(1))
                .map(|p| p.trim() == "1")
        })
        .unwrap_or(false)
}
