//! Helpers shared by the integration tests.
// Not every test module uses every helper.
#![allow(dead_code, unused_macros)]

use std::path::PathBuf;
use std::process::Command;

/// The `knitd` binary built for these tests.
pub fn knitd_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_knitd"))
}

/// A `Command` for the `knitd` binary with logging kept quiet.
pub fn knitd() -> Command {
    let mut cmd = Command::new(knitd_bin());
    cmd.env("RUST_LOG", "warn");
    cmd
}

/// The repository root (for bundled examples and config).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A fresh temporary folder for one test; kept (and printed) when the test fails so it can be
/// inspected, removed otherwise.
pub struct TestDir(Option<tempfile::TempDir>);

impl TestDir {
    pub fn new(name: &str) -> TestDir {
        let dir = tempfile::Builder::new()
            .prefix(&format!("knitd-{name}-"))
            .tempdir()
            .expect("create a temporary test folder");
        TestDir(Some(dir))
    }

    pub fn path(&self) -> &std::path::Path {
        self.0
            .as_ref()
            .map(|d| d.path())
            .expect("test folder present until drop")
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if let Some(dir) = self.0.take() {
            if std::thread::panicking() {
                eprintln!("test folder kept: {}", dir.keep().display());
            }
        }
    }
}

/// `knitd_test!(name, |dir| { ... })`: a test with its own fresh temporary folder `dir: &Path`.
macro_rules! knitd_test {
    ($name:ident, |$dir:ident| $body:block) => {
        #[test]
        fn $name() {
            let test_dir = $crate::util::TestDir::new(stringify!($name));
            let $dir: &std::path::Path = test_dir.path();
            $body
        }
    };
}
