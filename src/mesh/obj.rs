//! Wavefront OBJ reading and writing (triangles only).
//!
//! `parse_obj` / `format_obj` are pure: files are read by `design` and written at the edges.
//! Read: `v x y z` (an optional 4th weight or 3 colour components are ignored), `f` with
//! 1-based or negative indices and `a/t/n` forms, `g`/`o` names become face groups; `vt`,
//! `vn`, `vp`, `s`, `l`, `mtllib`, `usemtl` and comments are ignored. Anything else is an
//! error naming the line.

use crate::text::quote;
use std::fmt::Write as _;

use nalgebra::Vector3;

use super::{MeshError, TriMesh};

/// Parses OBJ text. `name` is used in error messages (usually the file path).
pub fn parse_obj(text: &str, name: &str) -> Result<TriMesh, MeshError> {
    let syntax = |line: usize, message: String| MeshError::ObjSyntax {
        path: name.to_string(),
        line,
        message,
    };
    let mut positions: Vec<Vector3<f64>> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut face_group: Vec<Option<u32>> = Vec::new();
    let mut group_names: Vec<String> = Vec::new();
    let mut current: Option<u32> = None;

    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.split('#').next().unwrap_or("").trim();
        let mut words = line.split_whitespace();
        let Some(keyword) = words.next() else {
            continue;
        };
        match keyword {
            "v" => {
                let numbers: Vec<&str> = words.collect();
                if !matches!(numbers.len(), 3 | 4 | 6 | 7) {
                    return Err(syntax(
                        line_no,
                        format!("`v` needs 3 coordinates, found {} values", numbers.len()),
                    ));
                }
                let mut xyz = [0.0; 3];
                for (k, word) in numbers.iter().take(3).enumerate() {
                    let value: f64 = word.parse().map_err(|_| {
                        syntax(line_no, format!("`{}` is not a number", quote(word)))
                    })?;
                    if !value.is_finite() {
                        return Err(MeshError::NonFiniteCoordinate {
                            path: name.to_string(),
                            line: line_no,
                        });
                    }
                    xyz[k] = value;
                }
                positions.push(Vector3::from(xyz));
            }
            "f" => {
                let corners: Vec<&str> = words.collect();
                if corners.len() != 3 {
                    if corners.len() < 3 {
                        return Err(syntax(
                            line_no,
                            format!("`f` needs 3 vertices, found {}", corners.len()),
                        ));
                    }
                    return Err(MeshError::NonTriangleFace {
                        path: name.to_string(),
                        line: line_no,
                        corners: corners.len(),
                    });
                }
                let mut tri = [0u32; 3];
                for (k, corner) in corners.iter().enumerate() {
                    let index_text = corner.split('/').next().unwrap_or("");
                    let index: i64 = index_text.parse().map_err(|_| {
                        syntax(
                            line_no,
                            format!("`{}` is not a vertex index", quote(corner)),
                        )
                    })?;
                    let n = positions.len() as i64;
                    let resolved = if index > 0 { index - 1 } else { n + index };
                    if index == 0 || resolved < 0 || resolved >= n {
                        return Err(MeshError::BadVertexIndex {
                            path: name.to_string(),
                            line: line_no,
                            index,
                            vertex_count: positions.len(),
                        });
                    }
                    tri[k] = resolved as u32;
                }
                triangles.push(tri);
                face_group.push(current);
            }
            "g" | "o" => {
                let group = words.collect::<Vec<_>>().join(" ");
                let group = if group.is_empty() {
                    "default".to_string()
                } else {
                    group
                };
                current = Some(intern(&mut group_names, &group));
            }
            "vt" | "vn" | "vp" | "s" | "l" | "mtllib" | "usemtl" => {}
            other => {
                return Err(syntax(
                    line_no,
                    format!("unknown OBJ keyword `{}`", quote(other)),
                ))
            }
        }
        if positions.len() > u32::MAX as usize - 1 {
            return Err(syntax(line_no, "too many vertices".into()));
        }
    }
    if triangles.is_empty() {
        return Err(MeshError::Empty {
            path: name.to_string(),
        });
    }
    let face_groups = if group_names.is_empty() {
        Vec::new()
    } else {
        // Faces before the first `g`/`o` go into a group called "default".
        face_group
            .iter()
            .map(|g| match g {
                Some(g) => *g,
                None => intern(&mut group_names, "default"),
            })
            .collect()
    };
    Ok(TriMesh {
        positions,
        triangles,
        face_groups,
        group_names,
    })
}

/// Index of `name` in `names`, appending it if new.
fn intern(names: &mut Vec<String>, name: &str) -> u32 {
    match names.iter().position(|n| n == name) {
        Some(i) => i as u32,
        None => {
            names.push(name.to_string());
            (names.len() - 1) as u32
        }
    }
}

/// Formats a mesh as OBJ. Coordinates are written in Rust's shortest round-trip form, so
/// [`parse_obj`] gives back exactly the same numbers. Groups are written as `g` lines.
pub fn format_obj(mesh: &TriMesh) -> String {
    let mut out = String::with_capacity(mesh.vertex_count() * 40 + mesh.triangle_count() * 24);
    out.push_str("# knitd mesh, millimetres\n");
    // Writing into a String cannot fail.
    for p in &mesh.positions {
        let _ = writeln!(out, "v {:?} {:?} {:?}", p.x, p.y, p.z);
    }
    let mut group = u32::MAX;
    for (f, t) in mesh.triangles.iter().enumerate() {
        if let Some(&g) = mesh.face_groups.get(f) {
            if g != group {
                group = g;
                let name = mesh.group_names.get(g as usize).map_or("default", |s| s);
                let _ = writeln!(out, "g {name}");
            }
        }
        let _ = writeln!(out, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::{Shape, Sleeve};

    #[test]
    fn round_trip_is_exact() {
        let mut mesh = Shape::Sleeve(Sleeve::default()).build().expect("valid");
        mesh.group_names = vec!["front".into(), "back".into()];
        mesh.face_groups = (0..mesh.triangle_count())
            .map(|f| u32::from(f >= mesh.triangle_count() / 2))
            .collect();
        let text = format_obj(&mesh);
        assert_eq!(parse_obj(&text, "mem").expect("parses"), mesh);
    }

    #[test]
    fn reads_common_forms() {
        let text = "# c\nmtllib x.mtl\no body\nv 0 0 0\nv 1 0 0 1.0\nv 0 1 0 0.5 0.5 0.5\nvt 0 0\nvn 0 0 1\n\
                    s off\nf 1/1/1 2/1/1 3/1/1\nv 1 1 0\ng sleeve\nf -3//1 4 -2\n";
        let mesh = parse_obj(text, "mem").expect("parses");
        assert_eq!(mesh.triangles, vec![[0, 1, 2], [1, 3, 2]]);
        assert_eq!(mesh.group_names, vec!["body", "sleeve"]);
        assert_eq!(mesh.face_groups, vec![0, 1]);
        let plain = parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "mem").expect("parses");
        assert!(plain.face_groups.is_empty());
    }

    #[test]
    fn every_malformed_input_names_the_line() {
        let head = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
        type Expect = fn(&MeshError) -> bool;
        let cases: Vec<(String, Expect)> = vec![
            (format!("{head}v 1 2\nf 1 2 3\n"), |e| {
                matches!(e, MeshError::ObjSyntax { line: 4, .. })
            }),
            (format!("{head}v 1 x 2\nf 1 2 3\n"), |e| {
                matches!(e, MeshError::ObjSyntax { line: 4, .. })
            }),
            (format!("{head}v 1 nan 2\nf 1 2 3\n"), |e| {
                matches!(e, MeshError::NonFiniteCoordinate { line: 4, .. })
            }),
            (format!("{head}v inf 0 2\nf 1 2 3\n"), |e| {
                matches!(e, MeshError::NonFiniteCoordinate { line: 4, .. })
            }),
            (format!("{head}v 1 1 0\nf 1 2 4 3\n"), |e| {
                matches!(
                    e,
                    MeshError::NonTriangleFace {
                        line: 5,
                        corners: 4,
                        ..
                    }
                )
            }),
            (format!("{head}f 1 2\n"), |e| {
                matches!(e, MeshError::ObjSyntax { line: 4, .. })
            }),
            (format!("{head}f 1 2 4\n"), |e| {
                matches!(
                    e,
                    MeshError::BadVertexIndex {
                        line: 4,
                        index: 4,
                        ..
                    }
                )
            }),
            (format!("{head}f 0 1 2\n"), |e| {
                matches!(
                    e,
                    MeshError::BadVertexIndex {
                        line: 4,
                        index: 0,
                        ..
                    }
                )
            }),
            (format!("{head}f -4 1 2\n"), |e| {
                matches!(
                    e,
                    MeshError::BadVertexIndex {
                        line: 4,
                        index: -4,
                        ..
                    }
                )
            }),
            (format!("{head}f a 1 2\n"), |e| {
                matches!(e, MeshError::ObjSyntax { line: 4, .. })
            }),
            (format!("{head}curv 0 1\nf 1 2 3\n"), |e| {
                matches!(e, MeshError::ObjSyntax { line: 4, .. })
            }),
            (head.to_string(), |e| matches!(e, MeshError::Empty { .. })),
        ];
        for (text, expected) in cases {
            let err = parse_obj(&text, "garment.obj").expect_err(&text);
            assert!(expected(&err), "{text:?} gave {err:?}");
            assert!(err.to_string().contains("garment.obj"), "{err}");
        }
    }
}
