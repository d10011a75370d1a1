//! PLY writing: the garment mesh with a per-vertex `distance` property (`field.ply`), and the
//! simulated garment per pose with per-vertex sliding and per-face stress.
//!
//! Binary little-endian PLY 1.0: `element vertex N` with `float x, y, z, distance`, then
//! `element face M` with `list uchar int vertex_indices`. `float` is 32-bit IEEE, as the PLY
//! format defines it.

use super::TriMesh;

/// Formats `mesh` with one `distance` value per vertex as binary little-endian PLY.
/// Panics if `distance` does not have one value per vertex (a caller bug, not user input).
pub fn format_ply_with_distance(mesh: &TriMesh, distance: &[f64]) -> Vec<u8> {
    format_ply(
        &mesh.positions,
        &mesh.triangles,
        "knitd geodesic field, millimetres",
        &[("distance", distance)],
        &[],
    )
}

/// A property of every vertex or every face: its name and one value per element.
pub type Property<'a> = (&'a str, &'a [f64]);

/// Binary little-endian PLY of a triangle mesh with `float` properties per vertex (after
/// x, y, z) and per face (after `vertex_indices`). Panics if a property does not have one value
/// per element (a caller bug, not user input).
pub fn format_ply(
    positions: &[nalgebra::Vector3<f64>],
    triangles: &[[u32; 3]],
    comment: &str,
    vertex_properties: &[Property<'_>],
    face_properties: &[Property<'_>],
) -> Vec<u8> {
    for (name, values) in vertex_properties {
        assert_eq!(values.len(), positions.len(), "one {name} per vertex");
    }
    for (name, values) in face_properties {
        assert_eq!(values.len(), triangles.len(), "one {name} per face");
    }
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment {comment}\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n",
        positions.len()
    );
    for (name, _) in vertex_properties {
        header.push_str(&format!("property float {name}\n"));
    }
    header.push_str(&format!(
        "element face {}\nproperty list uchar int vertex_indices\n",
        triangles.len()
    ));
    for (name, _) in face_properties {
        header.push_str(&format!("property float {name}\n"));
    }
    header.push_str("end_header\n");
    let mut out = Vec::with_capacity(
        header.len()
            + positions.len() * 4 * (3 + vertex_properties.len())
            + triangles.len() * (13 + 4 * face_properties.len()),
    );
    out.extend_from_slice(header.as_bytes());
    for (i, p) in positions.iter().enumerate() {
        for value in [p.x, p.y, p.z] {
            out.extend_from_slice(&(value as f32).to_le_bytes());
        }
        for (_, values) in vertex_properties {
            out.extend_from_slice(&(values[i] as f32).to_le_bytes());
        }
    }
    for (f, t) in triangles.iter().enumerate() {
        out.push(3);
        for &v in t {
            out.extend_from_slice(&(v as i32).to_le_bytes());
        }
        for (_, values) in face_properties {
            out.extend_from_slice(&(values[f] as f32).to_le_bytes());
        }
    }
    out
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

    #[test]
    fn face_properties_follow_the_indices() {
        let p = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
        ];
        let bytes = format_ply(&p, &[[0, 1, 2]], "test", &[], &[("stress_kpa", &[3.5])]);
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("vertex_indices\nproperty float stress_kpa\nend_header\n"));
        let tail = &bytes[bytes.len() - 4..];
        assert_eq!(f32::from_le_bytes(tail.try_into().expect("4 bytes")), 3.5);
    }
}
