//! Small file-system helpers the daemon needs: folder fingerprints (to see a copy settle),
//! moving folders across file systems, checksums, the wall clock.

use std::fs;
use std::io::{self, Read};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use crc::{Crc, CRC_64_XZ};

/// What changes whenever anything inside a folder is still being written: the number of
/// entries, their total size and the newest modification time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fingerprint {
    pub entries: u64,
    pub bytes: u64,
    pub newest_mtime_ns: u128,
}

/// Fingerprints `dir` recursively (symlinks are not followed).
pub fn fingerprint(dir: &Path) -> io::Result<Fingerprint> {
    let mut fp = Fingerprint {
        entries: 0,
        bytes: 0,
        newest_mtime_ns: 0,
    };
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in fs::read_dir(&d)? {
            let entry = entry?;
            let meta = entry.path().symlink_metadata()?;
            fp.entries += 1;
            fp.bytes += meta.len();
            let mtime = meta
                .modified()
                .ok()
                .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_nanos());
            fp.newest_mtime_ns = fp.newest_mtime_ns.max(mtime);
            if meta.is_dir() {
                stack.push(entry.path());
            }
        }
    }
    Ok(fp)
}

/// Whether an IO error is "rename across file systems".
pub fn is_cross_device(err: &io::Error) -> bool {
    err.raw_os_error() == Some(nix::libc::EXDEV)
}

/// Copies a folder tree (files are fsynced, so the copy is durable before the source goes).
pub fn copy_dir(from: &Path, to: &Path) -> io::Result<()> {
    fs::create_dir_all(to)?;
    for entry in fs::read_dir(from)? {
        let entry = entry?;
        let src = entry.path();
        let dst = to.join(entry.file_name());
        let kind = entry.file_type()?;
        if kind.is_dir() {
            copy_dir(&src, &dst)?;
        } else if kind.is_file() {
            fs::copy(&src, &dst)?;
            fs::File::open(&dst)?.sync_all()?;
        }
        // Symlinks and special files are not part of a design bundle; they are left behind.
    }
    crate::atomic::sync_dir(to)
}

/// Moves a folder: a durable rename when both sides share a file system, otherwise a copy
/// followed by removing the source. `to` must not exist.
pub fn move_dir(from: &Path, to: &Path) -> io::Result<()> {
    match crate::atomic::rename_durable(from, to) {
        Ok(()) => Ok(()),
        Err(e) if is_cross_device(&e) => {
            let staging = to.with_extension("knitd-copy");
            if staging.exists() {
                fs::remove_dir_all(&staging)?;
            }
            copy_dir(from, &staging)?;
            crate::atomic::rename_durable(&staging, to)?;
            fs::remove_dir_all(from)
        }
        Err(e) => Err(e),
    }
}

/// CRC-64/XZ of a byte stream, as 16 lowercase hex digits, and the stream's length.
pub fn checksum(mut reader: impl Read) -> io::Result<(u64, String)> {
    const CRC: Crc<u64> = Crc::<u64>::new(&CRC_64_XZ);
    let mut digest = CRC.digest();
    let mut buf = vec![0u8; 64 * 1024];
    let mut len = 0u64;
    loop {
        let n = reader.read(&mut buf)?;
        if n == 0 {
            break;
        }
        digest.update(&buf[..n]);
        len += n as u64;
    }
    Ok((len, format!("{:016x}", digest.finalize())))
}

/// Checksum of a file.
pub fn file_checksum(path: &Path) -> io::Result<(u64, String)> {
    checksum(fs::File::open(path)?)
}

/// Wall-clock Unix milliseconds (retry schedules).
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// A compact UTC time stamp for job ids: `YYYYMMDD-HHMMSS-mmm`.
pub fn stamp(unix_ms: i64) -> String {
    let ms = unix_ms.rem_euclid(1000);
    let secs = unix_ms.div_euclid(1000);
    let (days, day_secs) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}{month:02}{day:02}-{:02}{:02}{:02}-{ms:03}",
        day_secs / 3600,
        day_secs / 60 % 60,
        day_secs % 60
    )
}

/// This host's name (claims in a shared inbox are tagged with it).
pub fn hostname() -> String {
    fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "localhost".to_string())
}

/// Keeps only characters safe in file names and URLs (`[A-Za-z0-9._-]`), others become `_`.
pub fn safe_name(name: &str) -> String {
    let cleaned: String = name
        .chars()
        .map(|c| {
            if super::config::is_name_char(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    let trimmed = cleaned.trim_start_matches('.');
    if trimmed.is_empty() {
        "design".to_string()
    } else {
        trimmed.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprint_changes_when_a_file_grows() {
        let dir = tempfile::tempdir().unwrap();
        fs::create_dir(dir.path().join("sub")).unwrap();
        fs::write(dir.path().join("sub/mesh.obj"), b"v 0 0 0\n").unwrap();
        let a = fingerprint(dir.path()).unwrap();
        assert_eq!(a, fingerprint(dir.path()).unwrap());
        fs::write(dir.path().join("sub/mesh.obj"), b"v 0 0 0\nv 1 0 0\n").unwrap();
        let b = fingerprint(dir.path()).unwrap();
        assert_ne!(a, b);
        assert_eq!(b.entries, 2);
    }

    #[test]
    fn copy_dir_copies_the_tree() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("a");
        fs::create_dir_all(src.join("m")).unwrap();
        fs::write(src.join("design.toml"), b"x").unwrap();
        fs::write(src.join("m/body.obj"), b"y").unwrap();
        copy_dir(&src, &dir.path().join("b")).unwrap();
        assert_eq!(fs::read(dir.path().join("b/m/body.obj")).unwrap(), b"y");
    }

    #[test]
    fn checksum_is_crc64_xz() {
        // The CRC-64/XZ check value of "123456789".
        let (len, sum) = checksum(&b"123456789"[..]).unwrap();
        assert_eq!((len, sum.as_str()), (9, "995dc9bbdf1939fa"));
    }

    #[test]
    fn stamps_are_utc_civil_time() {
        assert_eq!(stamp(0), "19700101-000000-000");
        // 2026-12-12T07:53:20.123Z
        assert_eq!(stamp(1_797_062_000_123), "20261212-075320-123");
        // 2024-02-29T23:59:59.999Z (leap day)
        assert_eq!(stamp(1_709_251_199_999), "20240229-235959-999");
    }

    #[test]
    fn safe_names() {
        assert_eq!(safe_name("my vest (2)"), "my_vest__2_");
        assert_eq!(safe_name("..."), "design");
        assert_eq!(safe_name("ok-1.a"), "ok-1.a");
    }
}
