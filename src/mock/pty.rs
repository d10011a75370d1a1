//! The mock's end of a pseudo-terminal: the master side, non-blocking under tokio, with the
//! slave in raw mode from the start (so nothing is echoed or line-buffered before the host
//! opens it), and an optional stable symlink to the slave path.

use std::io;
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};

use nix::fcntl::{fcntl, FcntlArg, OFlag};
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, ControlFlags, SetArg};
use tokio::io::unix::AsyncFd;

use super::MockError;

/// The master side of a pty.
pub struct Pty {
    /// `None` only transiently while re-registering.
    master: Option<AsyncFd<OwnedFd>>,
    pub slave_path: PathBuf,
}

fn pty_err(what: &str, e: impl std::fmt::Display) -> MockError {
    MockError::Pty {
        detail: format!("{what}: {e}"),
    }
}

impl Pty {
    /// Opens a new pty (inside a tokio runtime).
    pub fn open() -> Result<Pty, MockError> {
        let pair = nix::pty::openpty(None, None).map_err(|e| pty_err("openpty", e))?;
        let mut t = tcgetattr(&pair.slave).map_err(|e| pty_err("tcgetattr", e))?;
        cfmakeraw(&mut t);
        tcsetattr(&pair.slave, SetArg::TCSANOW, &t).map_err(|e| pty_err("tcsetattr", e))?;
        let slave_path = nix::unistd::ttyname(&pair.slave).map_err(|e| pty_err("ttyname", e))?;
        // The host opens the slave by path; holding it here would keep its exclusive lock.
        drop(pair.slave);
        let flags = fcntl(&pair.master, FcntlArg::F_GETFL).map_err(|e| pty_err("fcntl", e))?;
        let flags = OFlag::from_bits_truncate(flags) | OFlag::O_NONBLOCK;
        fcntl(&pair.master, FcntlArg::F_SETFL(flags)).map_err(|e| pty_err("fcntl", e))?;
        let master = register(pair.master).map_err(|e| pty_err("register with tokio", e))?;
        Ok(Pty {
            master: Some(master),
            slave_path,
        })
    }

    fn fd(&self) -> io::Result<&AsyncFd<OwnedFd>> {
        self.master
            .as_ref()
            .ok_or_else(|| io::Error::other("pty master not registered"))
    }

    /// Forgets tokio's readiness state. Once the host closes the slave, tokio keeps the fd
    /// "read closed" for good (readable at once, forever); a fresh registration lets the mock
    /// wait properly for the next host.
    pub fn reregister(&mut self) -> io::Result<()> {
        if let Some(fd) = self.master.take() {
            self.master = Some(register(fd.into_inner())?);
        }
        Ok(())
    }

    /// Reads what the host wrote. An error (EIO, or a hang-up) means no host has the slave
    /// open: call [`Pty::reregister`] before reading again.
    pub async fn read(&self, buf: &mut [u8]) -> io::Result<usize> {
        let fd = self.fd()?;
        // The first readiness without data is stale (cleared now); a second one in a row means
        // a hang-up: tokio then keeps the fd ready for good and waiting again would spin.
        for _ in 0..2 {
            let mut guard = fd.readable().await?;
            match guard.try_io(|fd| nix::unistd::read(fd.get_ref(), buf).map_err(io::Error::from)) {
                Ok(result) => return result,
                Err(_would_block) => continue,
            }
        }
        Err(io::Error::other("readiness without data (hang-up)"))
    }

    /// Writes to the host; bytes nobody reads are lost, as on a real serial line.
    pub fn write(&self, bytes: &[u8]) {
        let mut rest = bytes;
        while !rest.is_empty() {
            match self.try_write(rest) {
                Ok(n) if n > 0 => rest = &rest[n..],
                _ => return,
            }
        }
    }

    /// Writes what fits without blocking; `Ok(0)` when the buffer towards the host is full.
    pub fn try_write(&self, bytes: &[u8]) -> io::Result<usize> {
        let fd = self.fd()?;
        match nix::unistd::write(fd.get_ref(), bytes) {
            Ok(n) => Ok(n),
            Err(nix::errno::Errno::EAGAIN) => Ok(0),
            Err(e) => Err(io::Error::from(e)),
        }
    }

    /// Waits until the host side can take more bytes.
    pub async fn writable(&self) -> io::Result<()> {
        let fd = self.fd()?;
        let mut guard = fd.writable().await?;
        guard.clear_ready();
        Ok(())
    }

    /// Is the host holding DTR low? A host drops DTR the POSIX way, by setting the output
    /// speed to B0 (a real USB-serial driver then drops the DTR line); the master side of a
    /// pty sees the slave's settings.
    pub fn dtr_low(&self) -> bool {
        let Ok(fd) = self.fd() else { return false };
        match tcgetattr(fd.get_ref()) {
            Ok(t) => (t.control_flags & ControlFlags::CBAUD).is_empty(),
            Err(_) => false,
        }
    }
}

/// Points `link` at `target` atomically (a temporary symlink renamed over the old one).
pub fn relink(link: &Path, target: &Path) -> Result<(), MockError> {
    let tmp = link.with_extension("knitd-link-tmp");
    let _ = std::fs::remove_file(&tmp);
    let err = |e: io::Error| MockError::Link {
        path: link.to_path_buf(),
        detail: e.to_string(),
    };
    std::os::unix::fs::symlink(target, &tmp).map_err(err)?;
    std::fs::rename(&tmp, link).map_err(err)
}

fn register(fd: OwnedFd) -> io::Result<AsyncFd<OwnedFd>> {
    // `AsyncFd::new` is deprecated because a borrowed fd could be closed behind tokio's back;
    // here the OwnedFd moves into the AsyncFd, so nothing else can close it, and the unsafe
    // `register` is not available under `forbid(unsafe_code)`.
    #[allow(deprecated)]
    AsyncFd::new(fd)
}
