//! Reading a body mesh sequence (`[elastic.body] frames = "folder"`): OBJ frames of one
//! topology, in natural file-name order (`frame_2.obj` before `frame_10.obj`), timed by `fps`.
//! Every input is bounded: the number of files, frames and vertices.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};

use super::error::DesignError;
use super::garment::invalid;
use super::paths::resolve_in_bundle;
use crate::body::BodyTrack;
use crate::mesh::{check_topology, obj};

/// Most frames a sequence may have.
pub const MAX_FRAMES: usize = 1000;
/// Most directory entries looked at in the frames folder.
const MAX_ENTRIES: usize = 10_000;
/// Most vertices of one body frame.
pub const MAX_BODY_VERTICES: usize = 500_000;
/// Most vertex positions over all frames (memory: 24 bytes each).
pub const MAX_SEQUENCE_VERTICES: usize = 20_000_000;

const KEY: &str = "elastic.body.frames";

/// Reads the frames in `folder` (relative to the bundle `dir`); returns the folder's path and
/// the track with frame k at time k / fps.
pub(super) fn read_sequence(
    design_toml: &Path,
    dir: &Path,
    folder: &str,
    fps: f64,
) -> Result<(PathBuf, BodyTrack), DesignError> {
    let folder_path = resolve_in_bundle(design_toml, dir, KEY, folder)?;
    if !folder_path.is_dir() {
        return Err(invalid(
            design_toml,
            KEY,
            &format!("{folder:?}, which is not a folder"),
            "name a folder of the bundle that holds the body's OBJ frames",
        ));
    }
    let unreadable = |source| DesignError::Unreadable {
        path: folder_path.clone(),
        source,
    };
    let mut names = Vec::new();
    for (seen, entry) in std::fs::read_dir(&folder_path)
        .map_err(unreadable)?
        .enumerate()
    {
        if seen >= MAX_ENTRIES {
            return Err(invalid(
                design_toml,
                KEY,
                &format!("a folder with more than {MAX_ENTRIES} entries"),
                "keep only the OBJ frames in the folder",
            ));
        }
        let entry = entry.map_err(unreadable)?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if !name.starts_with('.') && name.to_ascii_lowercase().ends_with(".obj") {
            names.push(name);
        }
    }
    if names.len() < 2 {
        return Err(invalid(
            design_toml,
            KEY,
            &format!("a folder with {} OBJ frame(s)", names.len()),
            "a motion needs at least 2 frames (files ending in .obj)",
        ));
    }
    if names.len() > MAX_FRAMES {
        return Err(invalid(
            design_toml,
            KEY,
            &format!("a folder with {} OBJ frames", names.len()),
            &format!("a motion may have at most {MAX_FRAMES} frames; sample it more coarsely"),
        ));
    }
    names.sort_by(|a, b| natural_order(a, b));
    let mut triangles = Vec::new();
    let mut frames_mm = Vec::with_capacity(names.len());
    let mut times_s = Vec::with_capacity(names.len());
    for (k, name) in names.iter().enumerate() {
        let file = resolve_in_bundle(design_toml, dir, KEY, &format!("{folder}/{name}"))?;
        let text = super::paths::read_design_file(&file, super::paths::MAX_DESIGN_FILE_BYTES)?;
        let mesh = obj::parse_obj(&text, &file.display().to_string()).map_err(|source| {
            use miette::Diagnostic as _;
            let help = source
                .help()
                .map(|h| h.to_string())
                .unwrap_or_else(|| "repair the frame in a modelling tool".into());
            DesignError::MeshFile { source, help }
        })?;
        if k == 0 {
            if mesh.vertex_count() > MAX_BODY_VERTICES
                || mesh.vertex_count() * names.len() > MAX_SEQUENCE_VERTICES
            {
                return Err(invalid(
                    design_toml,
                    KEY,
                    &format!(
                        "{} frames of {} vertices",
                        names.len(),
                        mesh.vertex_count()
                    ),
                    &format!("a body frame may have at most {MAX_BODY_VERTICES} vertices and a sequence {MAX_SEQUENCE_VERTICES} in all; decimate the body"),
                ));
            }
            check_topology(&mesh).map_err(|source| {
                use miette::Diagnostic as _;
                let help = source.help().map(|h| h.to_string()).unwrap_or_default();
                DesignError::Mesh {
                    path: file.clone(),
                    source,
                    help,
                }
            })?;
            triangles = mesh.triangles;
        } else if mesh.vertex_count() != frames_mm.first().map_or(0, Vec::len)
            || mesh.triangles != triangles
        {
            return Err(invalid(
                design_toml,
                KEY,
                &format!(
                    "a sequence whose frame {name} has another topology than {} ({} vertices and {} triangles against {} and {})",
                    names[0],
                    mesh.vertex_count(),
                    mesh.triangle_count(),
                    frames_mm.first().map_or(0, Vec::len),
                    triangles.len()
                ),
                "every frame must be the same mesh (same vertices and faces in the same order) in another pose",
            ));
        }
        frames_mm.push(mesh.positions);
        times_s.push(k as f64 / fps);
    }
    Ok((
        folder_path,
        BodyTrack {
            triangles,
            times: times_s,
            frames: frames_mm,
        },
    ))
}

/// File-name order with digit runs compared as numbers (`f2` < `f10`).
fn natural_order(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.as_bytes(), b.as_bytes());
    loop {
        match (x.first(), y.first()) {
            (None, None) => return a.cmp(b),
            (None, _) => return Ordering::Less,
            (_, None) => return Ordering::Greater,
            (Some(p), Some(q)) if p.is_ascii_digit() && q.is_ascii_digit() => {
                let dx = x.iter().take_while(|c| c.is_ascii_digit()).count();
                let dy = y.iter().take_while(|c| c.is_ascii_digit()).count();
                let (nx, ny) = (trim_zeros(&x[..dx]), trim_zeros(&y[..dy]));
                let by_value = nx.len().cmp(&ny.len()).then_with(|| nx.cmp(ny));
                if by_value != Ordering::Equal {
                    return by_value;
                }
                x = &x[dx..];
                y = &y[dy..];
            }
            (Some(p), Some(q)) => {
                if p != q {
                    return p.cmp(q);
                }
                x = &x[1..];
                y = &y[1..];
            }
        }
    }
}

fn trim_zeros(digits: &[u8]) -> &[u8] {
    let zeros = digits.iter().take_while(|&&c| c == b'0').count();
    &digits[zeros..]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order_compares_numbers_by_value() {
        let mut names = vec!["f10.obj", "f2.obj", "f1.obj", "f02.obj", "g.obj", "f.obj"];
        names.sort_by(|a, b| natural_order(a, b));
        assert_eq!(
            names,
            vec!["f.obj", "f1.obj", "f02.obj", "f2.obj", "f10.obj", "g.obj"]
        );
    }
}
