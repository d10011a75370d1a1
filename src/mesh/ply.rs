//! PLY writing: the garment mesh with a per-vertex `distance` property (`field.ply`).
//!
//! Binary little-endian PLY 1.0: `element vertex N` with `float x, y, z, distance`, then
//! `element face M` with `list uchar int vertex_indices`. `float` is 32-bit IEEE, as the PLY
//! format defines it.

use std::path::Path;

use super::{MeshError, TriMesh};

/// Formats `mesh` with one `distance` value per vertex as binary little-endian PLY.
/// Panics if `distance` does not have one value per vertex (a caller bug, not user input).
pub fn format_ply_with_distance(mesh: &TriMesh, distance: &[f64]) -> Vec<u8> {
    assert_eq!(
        distance.len(),
        mesh.vertex_count(),
        "one distance per vertex"
    );
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment knitd geodesic field, millimetres\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         property float distance\nelement face {}\nproperty list uchar int vertex_indices\n\
         end_header\n",
        mesh.vertex_count(),
        mesh.triangle_count()
    );
    let mut out =
        Vec::with_capacity(header.len() + mesh.vertex_count() * 16 + mesh.triangle_count() * 13);
    out.extend_from_slice(header.as_bytes());
    for (p, d) in mesh.positions.iter().zip(distance) {
        for value in [p.x, p.y, p.z, *d] {
            out.extend_from_slice(&(value as f32).to_le_bytes());
        }
    }
    for t in &mesh.triangles {
        out.push(3);
        for &v in t {
            out.extend_from_slice(&(v as i32).to_le_bytes());
        }
    }
    out
}

/// Writes [`format_ply_with_distance`] to `path` atomically.
pub fn write_ply_with_distance(
    path: &Path,
    mesh: &TriMesh,
    distance: &[f64],
) -> Result<(), MeshError> {
    crate::atomic::write_atomic(path, &format_ply_with_distance(mesh, distance)).map_err(|source| {
        MeshError::Io {
            action: "write",
            path: path.display().to_string(),
            source,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn layout_matches_the_header() {
        let mesh = TriMesh::new(
            vec![
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(1.5, 0.0, 0.0),
                Vector3::new(0.0, 2.0, -1.0),
            ],
            vec![[0, 1, 2]],
        );
        let bytes = format_ply_with_distance(&mesh, &[0.0, 1.5, -2.25]);
        let end = b"end_header\n";
        let body_at = bytes
            .windows(end.len())
            .position(|w| w == end)
            .expect("header ends")
            + end.len();
        let header = std::str::from_utf8(&bytes[..body_at]).expect("ascii header");
        assert!(header.contains("element vertex 3\n"));
        assert!(header.contains("property float distance\n"));
        assert!(header.contains("element face 1\n"));
        let body = &bytes[body_at..];
        assert_eq!(body.len(), 3 * 16 + 13);
        let float =
            |i: usize| f32::from_le_bytes(body[i * 4..i * 4 + 4].try_into().expect("4 bytes"));
        assert_eq!(float(4), 1.5); // vertex 1 x
        assert_eq!(float(11), -2.25); // vertex 2 distance
        assert_eq!(body[48], 3);
        assert_eq!(
            i32::from_le_bytes(body[57..61].try_into().expect("4 bytes")),
            2
        );
    }
}
