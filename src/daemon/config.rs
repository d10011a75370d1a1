//! The service configuration (`config/knitd.toml`): every option has a default, so an empty file
//! is a valid configuration and a config file only needs to name what differs.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::error::DaemonError;

/// The whole `knitd.toml`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub paths: PathsConfig,
    pub inbox: InboxConfig,
    pub planning: PlanningConfig,
    pub share: ShareConfig,
    pub api: ApiConfig,
    pub log: LogConfig,
    /// The machines this daemon drives (`[[machine]]` tables).
    #[serde(rename = "machine")]
    pub machines: Vec<MachineConfig>,
}

/// Folders.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PathsConfig {
    /// Designers drop design folders here.
    pub inbox: PathBuf,
    /// The daemon's own state: job store, claimed designs, cursors, DAT spool.
    pub state: PathBuf,
    /// One folder per job with the plan outputs.
    pub output: PathBuf,
    /// Designs that failed, untouched, each with an `error.txt`.
    pub failed: PathBuf,
}

/// How the inbox is watched.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InboxConfig {
    /// `notify` (inotify, local disks) or `poll` (network shares, where inotify misses writes
    /// made by other hosts).
    pub watch: WatchMode,
    /// Rescan interval; in `notify` mode a safety net for missed events.
    pub poll_seconds: f64,
    /// A folder with a `design.toml` is taken once nothing in it has changed for this long
    /// (a `.ready` marker file skips the wait).
    pub settle_seconds: f64,
}

/// Inbox watching strategy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WatchMode {
    Notify,
    Poll,
}

/// Planning workers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanningConfig {
    /// Designs planned at the same time (each in its own child process).
    pub workers: usize,
    /// A design whose planning was cut short (daemon killed) this many times is failed
    /// instead of planned again, so one poisonous design cannot crash-loop the service.
    pub max_attempts: u32,
    /// Memory one planning process may use (MiB); a design estimated to need more is refused
    /// before planning starts.
    pub memory_limit_mb: u64,
    /// Wall-clock seconds one design may take to plan before its process is stopped.
    pub time_limit_seconds: f64,
    /// The site's SJJ pattern library; unset: the bundled `config/patterns.toml`.
    pub patterns: Option<PathBuf>,
    /// The site's machine profiles; unset: the bundled `config/machines.toml`.
    pub machines: Option<PathBuf>,
}

/// The longest duration a config may give (a year): far beyond any real setting, and safely
/// inside what `Duration` can hold.
pub const MAX_CONFIG_SECONDS: f64 = 365.0 * 24.0 * 3600.0;

/// Delivery of DAT files to the Shima share.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShareConfig {
    /// The Shima share folder (a mount point); `None` disables DAT delivery.
    pub dir: Option<PathBuf>,
    /// First retry delay after a failed delivery; doubles on each failure.
    pub retry_initial_seconds: f64,
    /// Upper bound of the retry delay.
    pub retry_max_seconds: f64,
}

/// The HTTP control API.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ApiConfig {
    /// Listen address. Anything other than a loopback address requires `token`.
    pub listen: SocketAddr,
    /// Bearer token required on every request when set.
    pub token: Option<String>,
    /// Connections served at once; more wait in the listen backlog.
    pub max_connections: usize,
    /// A client must send its request headers within this many seconds.
    pub header_timeout_seconds: f64,
}

/// Logging.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LogConfig {
    /// `text` (human) or `json` (one object per line, for journald/log shippers).
    pub format: LogFormat,
}

/// Log output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LogFormat {
    Text,
    Json,
}

/// One machine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineConfig {
    /// Name used by the API and `knitd ctl` (`--machine`).
    pub name: String,
    /// Machine profile (`config/machines.toml`), e.g. `kh868`.
    #[serde(default = "default_profile")]
    pub profile: String,
    /// Serial device (e.g. `/dev/kh868`) or `mock` for the built-in mock machine.
    pub port: String,
    /// Carriage speed of the mock machine in needles per second (only for `port = "mock"`).
    #[serde(default = "default_mock_speed")]
    pub mock_speed: f64,
    /// How the board is reset before each job: `dtr` (pulse DTR, an Arduino Uno resets; the
    /// default), `power-cycle` (for boards that do not reset on DTR: the operator is asked to
    /// unplug and replug the board and to confirm), or `none`.
    #[serde(default)]
    pub reset: crate::machine::brother::ResetMethod,
    /// Milliseconds the board needs after a reset before it answers (default 2000).
    #[serde(default = "default_boot_ms")]
    pub boot_ms: u64,
}

fn default_boot_ms() -> u64 {
    2000
}

impl MachineConfig {
    /// The driver's board-reset options for this machine.
    pub fn board(&self) -> crate::machine::brother::BoardOptions {
        crate::machine::brother::BoardOptions {
            reset: self.reset,
            boot: std::time::Duration::from_millis(self.boot_ms),
            ..Default::default()
        }
    }
}

fn default_profile() -> String {
    "kh868".to_string()
}

fn default_mock_speed() -> f64 {
    150.0
}

impl Default for PathsConfig {
    fn default() -> Self {
        PathsConfig {
            inbox: PathBuf::from("/srv/knitd/inbox"),
            state: PathBuf::from("/var/lib/knitd"),
            output: PathBuf::from("/srv/knitd/output"),
            failed: PathBuf::from("/srv/knitd/failed"),
        }
    }
}

impl Default for InboxConfig {
    fn default() -> Self {
        InboxConfig {
            watch: WatchMode::Notify,
            poll_seconds: 2.0,
            settle_seconds: 5.0,
        }
    }
}

impl Default for PlanningConfig {
    fn default() -> Self {
        PlanningConfig {
            workers: 1,
            max_attempts: 3,
            memory_limit_mb: 8192,
            time_limit_seconds: 7200.0,
            patterns: None,
            machines: None,
        }
    }
}

impl Default for ShareConfig {
    fn default() -> Self {
        ShareConfig {
            dir: None,
            retry_initial_seconds: 2.0,
            retry_max_seconds: 300.0,
        }
    }
}

impl Default for ApiConfig {
    fn default() -> Self {
        ApiConfig {
            listen: SocketAddr::from(([127, 0, 0, 1], 7878)),
            token: None,
            max_connections: 256,
            header_timeout_seconds: 10.0,
        }
    }
}

impl Default for LogConfig {
    fn default() -> Self {
        LogConfig {
            format: LogFormat::Text,
        }
    }
}

impl Config {
    /// Reads and validates a config file. Relative paths in it are taken relative to the
    /// file's folder, so a config can travel with its folders (as `knitd demo` does).
    pub fn load(path: &Path) -> Result<Config, DaemonError> {
        let text = std::fs::read_to_string(path).map_err(|source| DaemonError::ConfigRead {
            path: path.to_path_buf(),
            source,
        })?;
        // Anchor at the absolute folder of the file, so the daemon does not depend on its
        // working directory.
        let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
        let base = absolute.parent().unwrap_or(Path::new("/"));
        Config::parse(&text, path, base)
    }

    /// Parses config text; `origin` names it in errors, `base` anchors relative paths.
    pub fn parse(text: &str, origin: &Path, base: &Path) -> Result<Config, DaemonError> {
        let mut config: Config = toml::from_str(text).map_err(|e| DaemonError::ConfigParse {
            path: origin.to_path_buf(),
            line: e
                .span()
                .map(|span| text[..span.start.min(text.len())].matches('\n').count() + 1),
            message: e.message().to_string(),
        })?;
        config.anchor_paths(base);
        config.validate(origin)?;
        Ok(config)
    }

    fn anchor_paths(&mut self, base: &Path) {
        let anchor = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        anchor(&mut self.paths.inbox);
        anchor(&mut self.paths.state);
        anchor(&mut self.paths.output);
        anchor(&mut self.paths.failed);
        for path in [
            self.share.dir.as_mut(),
            self.planning.patterns.as_mut(),
            self.planning.machines.as_mut(),
        ]
        .into_iter()
        .flatten()
        {
            anchor(path);
        }
    }

    fn validate(&self, origin: &Path) -> Result<(), DaemonError> {
        let invalid = |message: String| DaemonError::ConfigInvalid {
            path: origin.to_path_buf(),
            message,
        };
        if self.planning.workers == 0 {
            return Err(invalid("planning.workers must be at least 1".into()));
        }
        if self.planning.max_attempts == 0 {
            return Err(invalid("planning.max_attempts must be at least 1".into()));
        }
        for (name, value) in [
            ("inbox.poll_seconds", self.inbox.poll_seconds),
            ("inbox.settle_seconds", self.inbox.settle_seconds),
            (
                "share.retry_initial_seconds",
                self.share.retry_initial_seconds,
            ),
            ("share.retry_max_seconds", self.share.retry_max_seconds),
            (
                "planning.time_limit_seconds",
                self.planning.time_limit_seconds,
            ),
            (
                "api.header_timeout_seconds",
                self.api.header_timeout_seconds,
            ),
        ] {
            if !(value.is_finite() && (0.0..=MAX_CONFIG_SECONDS).contains(&value)) {
                return Err(invalid(format!(
                    "{name} must be a number of seconds from 0 to {MAX_CONFIG_SECONDS} (a year)"
                )));
            }
        }
        if !(1..=65_536).contains(&self.api.max_connections) {
            return Err(invalid(
                "api.max_connections must be from 1 to 65536".into(),
            ));
        }
        if self.api.header_timeout_seconds < 0.1 {
            return Err(invalid(
                "api.header_timeout_seconds must be at least 0.1".into(),
            ));
        }
        if self.planning.time_limit_seconds < 1.0 {
            return Err(invalid(
                "planning.time_limit_seconds must be at least 1".into(),
            ));
        }
        if !(64..=1 << 24).contains(&self.planning.memory_limit_mb) {
            return Err(invalid(
                "planning.memory_limit_mb must be from 64 to 16777216 (16 TiB)".into(),
            ));
        }
        if let Some(token) = &self.api.token {
            if token.trim().is_empty() || token.chars().any(char::is_control) {
                return Err(invalid(
                    "api.token must be a non-blank string without control characters".into(),
                ));
            }
        }
        if self.inbox.poll_seconds < 0.05 {
            return Err(invalid("inbox.poll_seconds must be at least 0.05".into()));
        }
        let mut seen = std::collections::HashSet::new();
        for m in &self.machines {
            if m.name.is_empty() || !m.name.chars().all(is_name_char) {
                return Err(invalid(format!(
                    "machine name {:?} may only use letters, digits, '-', '_' and '.'",
                    m.name
                )));
            }
            if !(m.mock_speed.is_finite() && m.mock_speed > 0.0) {
                return Err(invalid(format!(
                    "machine {:?}: mock_speed must be a positive number",
                    m.name
                )));
            }
            if !seen.insert(&m.name) {
                return Err(invalid(format!("machine {:?} is defined twice", m.name)));
            }
        }
        if !self.api.listen.ip().is_loopback() && self.api.token.as_deref().unwrap_or("").is_empty()
        {
            return Err(DaemonError::TokenRequired {
                listen: self.api.listen,
            });
        }
        Ok(())
    }

    /// The SQLite job store.
    pub fn store_path(&self) -> PathBuf {
        self.paths.state.join("jobs.sqlite")
    }

    /// Claimed designs and per-job state (cursor files).
    pub fn jobs_dir(&self) -> PathBuf {
        self.paths.state.join("jobs")
    }

    /// DAT files waiting for the share.
    pub fn spool_dir(&self) -> PathBuf {
        self.paths.state.join("spool")
    }

    /// The address the running API really listens on (written at start; differs from
    /// `api.listen` when that asks for port 0).
    pub fn api_addr_file(&self) -> PathBuf {
        self.paths.state.join("api.addr")
    }

    /// Looks a machine up by name.
    pub fn machine(&self, name: &str) -> Option<&MachineConfig> {
        self.machines.iter().find(|m| m.name == name)
    }
}

/// Characters allowed in machine names and job ids (safe in paths and URLs).
pub fn is_name_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_gives_the_defaults() {
        let config = Config::parse("", Path::new("k.toml"), Path::new("/base")).unwrap();
        assert_eq!(config.api.listen, SocketAddr::from(([127, 0, 0, 1], 7878)));
        assert_eq!(config.planning.workers, 1);
        assert_eq!(config.inbox.watch, WatchMode::Notify);
        assert_eq!(config.paths.inbox, PathBuf::from("/srv/knitd/inbox"));
    }

    #[test]
    fn the_bundled_config_parses_and_matches_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/knitd.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let config = Config::parse(&text, &path, Path::new("/")).unwrap();
        let mut expected = Config::default();
        expected.machines.push(MachineConfig {
            name: "kh868".into(),
            profile: "kh868".into(),
            port: "/dev/kh868".into(),
            mock_speed: 150.0,
            reset: Default::default(),
            boot_ms: 2000,
        });
        assert_eq!(config, expected);
    }

    #[test]
    fn relative_paths_are_anchored_at_the_config_folder() {
        let text = "[paths]\ninbox = \"in\"\n[share]\ndir = \"share\"\n";
        let config = Config::parse(text, Path::new("k.toml"), Path::new("/demo")).unwrap();
        assert_eq!(config.paths.inbox, PathBuf::from("/demo/in"));
        assert_eq!(config.share.dir, Some(PathBuf::from("/demo/share")));
    }

    #[test]
    fn unknown_option_is_an_error_with_its_line() {
        let text = "[inbox]\nsettle_seconds = 1\nsettle_secs = 2\n";
        let err = Config::parse(text, Path::new("k.toml"), Path::new("/")).unwrap_err();
        match err {
            DaemonError::ConfigParse { line, message, .. } => {
                assert_eq!(line, Some(3));
                assert!(message.contains("settle_secs"), "{message}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn non_loopback_listen_requires_a_token() {
        let text = "[api]\nlisten = \"0.0.0.0:7878\"\n";
        let err = Config::parse(text, Path::new("k.toml"), Path::new("/")).unwrap_err();
        assert!(matches!(err, DaemonError::TokenRequired { .. }));
        let text = "[api]\nlisten = \"0.0.0.0:7878\"\ntoken = \"s3cret\"\n";
        assert!(Config::parse(text, Path::new("k.toml"), Path::new("/")).is_ok());
    }

    #[test]
    fn duplicate_machine_names_are_rejected() {
        let text = "[[machine]]\nname = \"a\"\nport = \"mock\"\n[[machine]]\nname = \"a\"\nport = \"mock\"\n";
        let err = Config::parse(text, Path::new("k.toml"), Path::new("/")).unwrap_err();
        assert!(matches!(err, DaemonError::ConfigInvalid { .. }));
    }
}
