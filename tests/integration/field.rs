//! Field area: `knitd shape`, OBJ/PLY files, topology of the shapes, the field on read meshes,
//! and the geodesic field against the outside exact reference (PyPI `gdist`).

use std::path::Path;

use knitd::field::{
    compute_distance, prepare_field, straight_line_check, FieldSource, ResolvedSource,
};
use knitd::mesh::shapes::{Hemisphere, Sleeve, TriplePeak};
use knitd::mesh::{check_topology, format_ply_with_distance, parse_obj, TriMesh};
use knitd::progress::NoProgress;
use nalgebra::Vector3;

knitd_test!(shape_command_exports_disks, |dir| {
    for (name, extra) in [
        ("hemisphere", vec!["--radius-mm", "60"]),
        ("triple-peak", vec!["--size-mm", "120", "--height-mm", "40"]),
        (
            "sleeve",
            vec!["--length-mm", "150", "--radius-end-mm", "30"],
        ),
        ("sheet", vec!["--width-mm", "80", "--height-mm", "50"]),
    ] {
        let out = dir.join(format!("{name}.obj"));
        let status = crate::util::knitd()
            .args(["shape", name, "--edge-mm", "5", "-o"])
            .arg(&out)
            .args(&extra)
            .output()
            .expect("run knitd shape");
        assert!(status.status.success(), "{name}: {status:?}");
        let mesh = read_obj(&out);
        let report = check_topology(&mesh).expect("clean mesh");
        assert!(report.is_disk(), "{name}: {report:?}");
        assert_eq!(report.boundary_loops, 1, "{name}");
    }
});

knitd_test!(shape_command_rejects_bad_options, |dir| {
    let out = dir.join("x.obj");
    for args in [
        vec!["shape", "sheet", "--radius-mm", "5", "-o"],
        vec!["shape", "hemisphere", "--radius-mm", "-5", "-o"],
        vec!["shape", "sleeve", "--edge-mm", "nan", "-o"],
    ] {
        let result = crate::util::knitd()
            .args(&args)
            .arg(&out)
            .output()
            .expect("run knitd shape");
        assert!(!result.status.success(), "{args:?} succeeded");
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert!(stderr.contains("mm"), "{args:?}: {stderr}");
        assert!(!out.exists(), "{args:?} wrote a file");
    }
});

knitd_test!(field_of_a_read_mesh_is_written_as_ply, |dir| {
    let obj = dir.join("peak.obj");
    let status = crate::util::knitd()
        .args(["shape", "triple-peak", "--edge-mm", "4", "-o"])
        .arg(&obj)
        .status()
        .expect("run knitd shape");
    assert!(status.success());
    let mesh = read_obj(&obj);
    let source = FieldSource::Point(Vector3::new(-100.0, 0.0, 0.0));
    let prepared = prepare_field(&mesh, &source, 3.0, &NoProgress).expect("prepared");
    assert!(!prepared.cuts.is_empty(), "the peaks need cuts");
    let ply = dir.join("field.ply");
    std::fs::write(
        &ply,
        format_ply_with_distance(&prepared.mesh, &prepared.distance),
    )
    .expect("writes");
    let bytes = std::fs::read(&ply).expect("reads ply");
    let header = String::from_utf8_lossy(&bytes[..400.min(bytes.len())]).to_string();
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"));
    assert!(header.contains(&format!(
        "element vertex {}\n",
        prepared.mesh.vertex_count()
    )));
    assert!(header.contains("property float distance\n"));
});

/// An OBJ file this test wrote, parsed.
fn read_obj(path: &std::path::Path) -> knitd::mesh::TriMesh {
    let text = std::fs::read_to_string(path).expect("read the OBJ back");
    parse_obj(&text, &path.display().to_string()).expect("parses")
}

// ---------------------------------------------------------------------------------------------
// The geodesic field against the outside reference: PyPI `gdist` (Kirsanov's exact MMP), run by
// tests/reference/gdist_field.py on the same mesh and source, written into the test's folder.

/// The exact distances by the outside reference; fails the test with the install hint when
/// python3 or gdist is missing (no silent skip).
fn gdist_reference(dir: &Path, name: &str, mesh: &TriMesh, source: &FieldSource) -> Vec<f64> {
    match knitd::bench::gdist::exact_distances(dir, name, mesh, source) {
        Ok(reference) => reference.distance,
        Err(e) => panic!("{name}: {e:?}"),
    }
}

/// The source's points and segments in space, from the field's own resolution.
fn source_pieces(mesh: &TriMesh, s: &ResolvedSource) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let p = |v: u32| mesh.positions[v as usize];
    let mut out: Vec<_> = s.vertices.iter().map(|&v| (p(v), p(v))).collect();
    out.extend(s.edges.iter().map(|&[a, b]| (p(a), p(b))));
    out.extend(s.edge_points.iter().map(|&([a, b], t)| {
        let q = p(a) + (p(b) - p(a)) * t;
        (q, q)
    }));
    for &(f, [b0, b1]) in &s.face_segments {
        let tri = mesh.triangles[f as usize];
        let at = |b: [f64; 3]| p(tri[0]) * b[0] + p(tri[1]) * b[1] + p(tri[2]) * b[2];
        out.push((at(b0), at(b1)));
    }
    out
}

/// Computes the field, compares it with gdist and with the straight-line lower bound, prints
/// the figures and asserts the limits: mean ≤ 0.5 %, max ≤ 1.5 % of the largest
/// distance, no vertex below its straight-line distance to the source.
fn assert_exact(dir: &Path, name: &str, mesh: &TriMesh, source: FieldSource) {
    let field = compute_distance(mesh, &source).expect("field");
    let reference = gdist_reference(dir, name, mesh, &source);
    let scale = reference.iter().fold(0.0f64, |m, d| m.max(*d));
    assert!(scale > 0.0, "{name}: the reference is all zero");
    let errors: Vec<f64> = field
        .distance
        .iter()
        .zip(&reference)
        .map(|(f, r)| (f.abs() - r).abs() / scale)
        .collect();
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let (worst, max) =
        errors.iter().enumerate().fold(
            (0, 0.0f64),
            |(wi, wm), (i, &e)| if e > wm { (i, e) } else { (wi, wm) },
        );
    let pieces = source_pieces(mesh, &field.source);
    let mut below = 0usize;
    let mut most_below = 0.0f64;
    for (p, f) in mesh.positions.iter().zip(&field.distance) {
        let straight = pieces.iter().fold(f64::INFINITY, |m, (a, b)| {
            let ab = b - a;
            let t = if ab.norm_squared() > 0.0 {
                ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
            } else {
                0.0
            };
            m.min((p - (a + ab * t)).norm())
        });
        if f.abs() < straight - 1e-9 * straight.max(1.0) {
            below += 1;
            most_below = most_below.max(straight - f.abs());
        }
    }
    eprintln!(
        "{name}: {} triangles, field ({} windows, {} merged, {} repaired): mean \
         {:.4} %, max {:.4} % of {scale:.1} mm (worst vertex {worst}: {:.3} vs gdist {:.3} mm), \
         {below} vertices below the straight line",
        mesh.triangle_count(),
        field.stats.windows,
        field.stats.merges,
        field.stats.repaired,
        mean * 100.0,
        max * 100.0,
        field.distance[worst].abs(),
        reference[worst],
    );
    assert!(mean <= 0.005, "{name}: mean error {:.4} %", mean * 100.0);
    assert!(max <= 0.015, "{name}: max error {:.4} %", max * 100.0);
    assert_eq!(
        below, 0,
        "{name}: {below} vertices below their straight-line distance (by up to {most_below:.3} mm)"
    );
    assert!(!field.stats.limit_reached, "{name}: window limit reached");
    // The field's own check agrees.
    let own = straight_line_check(mesh, &field.source, &field.distance);
    assert_eq!(own.vertices_below, 0, "{name}: {own:?}");
}

/// A height field z = h(x, y) over `[0, w] × [0, d]` on a grid of about `edge` mm, with
/// alternating diagonals, counter-clockwise seen from +z.
fn height_field(w: f64, d: f64, edge: f64, h: impl Fn(f64, f64) -> f64) -> TriMesh {
    let (nx, ny) = ((w / edge).round() as usize, (d / edge).round() as usize);
    let mut positions = Vec::new();
    for j in 0..=ny {
        for i in 0..=nx {
            let (x, y) = (w * i as f64 / nx as f64, d * j as f64 / ny as f64);
            positions.push(Vector3::new(x, y, h(x, y)));
        }
    }
    let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    let mut triangles = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let (a, b, c, e) = (id(i, j), id(i + 1, j), id(i, j + 1), id(i + 1, j + 1));
            if (i + j) % 2 == 0 {
                triangles.push([a, b, e]);
                triangles.push([a, e, c]);
            } else {
                triangles.push([a, b, c]);
                triangles.push([b, e, c]);
            }
        }
    }
    TriMesh::new(positions, triangles)
}

/// A triangular lattice of isosceles slivers (base `base` mm along x, rows `row` mm apart, odd
/// rows shifted by half a base: apex angle 2·atan(base / 2row), base angles atan(2row / base))
/// on the height field h, counter-clockwise seen from +z.
fn sliver_lattice(
    columns: usize,
    rows: usize,
    base: f64,
    row: f64,
    h: impl Fn(f64, f64) -> f64,
) -> TriMesh {
    let mut positions = Vec::new();
    for j in 0..=rows {
        for i in 0..=columns {
            let x = base * (i as f64 + 0.5 * (j % 2) as f64);
            let y = row * j as f64;
            positions.push(Vector3::new(x, y, h(x, y)));
        }
    }
    let id = |i: usize, j: usize| (j * (columns + 1) + i) as u32;
    let mut triangles = Vec::new();
    for j in 0..rows {
        for i in 0..columns {
            let pair = if j % 2 == 0 {
                [
                    [id(i, j), id(i + 1, j), id(i, j + 1)],
                    [id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)],
                ]
            } else {
                [
                    [id(i, j), id(i + 1, j + 1), id(i, j + 1)],
                    [id(i, j), id(i + 1, j), id(i + 1, j + 1)],
                ]
            };
            for t in pair {
                let [a, b, c] = t.map(|v| positions[v as usize]);
                let ccw = (b - a).x * (c - a).y - (b - a).y * (c - a).x > 0.0;
                triangles.push(if ccw { t } else { [t[0], t[2], t[1]] });
            }
        }
    }
    TriMesh::new(positions, triangles)
}

knitd_test!(geodesic_field_matches_gdist_on_the_triple_peak, |dir| {
    let mesh = TriplePeak::default().build().expect("valid");
    // The case: from the corner point (at (100, −44, 0) the old field gave 191.1 mm,
    // exact and straight line 207.7 mm).
    let corner = FieldSource::Point(Vector3::new(-100.0, -100.0, 0.0));
    assert_exact(dir, "triple-peak-corner", &mesh, corner.clone());
    let field = compute_distance(&mesh, &corner).expect("field");
    let probe = mesh
        .positions
        .iter()
        .position(|p| (p - Vector3::new(100.0, -44.0, 0.0)).norm() < 2.5)
        .expect("a vertex near (100, −44, 0)");
    let straight = (mesh.positions[probe] - Vector3::new(-100.0, -100.0, 0.0)).norm();
    assert!(
        field.distance[probe] >= straight - 1e-9,
        "{} < {straight}",
        field.distance[probe]
    );
    assert_exact(
        dir,
        "triple-peak-plane",
        &mesh,
        FieldSource::Plane {
            point: Vector3::new(-20.0, 0.0, 0.0),
            normal: Vector3::new(1.0, 0.2, 0.0),
        },
    );
    assert_exact(dir, "triple-peak-boundary", &mesh, FieldSource::Boundary);
    // Finer, as the issue measured the error growing with refinement.
    let fine = TriplePeak {
        edge_mm: 2.0,
        ..TriplePeak::default()
    }
    .build()
    .expect("valid");
    assert_exact(dir, "triple-peak-corner-2mm", &fine, corner);
});

knitd_test!(geodesic_field_matches_gdist_on_a_saddle, |dir| {
    let mesh = height_field(200.0, 200.0, 3.0, |x, y| {
        ((x - 100.0).powi(2) - (y - 100.0).powi(2)) / 150.0
    });
    assert_exact(
        dir,
        "saddle-point",
        &mesh,
        FieldSource::Point(Vector3::new(0.0, 37.0, 0.0)),
    );
    // An interior chain of vertices: the grid row through the saddle point.
    let n = (200.0f64 / 3.0).round() as u32 + 1;
    let row: Vec<u32> = (5..n - 5).map(|i| (n / 2) * n + i).collect();
    assert_exact(dir, "saddle-chain", &mesh, FieldSource::Vertices(row));
});

knitd_test!(
    geodesic_field_matches_gdist_on_a_bumpy_height_field,
    |dir| {
        let bumps = [
            (40.0, 50.0, 18.0, 14.0),
            (110.0, 40.0, -12.0, 18.0),
            (160.0, 110.0, 22.0, 12.0),
            (70.0, 120.0, 15.0, 20.0),
            (130.0, 80.0, -16.0, 10.0),
            (20.0, 130.0, 10.0, 9.0),
        ];
        let mesh = height_field(180.0, 150.0, 3.0, |x, y| {
            bumps
                .iter()
                .map(|&(cx, cy, h, r)| h * (-((x - cx).powi(2) + (y - cy).powi(2)) / (r * r)).exp())
                .sum()
        });
        // A boundary point inside an edge (the reference splits the edge there).
        assert_exact(
            dir,
            "bumpy-edge-point",
            &mesh,
            FieldSource::Point(Vector3::new(67.3, -5.0, 0.0)),
        );
        assert_exact(dir, "bumpy-boundary", &mesh, FieldSource::Boundary);
    }
);

knitd_test!(geodesic_field_matches_gdist_on_the_wavy_sheet, |dir| {
    // The gentle case: max error 2.2 % and 285 vertices below the straight line before.
    let mesh = height_field(200.0, 150.0, 2.5, |x, y| {
        6.0 * (x / 15.0).sin() * (y / 20.0).cos()
    });
    assert_exact(
        dir,
        "wavy-corner",
        &mesh,
        FieldSource::Point(Vector3::zeros()),
    );
});

knitd_test!(geodesic_field_matches_gdist_on_the_hemisphere, |dir| {
    let mesh = Hemisphere::default().build().expect("valid");
    assert_exact(
        dir,
        "hemisphere-point",
        &mesh,
        FieldSource::Point(Vector3::new(100.0, 0.0, 0.0)),
    );
    assert_exact(dir, "hemisphere-boundary", &mesh, FieldSource::Boundary);
});

knitd_test!(geodesic_field_matches_gdist_on_a_cut_cylinder, |dir| {
    let mesh = Sleeve {
        length_mm: 160.0,
        radius_start_mm: 45.0,
        radius_end_mm: 45.0,
        edge_mm: 4.0,
    }
    .build()
    .expect("valid");
    // A ring round the middle (signed field) and a point on the bottom rim.
    assert_exact(
        dir,
        "cylinder-plane",
        &mesh,
        FieldSource::Plane {
            point: Vector3::new(0.0, 0.0, 81.0),
            normal: Vector3::new(0.1, 0.0, 1.0),
        },
    );
    assert_exact(
        dir,
        "cylinder-point",
        &mesh,
        FieldSource::Point(Vector3::new(-45.0, 3.0, 0.0)),
    );
});

knitd_test!(geodesic_field_matches_gdist_on_sliver_triangles, |dir| {
    // Base angles atan(2·0.5 / 5.7) ≈ 10°, apex angles ≈ 160°, on a wavy surface.
    let mesh = sliver_lattice(22, 140, 5.7, 0.5, |x, y| {
        5.0 * (x / 17.0).sin() * (y / 13.0).cos()
    });
    let min_angle = (0..mesh.triangle_count())
        .flat_map(|t| {
            let c = mesh.corners(t);
            (0..3).map(move |k| {
                let (u, v) = (c[(k + 1) % 3] - c[k], c[(k + 2) % 3] - c[k]);
                u.angle(&v).to_degrees()
            })
        })
        .fold(180.0f64, f64::min);
    assert!((8.0..=11.0).contains(&min_angle), "min angle {min_angle}°");
    assert_exact(
        dir,
        "slivers-corner",
        &mesh,
        FieldSource::Point(Vector3::new(0.0, 0.0, 0.0)),
    );
    assert_exact(
        dir,
        "slivers-plane",
        &mesh,
        FieldSource::Plane {
            point: Vector3::new(60.0, 0.0, 0.0),
            normal: Vector3::new(1.0, 0.4, 0.0),
        },
    );
});
