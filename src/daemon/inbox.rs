//! The design inbox: when a dropped design is complete, and claiming it exactly once.
//!
//! A design is a folder `inbox/<name>/` with a `design.toml`. It is taken when
//! - it contains a `.ready` marker file (written by the copying tool after everything else), or
//! - it has a `design.toml` and nothing in it has changed for `settle_seconds`.
//!
//! Claiming is an atomic rename out of the inbox: of two daemons sharing one inbox, exactly one
//! rename succeeds and the other sees the folder gone. When the inbox and the state folder are on
//! different file systems (inbox on a network share), the claim is a rename into a per-daemon
//! claim folder inside the inbox (`.knitd-claims/<host>-<tag>/`), followed by a copy; an
//! interrupted copy is finished at the next start.

use std::collections::{HashMap, HashSet};
use std::ffi::OsString;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::error::DaemonError;
use super::fsutil::{self, Fingerprint};
use super::store::{Job, Store};

/// Marker file that makes a design ready at once.
pub const READY_MARKER: &str = ".ready";
/// The file every design has.
pub const DESIGN_FILE: &str = "design.toml";
/// Folder inside the inbox holding claims in progress (cross-file-system claims only).
pub const CLAIMS_DIR: &str = ".knitd-claims";

/// A design folder that is complete and can be claimed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadyDesign {
    pub name: String,
    pub path: PathBuf,
}

/// Watches the settle time of the designs in one inbox folder.
pub struct Inbox {
    dir: PathBuf,
    settle: Duration,
    seen: HashMap<String, (Fingerprint, Instant)>,
    /// Entries whose name is not UTF-8, each warned about once (not once per scan).
    unreadable_names: HashSet<OsString>,
}

impl Inbox {
    pub fn new(dir: &Path, settle: Duration) -> Inbox {
        Inbox {
            dir: dir.to_path_buf(),
            settle,
            seen: HashMap::new(),
            unreadable_names: HashSet::new(),
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Lists the designs that are complete at `now`. Folders still changing are remembered
    /// with their fingerprint; hidden names (`.…`) and loose files are ignored.
    pub fn scan(&mut self, now: Instant) -> Result<Vec<ReadyDesign>, DaemonError> {
        let entries =
            fs::read_dir(&self.dir).map_err(|e| DaemonError::io("read the inbox", &self.dir, e))?;
        let mut ready = Vec::new();
        let mut present = Vec::new();
        let mut unreadable = HashSet::new();
        for entry in entries {
            let Ok(entry) = entry else { continue };
            let Ok(name) = entry.file_name().into_string() else {
                let raw = entry.file_name();
                if !self.unreadable_names.contains(&raw) {
                    tracing::warn!(
                        name = %crate::text::quote(&raw.to_string_lossy()),
                        "inbox entry with a non-UTF-8 name ignored; rename it to plan it"
                    );
                }
                unreadable.insert(raw);
                continue;
            };
            if name.starts_with('.') || !entry.file_type().is_ok_and(|t| t.is_dir()) {
                continue;
            }
            let path = entry.path();
            present.push(name.clone());
            if path.join(READY_MARKER).exists() {
                ready.push(ReadyDesign { name, path });
                continue;
            }
            if !path.join(DESIGN_FILE).is_file() {
                continue;
            }
            // A folder vanishing or changing under us is normal while it is being copied.
            let Ok(fp) = fsutil::fingerprint(&path) else {
                continue;
            };
            match self.seen.get(&name) {
                Some((old, since)) if *old == fp => {
                    if now.saturating_duration_since(*since) >= self.settle {
                        ready.push(ReadyDesign { name, path });
                    }
                }
                _ => {
                    self.seen.insert(name, (fp, now));
                }
            }
        }
        self.seen.retain(|name, _| present.contains(name));
        // Remembered only while present, so a name that comes back is reported again.
        self.unreadable_names = unreadable;
        ready.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(ready)
    }

    /// Forgets a design (after it was claimed or lost to another daemon).
    pub fn forget(&mut self, name: &str) {
        self.seen.remove(name);
    }
}

/// Where claims go and how jobs are named.
pub struct Claimer {
    pub inbox: PathBuf,
    pub jobs_dir: PathBuf,
    pub output_dir: PathBuf,
    /// `<host>-<tag>`: this daemon's claim folder name inside a shared inbox.
    pub claim_tag: String,
}

impl Claimer {
    pub fn new(inbox: &Path, jobs_dir: &Path, output_dir: &Path) -> Claimer {
        let (_, tag) =
            fsutil::checksum(jobs_dir.to_string_lossy().as_bytes()).unwrap_or((0, "0".into()));
        Claimer {
            inbox: inbox.to_path_buf(),
            jobs_dir: jobs_dir.to_path_buf(),
            output_dir: output_dir.to_path_buf(),
            claim_tag: format!("{}-{}", fsutil::safe_name(&fsutil::hostname()), &tag[..8]),
        }
    }

    fn own_claims_dir(&self) -> PathBuf {
        self.inbox.join(CLAIMS_DIR).join(&self.claim_tag)
    }

    /// Creates a fresh job folder `jobs/<id>/` for `name` and returns the id.
    fn new_job_dir(&self, name: &str) -> Result<String, DaemonError> {
        let base = format!(
            "{}-{}",
            fsutil::safe_name(name),
            fsutil::stamp(fsutil::now_ms())
        );
        for n in 1u32.. {
            let id = if n == 1 {
                base.clone()
            } else {
                format!("{base}-{n}")
            };
            match fs::create_dir(self.jobs_dir.join(&id)) {
                Ok(()) => return Ok(id),
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(DaemonError::io("create a job folder in", &self.jobs_dir, e)),
            }
        }
        unreachable!("u32 ids exhausted")
    }

    /// Claims a ready design. `Ok(None)` means another daemon was faster.
    pub fn claim(&self, design: &ReadyDesign, store: &Store) -> Result<Option<Job>, DaemonError> {
        let id = self.new_job_dir(&design.name)?;
        let job_dir = self.jobs_dir.join(&id);
        let target = job_dir.join("design");
        match crate::atomic::rename_durable(&design.path, &target) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                let _ = fs::remove_dir(&job_dir);
                return Ok(None);
            }
            Err(e) if fsutil::is_cross_device(&e) => {
                let own = self.own_claims_dir();
                fs::create_dir_all(&own)
                    .map_err(|e| DaemonError::io("create the claim folder", &own, e))?;
                let claimed = own.join(&id);
                match crate::atomic::rename_durable(&design.path, &claimed) {
                    Ok(()) => {}
                    Err(e) if e.kind() == io::ErrorKind::NotFound => {
                        let _ = fs::remove_dir(&job_dir);
                        return Ok(None);
                    }
                    Err(e) => return Err(DaemonError::io("claim", &design.path, e)),
                }
                fsutil::move_dir(&claimed, &target)
                    .map_err(|e| DaemonError::io("copy the claimed design to", &target, e))?;
            }
            Err(e) => {
                let _ = fs::remove_dir(&job_dir);
                return Err(DaemonError::io("claim", &design.path, e));
            }
        }
        let job = store.insert_job(&id, &design.name, &target, &self.output_dir.join(&id))?;
        tracing::info!(job = %job.id, design = %design.name, "design claimed");
        Ok(Some(job))
    }

    /// Finishes claims cut short by a crash: cross-file-system claims still in the inbox claim
    /// folder, and job folders whose design was moved but never registered.
    pub fn recover(&self, store: &Store) -> Result<Vec<Job>, DaemonError> {
        let mut jobs = Vec::new();
        let own = self.own_claims_dir();
        if let Ok(entries) = fs::read_dir(&own) {
            for entry in entries.flatten() {
                let Ok(id) = entry.file_name().into_string() else {
                    continue;
                };
                let job_dir = self.jobs_dir.join(&id);
                let target = job_dir.join("design");
                fs::create_dir_all(&job_dir)
                    .map_err(|e| DaemonError::io("create a job folder in", &self.jobs_dir, e))?;
                if target.exists() {
                    // The copy had finished; only the source was left.
                    fs::remove_dir_all(entry.path())
                        .map_err(|e| DaemonError::io("remove a finished claim", entry.path(), e))?;
                } else {
                    fsutil::move_dir(&entry.path(), &target)
                        .map_err(|e| DaemonError::io("copy the claimed design to", &target, e))?;
                }
            }
        }
        let entries = match fs::read_dir(&self.jobs_dir) {
            Ok(entries) => entries,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(jobs),
            Err(e) => return Err(DaemonError::io("read", &self.jobs_dir, e)),
        };
        for entry in entries.flatten() {
            let Ok(id) = entry.file_name().into_string() else {
                continue;
            };
            let design = entry.path().join("design");
            if id.starts_with('.') || store.has_job(&id)? {
                continue;
            }
            if design.is_dir() {
                let name = id_to_name(&id);
                jobs.push(store.insert_job(&id, &name, &design, &self.output_dir.join(&id))?);
                tracing::info!(job = %id, "claim finished after restart");
            } else {
                // Folder created for a claim that lost the race before a crash.
                let _ = fs::remove_dir(entry.path());
            }
        }
        Ok(jobs)
    }
}

/// The design name in a job id `<name>-YYYYMMDD-HHMMSS-mmm[-n]`.
fn id_to_name(id: &str) -> String {
    let parts: Vec<&str> = id.split('-').collect();
    let stamp_at = parts
        .iter()
        .rposition(|p| p.len() == 8 && p.chars().all(|c| c.is_ascii_digit()));
    match stamp_at {
        Some(i) if i > 0 => parts[..i].join("-"),
        _ => id.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A log sink the tests read back.
    #[derive(Clone, Default)]
    struct Captured(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

    impl std::io::Write for Captured {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn one_bad_name_is_warned_about_once() {
        use std::os::unix::ffi::OsStrExt;
        let tmp = tempfile::tempdir().unwrap();
        fs::create_dir(tmp.path().join(std::ffi::OsStr::from_bytes(b"bad\xffname"))).unwrap();
        let log = Captured::default();
        let sink = log.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_writer(move || sink.clone())
            .with_ansi(false)
            .finish();
        let mut inbox = Inbox::new(tmp.path(), Duration::from_secs(5));
        let t0 = Instant::now();
        tracing::subscriber::with_default(subscriber, || {
            for i in 0..50 {
                assert!(inbox
                    .scan(t0 + Duration::from_millis(i))
                    .unwrap()
                    .is_empty());
            }
        });
        let text = String::from_utf8_lossy(&log.0.lock().unwrap()).to_string();
        assert_eq!(text.matches("non-UTF-8 name").count(), 1, "{text}");
        assert!(text.contains("bad"), "the warning names the entry: {text}");
    }

    fn write_design(inbox: &Path, name: &str) -> PathBuf {
        let dir = inbox.join(name);
        fs::create_dir_all(&dir).unwrap();
        fs::write(dir.join(DESIGN_FILE), b"name = \"x\"\n").unwrap();
        dir
    }

    #[test]
    fn a_design_is_ready_after_settling_unchanged() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = write_design(tmp.path(), "vest");
        let mut inbox = Inbox::new(tmp.path(), Duration::from_secs(5));
        let t0 = Instant::now();
        assert!(inbox.scan(t0).unwrap().is_empty());
        assert!(inbox.scan(t0 + Duration::from_secs(4)).unwrap().is_empty());
        // Still being copied: the clock restarts.
        fs::write(dir.join("garment.obj"), b"v 0 0 0\n").unwrap();
        assert!(inbox.scan(t0 + Duration::from_secs(6)).unwrap().is_empty());
        assert!(inbox.scan(t0 + Duration::from_secs(10)).unwrap().is_empty());
        let ready = inbox.scan(t0 + Duration::from_secs(11)).unwrap();
        assert_eq!(
            ready,
            vec![ReadyDesign {
                name: "vest".into(),
                path: dir
            }]
        );
    }

    #[test]
    fn ready_marker_skips_the_wait_and_hidden_or_incomplete_folders_are_ignored() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = write_design(tmp.path(), "now");
        fs::write(dir.join(READY_MARKER), b"").unwrap();
        write_design(tmp.path(), ".copying");
        fs::create_dir(tmp.path().join("no-toml-yet")).unwrap();
        fs::write(tmp.path().join("loose.txt"), b"x").unwrap();
        let mut inbox = Inbox::new(tmp.path(), Duration::ZERO);
        let t0 = Instant::now();
        let names: Vec<_> = inbox
            .scan(t0)
            .unwrap()
            .into_iter()
            .map(|d| d.name)
            .collect();
        assert_eq!(names, vec!["now"]);
        let names: Vec<_> = inbox
            .scan(t0 + Duration::from_secs(1))
            .unwrap()
            .into_iter()
            .map(|d| d.name)
            .collect();
        assert_eq!(names, vec!["now"], "no design.toml means never taken");
    }

    fn setup() -> (tempfile::TempDir, Claimer, Store) {
        let tmp = tempfile::tempdir().unwrap();
        for d in ["inbox", "state/jobs", "out"] {
            fs::create_dir_all(tmp.path().join(d)).unwrap();
        }
        let claimer = Claimer::new(
            &tmp.path().join("inbox"),
            &tmp.path().join("state/jobs"),
            &tmp.path().join("out"),
        );
        let store = Store::open(&tmp.path().join("state/jobs.sqlite")).unwrap();
        (tmp, claimer, store)
    }

    #[test]
    fn claim_moves_the_design_and_same_names_get_distinct_jobs() {
        let (tmp, claimer, store) = setup();
        let inbox = tmp.path().join("inbox");
        let mut ids = Vec::new();
        for _ in 0..2 {
            let path = write_design(&inbox, "vest");
            let design = ReadyDesign {
                name: "vest".into(),
                path: path.clone(),
            };
            let job = claimer.claim(&design, &store).unwrap().unwrap();
            assert!(!path.exists());
            assert!(job.design_dir.join(DESIGN_FILE).is_file());
            assert_eq!(job.name, "vest");
            ids.push(job.id);
        }
        assert_ne!(ids[0], ids[1]);
        assert!(ids.iter().all(|id| id.starts_with("vest-")));
    }

    #[test]
    fn a_design_claimed_by_someone_else_is_skipped() {
        let (tmp, claimer, store) = setup();
        let design = ReadyDesign {
            name: "gone".into(),
            path: tmp.path().join("inbox/gone"),
        };
        assert!(claimer.claim(&design, &store).unwrap().is_none());
        assert!(store.jobs().unwrap().is_empty());
        assert_eq!(
            fs::read_dir(tmp.path().join("state/jobs")).unwrap().count(),
            0
        );
    }

    #[test]
    fn two_daemons_racing_for_one_inbox_take_each_design_once() {
        let tmp = tempfile::tempdir().unwrap();
        let inbox = tmp.path().join("inbox");
        fs::create_dir_all(&inbox).unwrap();
        let names: Vec<String> = (0..20).map(|i| format!("d{i}")).collect();
        for n in &names {
            write_design(&inbox, n);
        }
        let daemons: Vec<_> = (0..2)
            .map(|i| {
                let root = tmp.path().join(format!("daemon{i}"));
                fs::create_dir_all(root.join("jobs")).unwrap();
                (
                    Claimer::new(&inbox, &root.join("jobs"), &root.join("out")),
                    Store::open(&root.join("jobs.sqlite")).unwrap(),
                )
            })
            .collect();
        std::thread::scope(|s| {
            for (claimer, store) in &daemons {
                let names = &names;
                let inbox = &inbox;
                s.spawn(move || {
                    for n in names {
                        let d = ReadyDesign {
                            name: n.clone(),
                            path: inbox.join(n),
                        };
                        claimer.claim(&d, store).unwrap();
                    }
                });
            }
        });
        let mut taken: Vec<String> = daemons
            .iter()
            .flat_map(|(_, store)| store.jobs().unwrap().into_iter().map(|j| j.name))
            .collect();
        taken.sort();
        let mut expected = names.clone();
        expected.sort();
        assert_eq!(taken, expected, "every design exactly once");
    }

    #[test]
    fn a_claim_cut_short_before_registration_is_finished_at_start() {
        let (tmp, claimer, store) = setup();
        let job_dir = tmp.path().join("state/jobs/coat-20261212-075320-123");
        fs::create_dir_all(job_dir.join("design")).unwrap();
        fs::create_dir_all(tmp.path().join("state/jobs/lost-20261212-075320-124")).unwrap();
        let jobs = claimer.recover(&store).unwrap();
        assert_eq!(jobs.len(), 1);
        assert_eq!(jobs[0].name, "coat");
        assert!(!tmp
            .path()
            .join("state/jobs/lost-20261212-075320-124")
            .exists());
        assert!(claimer.recover(&store).unwrap().is_empty(), "idempotent");
    }

    #[test]
    fn names_come_back_from_ids() {
        assert_eq!(id_to_name("my-vest-20261212-075320-123"), "my-vest");
        assert_eq!(id_to_name("vest-20261212-075320-123-2"), "vest");
        assert_eq!(id_to_name("odd"), "odd");
    }
}
