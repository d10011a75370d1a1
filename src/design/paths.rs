//! Resolving file names inside a design bundle without ever leaving its folder.

use std::path::{Component, Path, PathBuf};

use super::error::DesignError;

/// Largest file a design may name (a garment mesh is far smaller; this guards against a wrong file).
pub const MAX_DESIGN_FILE_BYTES: u64 = 256 * 1024 * 1024;

/// Reads a design file as text: only a regular file (a FIFO, a device or a socket is refused by
/// its type, without blocking on it), at most `limit` bytes.
pub fn read_design_file(path: &Path, limit: u64) -> Result<String, DesignError> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let unreadable = |source| DesignError::Unreadable {
        path: path.to_path_buf(),
        source,
    };
    // O_NONBLOCK: opening a FIFO for reading would otherwise wait for a writer for ever. The
    // type is then checked on the open file itself, so it cannot change in between.
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(nix::fcntl::OFlag::O_NONBLOCK.bits())
        .open(path)
        .map_err(unreadable)?;
    let meta = file.metadata().map_err(unreadable)?;
    if !meta.is_file() {
        return Err(DesignError::NotAFile {
            path: path.to_path_buf(),
            kind: file_kind(&meta.file_type()),
        });
    }
    if meta.len() > limit {
        return Err(DesignError::TooLarge {
            path: path.to_path_buf(),
            size: meta.len(),
            limit,
        });
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    // `take`: a file that grows while it is read still stops at the limit.
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(unreadable)?;
    if bytes.len() as u64 > limit {
        return Err(DesignError::TooLarge {
            path: path.to_path_buf(),
            size: bytes.len() as u64,
            limit,
        });
    }
    String::from_utf8(bytes).map_err(|e| {
        unreadable(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "not UTF-8 text (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        ))
    })
}

fn file_kind(t: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if t.is_dir() {
        "a folder"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_block_device() || t.is_char_device() {
        "a device"
    } else {
        "not a regular file"
    }
}

/// Resolves `file` (as written in `design.toml` under `key`) inside the design folder `dir`.
///
/// Refuses absolute paths, `..` components and symlinks that resolve outside the folder, and
/// files larger than [`MAX_DESIGN_FILE_BYTES`].
pub fn resolve_in_bundle(
    design_toml: &Path,
    dir: &Path,
    key: &str,
    file: &str,
) -> Result<PathBuf, DesignError> {
    let escapes = || DesignError::PathEscapes {
        path: design_toml.to_path_buf(),
        key: key.to_string(),
        file: file.to_string(),
    };
    let relative = Path::new(file);
    let lexically_inside = relative
        .components()
        .all(|c| matches!(c, Component::Normal(_) | Component::CurDir));
    if file.is_empty() || !lexically_inside {
        return Err(escapes());
    }
    let joined = dir.join(relative);
    let unreadable = |source| DesignError::Unreadable {
        path: joined.clone(),
        source,
    };
    let real_dir = dir
        .canonicalize()
        .map_err(|source| DesignError::Unreadable {
            path: dir.to_path_buf(),
            source,
        })?;
    let real_file = joined.canonicalize().map_err(unreadable)?;
    if !real_file.starts_with(&real_dir) {
        return Err(escapes());
    }
    let size = std::fs::metadata(&real_file).map_err(unreadable)?.len();
    if size > MAX_DESIGN_FILE_BYTES {
        return Err(DesignError::TooLarge {
            path: joined,
            size,
            limit: MAX_DESIGN_FILE_BYTES,
        });
    }
    Ok(joined)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bundle() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("garment.obj"), "v 0 0 0\n").unwrap();
        dir
    }

    #[test]
    fn accepts_a_file_inside_the_folder() {
        let dir = bundle();
        let toml = dir.path().join("design.toml");
        let p = resolve_in_bundle(&toml, dir.path(), "garment.mesh", "garment.obj").unwrap();
        assert_eq!(p, dir.path().join("garment.obj"));
    }

    #[test]
    fn refuses_parent_and_absolute_paths() {
        let dir = bundle();
        let toml = dir.path().join("design.toml");
        for bad in ["../garment.obj", "/etc/passwd", "a/../../x.obj", ""] {
            let err = resolve_in_bundle(&toml, dir.path(), "garment.mesh", bad).unwrap_err();
            assert!(
                matches!(err, DesignError::PathEscapes { .. }),
                "{bad}: {err}"
            );
        }
    }

    #[test]
    fn refuses_a_symlink_that_leaves_the_folder() {
        let outside = tempfile::tempdir().unwrap();
        std::fs::write(outside.path().join("secret.obj"), "v 0 0 0\n").unwrap();
        let dir = bundle();
        std::os::unix::fs::symlink(
            outside.path().join("secret.obj"),
            dir.path().join("link.obj"),
        )
        .unwrap();
        let toml = dir.path().join("design.toml");
        let err = resolve_in_bundle(&toml, dir.path(), "garment.mesh", "link.obj").unwrap_err();
        assert!(matches!(err, DesignError::PathEscapes { .. }), "{err}");
    }

    #[test]
    fn a_fifo_is_refused_by_its_type_without_blocking() {
        let dir = bundle();
        let fifo = dir.path().join("garment.obj");
        std::fs::remove_file(&fifo).unwrap();
        nix::unistd::mkfifo(&fifo, nix::sys::stat::Mode::S_IRWXU).unwrap();
        let err = read_design_file(&fifo, 1024).unwrap_err();
        assert!(matches!(err, DesignError::NotAFile { .. }), "{err}");
        assert!(err.to_string().contains("FIFO"), "{err}");
    }

    #[test]
    fn a_file_over_the_limit_is_refused() {
        let dir = bundle();
        let err = read_design_file(&dir.path().join("garment.obj"), 3).unwrap_err();
        assert!(matches!(err, DesignError::TooLarge { .. }), "{err}");
    }

    #[test]
    fn names_a_missing_file() {
        let dir = bundle();
        let toml = dir.path().join("design.toml");
        let err = resolve_in_bundle(&toml, dir.path(), "garment.mesh", "missing.obj").unwrap_err();
        assert!(matches!(err, DesignError::Unreadable { .. }));
        assert!(err.to_string().contains("missing.obj"), "{err}");
    }
}
