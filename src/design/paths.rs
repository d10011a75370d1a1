//! Resolving file names inside a design bundle without ever leaving its folder.

use std::path::{Component, Path, PathBuf};

use super::error::DesignError;

/// Largest file a design may name (a garment mesh is far smaller; this guards against a wrong file).
pub const MAX_DESIGN_FILE_BYTES: u64 = 256 * 1024 * 1024;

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
    fn names_a_missing_file() {
        let dir = bundle();
        let toml = dir.path().join("design.toml");
        let err = resolve_in_bundle(&toml, dir.path(), "garment.mesh", "missing.obj").unwrap_err();
        assert!(matches!(err, DesignError::Unreadable { .. }));
        assert!(err.to_string().contains("missing.obj"), "{err}");
    }
}
