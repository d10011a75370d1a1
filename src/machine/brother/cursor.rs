//! The durable row cursor: where a job stands, saved (fsync'd) after every confirmed pass so a
//! dead host, link or power supply never loses the place.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::error::DriverError;
use crate::atomic::write_atomic;

/// Where a knitting job stands.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Cursor {
    pub job_id: String,
    /// The first pass not yet confirmed knitted: the job resumes here.
    pub pass: u32,
    /// Its knitting-map course (`None` for cast-on / bind-off passes).
    pub course: Option<u32>,
    pub total_passes: u32,
    /// Every pass was knitted and the machine released.
    #[serde(default)]
    pub finished: bool,
}

impl Cursor {
    /// Loads the cursor at `path`; `Ok(None)` when there is none yet.
    pub fn load(path: &Path) -> Result<Option<Cursor>, DriverError> {
        let text = match std::fs::read_to_string(path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io_err(path, format!("cannot read: {e}"))),
        };
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| io_err(path, format!("not a cursor: {e}")))
    }

    /// Saves atomically and durably (temporary file, fsync, rename, fsync of the folder).
    pub fn save(&self, path: &Path) -> Result<(), DriverError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .map_err(|e| io_err(path, format!("cannot create its folder: {e}")))?;
        }
        let mut text = serde_json::to_string_pretty(self)
            .map_err(|e| io_err(path, format!("cannot encode: {e}")))?;
        text.push('\n');
        write_atomic(path, text.as_bytes()).map_err(|e| io_err(path, format!("cannot write: {e}")))
    }
}

/// Saves cursors in the background so the serial loop never waits for an fsync. Saves are
/// coalesced: if passes come faster than the disk, the newest cursor is the one written next.
pub(crate) struct CursorWriter {
    path: PathBuf,
    latest: tokio::sync::watch::Sender<(u64, Option<Cursor>)>,
    saved: tokio::sync::watch::Receiver<(u64, Option<String>)>,
    seq: u64,
}

impl CursorWriter {
    /// Starts the writer task (inside a tokio runtime).
    pub fn start(path: PathBuf) -> CursorWriter {
        let (latest, mut latest_rx) = tokio::sync::watch::channel((0u64, None::<Cursor>));
        let (saved_tx, saved) = tokio::sync::watch::channel((0u64, None::<String>));
        let task_path = path.clone();
        tokio::spawn(async move {
            let mut error: Option<String> = None;
            while latest_rx.changed().await.is_ok() {
                let (seq, cursor) = latest_rx.borrow_and_update().clone();
                let Some(cursor) = cursor else { continue };
                let path = task_path.clone();
                match tokio::task::spawn_blocking(move || cursor.save(&path)).await {
                    Ok(Ok(())) => {}
                    Ok(Err(e)) => error = Some(e.to_string()),
                    Err(e) => error = Some(format!("the saving task failed: {e}")),
                }
                saved_tx.send_replace((seq, error.clone()));
            }
        });
        CursorWriter {
            path,
            latest,
            saved,
            seq: 0,
        }
    }

    fn check(&self) -> Result<(), DriverError> {
        match &self.saved.borrow().1 {
            Some(detail) => Err(io_err(&self.path, detail.clone())),
            None => Ok(()),
        }
    }

    /// Queues `cursor` for saving; fails if an earlier save failed.
    pub fn submit(&mut self, cursor: Cursor) -> Result<(), DriverError> {
        self.check()?;
        self.seq += 1;
        self.latest.send_replace((self.seq, Some(cursor)));
        Ok(())
    }

    /// Waits until the newest submitted cursor is on disk.
    pub async fn flush(&mut self) -> Result<(), DriverError> {
        let seq = self.seq;
        if seq > 0 {
            self.saved
                .wait_for(|(saved, err)| *saved >= seq || err.is_some())
                .await
                .map_err(|_| io_err(&self.path, "the cursor writer stopped".to_string()))?;
        }
        self.check()
    }
}

fn io_err(path: &Path, detail: String) -> DriverError {
    DriverError::CursorIo {
        path: PathBuf::from(path),
        detail,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn save_load_round_trip_and_missing_is_none() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/cursor.json");
        assert_eq!(Cursor::load(&path).unwrap(), None);
        let c = Cursor {
            job_id: "j1".into(),
            pass: 42,
            course: Some(40),
            total_passes: 300,
            finished: false,
        };
        c.save(&path).unwrap();
        assert_eq!(Cursor::load(&path).unwrap(), Some(c));
    }

    #[tokio::test]
    async fn background_writer_flushes_the_newest_cursor() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cursor.json");
        let mut w = CursorWriter::start(path.clone());
        for pass in 0..50 {
            w.submit(Cursor {
                job_id: "j".into(),
                pass,
                course: None,
                total_passes: 50,
                finished: false,
            })
            .unwrap();
        }
        w.flush().await.unwrap();
        assert_eq!(Cursor::load(&path).unwrap().unwrap().pass, 49);
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cursor.json");
        std::fs::write(&path, "{not json").unwrap();
        assert!(matches!(
            Cursor::load(&path),
            Err(DriverError::CursorIo { .. })
        ));
    }
}
