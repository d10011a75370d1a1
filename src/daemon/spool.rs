//! The DAT spool: plans put their DAT file here, and it is delivered to the Shima share as a
//! temporary name plus a rename (the machine's software never sees half a file), verified by
//! size and CRC-64, exactly once. A missing, read-only or full share leaves the file in the
//! spool, retried with exponential backoff.
//!
//! Exactly once: the store row is marked delivered after the rename. If the daemon dies between
//! the two, the next attempt finds the final file on the share with the right size and checksum
//! and only marks it delivered.

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::error::DaemonError;
use super::fsutil;
use super::store::{Delivery, Store};

/// Copies a plan's DAT into the spool and records the delivery (`<job id>.dat` on the share).
pub fn spool_dat(
    store: &Store,
    spool_dir: &Path,
    job_id: &str,
    dat: &Path,
) -> Result<(), DaemonError> {
    fs::create_dir_all(spool_dir)
        .map_err(|e| DaemonError::io("create the spool folder", spool_dir, e))?;
    let file_name = format!("{job_id}.dat");
    let spooled = spool_dir.join(&file_name);
    let bytes = fs::read(dat).map_err(|e| DaemonError::io("read", dat, e))?;
    crate::atomic::write_atomic(&spooled, &bytes)
        .map_err(|e| DaemonError::io("write", &spooled, e))?;
    let (size, sum) = fsutil::checksum(&bytes[..]).map_err(|e| DaemonError::io("read", dat, e))?;
    store.add_delivery(job_id, &file_name, &spooled, size, &sum)
}

/// Retry schedule.
#[derive(Debug, Clone, Copy)]
pub struct Backoff {
    pub initial: Duration,
    pub max: Duration,
}

impl Backoff {
    /// Delay before the next try after `failures` failed attempts (1, 2, …).
    pub fn delay(&self, failures: u32) -> Duration {
        let factor = 2f64.powi(failures.saturating_sub(1).min(30) as i32);
        Duration::from_secs_f64((self.initial.as_secs_f64() * factor).min(self.max.as_secs_f64()))
    }
}

/// Result of one delivery pass.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct DeliveryReport {
    pub delivered: Vec<String>,
    /// (file name, error)
    pub failed: Vec<(String, String)>,
}

/// Tries every delivery that is due at `now_ms`.
pub fn deliver_due(
    store: &Store,
    share: &Path,
    backoff: Backoff,
    now_ms: i64,
) -> Result<DeliveryReport, DaemonError> {
    let mut report = DeliveryReport::default();
    for d in store.pending_deliveries(Some(now_ms))? {
        match deliver_one(&d, share) {
            Ok(()) => {
                store.mark_delivered(d.id)?;
                // The spool copy is no longer needed; a leftover is harmless.
                let _ = fs::remove_file(&d.spool_path);
                tracing::info!(job = %d.job_id, file = %share.join(&d.file_name).display(), "DAT delivered");
                report.delivered.push(d.file_name.clone());
            }
            Err(e) => {
                let delay = backoff.delay(d.attempts + 1);
                let message = e.to_string();
                tracing::warn!(job = %d.job_id, error = %message, retry_in = ?delay, "DAT delivery failed; kept in the spool");
                store.mark_delivery_failed(d.id, &message, now_ms + delay.as_millis() as i64)?;
                report.failed.push((d.file_name.clone(), message));
            }
        }
    }
    Ok(report)
}

/// Why one delivery attempt failed.
#[derive(Debug, thiserror::Error)]
pub enum DeliveryError {
    #[error("the share folder {0} is missing (not mounted?)")]
    ShareMissing(PathBuf),
    #[error("the spooled copy {path} is damaged ({why}); re-plan the job to spool it again")]
    SpoolDamaged { path: PathBuf, why: String },
    #[error("{path} already exists on the share with different content; remove or rename it")]
    NameTaken { path: PathBuf },
    #[error("the copy on the share does not match (expected {expected_size} bytes, CRC {expected}; got {got_size} bytes, CRC {got})")]
    Mismatch {
        expected_size: u64,
        expected: String,
        got_size: u64,
        got: String,
    },
    #[error("{action} {path}: {source}")]
    Io {
        action: &'static str,
        path: PathBuf,
        source: io::Error,
    },
}

fn io_err<'a>(
    action: &'static str,
    path: &'a Path,
) -> impl FnOnce(io::Error) -> DeliveryError + 'a {
    move |source| DeliveryError::Io {
        action,
        path: path.to_path_buf(),
        source,
    }
}

/// One attempt: verify the spool copy, write `.<name>.knitd-part` on the share, verify it,
/// rename it to `<name>`.
pub fn deliver_one(d: &Delivery, share: &Path) -> Result<(), DeliveryError> {
    // Never create the share folder: it is a mount point, and creating it would write the DAT
    // to the local disk underneath.
    if !share.is_dir() {
        return Err(DeliveryError::ShareMissing(share.to_path_buf()));
    }
    let final_path = share.join(&d.file_name);
    if final_path.exists() {
        let (size, sum) =
            fsutil::file_checksum(&final_path).map_err(io_err("read", &final_path))?;
        if size == d.size && sum == d.checksum {
            return Ok(()); // delivered by an attempt whose bookkeeping was cut short
        }
        return Err(DeliveryError::NameTaken { path: final_path });
    }
    let bytes = fs::read(&d.spool_path).map_err(|e| DeliveryError::SpoolDamaged {
        path: d.spool_path.clone(),
        why: e.to_string(),
    })?;
    let (size, sum) = fsutil::checksum(&bytes[..]).map_err(io_err("read", &d.spool_path))?;
    if size != d.size || sum != d.checksum {
        return Err(DeliveryError::SpoolDamaged {
            path: d.spool_path.clone(),
            why: format!(
                "{size} bytes, CRC {sum}; expected {} bytes, CRC {}",
                d.size, d.checksum
            ),
        });
    }
    let part = share.join(format!(".{}.knitd-part", d.file_name));
    let result = write_verified(&part, &bytes, d).and_then(|()| {
        fs::rename(&part, &final_path).map_err(io_err("rename into place", &final_path))?;
        // Some SMB servers refuse fsync on folders; the rename itself has been done.
        let _ = crate::atomic::sync_dir(share);
        Ok(())
    });
    if result.is_err() {
        let _ = fs::remove_file(&part);
    }
    result
}

fn write_verified(part: &Path, bytes: &[u8], d: &Delivery) -> Result<(), DeliveryError> {
    let mut file = fs::File::create(part).map_err(io_err("create", part))?;
    file.write_all(bytes).map_err(io_err("write", part))?;
    file.sync_all().map_err(io_err("flush", part))?;
    drop(file);
    let (got_size, got) = fsutil::file_checksum(part).map_err(io_err("read back", part))?;
    if got_size != d.size || got != d.checksum {
        return Err(DeliveryError::Mismatch {
            expected_size: d.size,
            expected: d.checksum.clone(),
            got_size,
            got,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> (tempfile::TempDir, Store, PathBuf) {
        let tmp = tempfile::tempdir().unwrap();
        let store = Store::open(&tmp.path().join("j.sqlite")).unwrap();
        let dat = tmp.path().join("program.dat");
        fs::write(&dat, (0..=255u8).cycle().take(5000).collect::<Vec<_>>()).unwrap();
        spool_dat(&store, &tmp.path().join("spool"), "vest-1", &dat).unwrap();
        (tmp, store, dat)
    }

    const BACKOFF: Backoff = Backoff {
        initial: Duration::from_secs(2),
        max: Duration::from_secs(60),
    };

    #[test]
    fn backoff_doubles_up_to_the_cap() {
        let secs: Vec<f64> = (1..=7).map(|n| BACKOFF.delay(n).as_secs_f64()).collect();
        assert_eq!(secs, vec![2.0, 4.0, 8.0, 16.0, 32.0, 60.0, 60.0]);
    }

    #[test]
    fn missing_share_then_present_delivers_once_intact() {
        let (tmp, store, dat) = setup();
        let share = tmp.path().join("share");
        let r = deliver_due(&store, &share, BACKOFF, 1_000).unwrap();
        assert_eq!(r.failed.len(), 1);
        assert!(r.failed[0].1.contains("missing"));
        let pending = store.pending_deliveries(None).unwrap();
        assert_eq!(pending[0].next_attempt_ms, 3_000);
        // Not due yet.
        fs::create_dir(&share).unwrap();
        assert_eq!(
            deliver_due(&store, &share, BACKOFF, 2_999).unwrap(),
            DeliveryReport::default()
        );
        let r = deliver_due(&store, &share, BACKOFF, 3_000).unwrap();
        assert_eq!(r.delivered, vec!["vest-1.dat".to_string()]);
        assert_eq!(
            fs::read(share.join("vest-1.dat")).unwrap(),
            fs::read(&dat).unwrap()
        );
        assert_eq!(
            fs::read_dir(&share).unwrap().count(),
            1,
            "no temporary file left"
        );
        assert!(store.pending_deliveries(None).unwrap().is_empty());
        // Nothing more to do, ever.
        assert_eq!(
            deliver_due(&store, &share, BACKOFF, i64::MAX - 1).unwrap(),
            DeliveryReport::default()
        );
    }

    #[test]
    fn a_rename_whose_bookkeeping_was_lost_is_not_delivered_twice() {
        let (tmp, store, dat) = setup();
        let share = tmp.path().join("share");
        fs::create_dir(&share).unwrap();
        let d = store.pending_deliveries(None).unwrap().remove(0);
        deliver_one(&d, &share).unwrap(); // crash before mark_delivered
        let before = fs::metadata(share.join("vest-1.dat"))
            .unwrap()
            .modified()
            .unwrap();
        let r = deliver_due(&store, &share, BACKOFF, 0).unwrap();
        assert_eq!(r.delivered.len(), 1);
        let after = fs::metadata(share.join("vest-1.dat"))
            .unwrap()
            .modified()
            .unwrap();
        assert_eq!(before, after, "existing identical file kept, not rewritten");
        assert_eq!(
            fs::read(share.join("vest-1.dat")).unwrap(),
            fs::read(dat).unwrap()
        );
    }

    #[test]
    fn a_different_file_with_the_same_name_is_never_overwritten() {
        let (tmp, store, _) = setup();
        let share = tmp.path().join("share");
        fs::create_dir(&share).unwrap();
        fs::write(share.join("vest-1.dat"), b"someone else's").unwrap();
        let r = deliver_due(&store, &share, BACKOFF, 0).unwrap();
        assert!(r.failed[0].1.contains("different content"));
        assert_eq!(
            fs::read(share.join("vest-1.dat")).unwrap(),
            b"someone else's"
        );
    }

    #[test]
    fn a_damaged_spool_copy_is_not_delivered() {
        let (tmp, store, _) = setup();
        let share = tmp.path().join("share");
        fs::create_dir(&share).unwrap();
        fs::write(tmp.path().join("spool/vest-1.dat"), b"truncated").unwrap();
        let r = deliver_due(&store, &share, BACKOFF, 0).unwrap();
        assert!(r.failed[0].1.contains("damaged"));
        assert_eq!(fs::read_dir(&share).unwrap().count(), 0);
    }

    #[test]
    fn a_read_only_share_keeps_the_file_in_the_spool() {
        use std::os::unix::fs::PermissionsExt;
        let (tmp, store, _) = setup();
        let share = tmp.path().join("share");
        fs::create_dir(&share).unwrap();
        fs::set_permissions(&share, fs::Permissions::from_mode(0o555)).unwrap();
        if fs::write(share.join("probe"), b"").is_ok() {
            // Running as root: permissions do not stop writes, nothing to test here.
            fs::set_permissions(&share, fs::Permissions::from_mode(0o755)).unwrap();
            return;
        }
        let r = deliver_due(&store, &share, BACKOFF, 0).unwrap();
        assert_eq!(r.failed.len(), 1);
        fs::set_permissions(&share, fs::Permissions::from_mode(0o755)).unwrap();
        assert_eq!(store.pending_deliveries(None).unwrap().len(), 1);
        assert!(tmp.path().join("spool/vest-1.dat").is_file());
        let r = deliver_due(&store, &share, BACKOFF, i64::MAX / 2).unwrap();
        assert_eq!(r.delivered.len(), 1);
    }
}
