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
