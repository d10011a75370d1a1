//! Integration tests: pipeline (field → wale curves → stitch mesh → knitting map) on the
//! procedural garments.

use knitd::courses::{knitting_map, CourseParams, CourseReport};
use knitd::field::{prepare_field, FieldSource};
use knitd::knitmap::{KnittingMap, StitchKind, StitchMesh};
use knitd::mesh::shapes::{Hemisphere, Shape, Sheet, Sleeve, TriplePeak};
use knitd::mesh::TriMesh;
use knitd::progress::NoProgress;
use knitd::render::{knitting_map_png, RenderOptions};
use knitd::stitch::{build_stitch_mesh, wale_curves, StitchMeshBuild, StitchParams};
use nalgebra::Vector3;

struct Plan {
    name: String,
    mesh: TriMesh,
    build: StitchMeshBuild,
    map: KnittingMap,
    stitch_mesh: StitchMesh,
    report: CourseReport,
}

fn plan(shape: Shape, source: FieldSource, s_w: f64, s_h: f64, diffusion: bool) -> Plan {
    let input = shape.build().expect("shape builds");
    let shape_name = shape.name();
    let field = prepare_field(&input, &source, s_w, &NoProgress).expect("field");
    let curves = wale_curves(&field.mesh, &field.distance, s_w, s_h)
        .unwrap_or_else(|e| panic!("wale curves of {shape_name} at {s_w} × {s_h}: {e:?}"));
    let mut params = StitchParams::new(s_w, s_h);
    params.apex_diffusion = diffusion;
    let build = build_stitch_mesh(&curves, &params, &NoProgress).expect("stitch mesh");
    let (map, stitch_mesh, report) =
        knitting_map(&build, &CourseParams::default(), &NoProgress).expect("knitting map");
    Plan {
        name: format!("{shape_name} at {s_w} × {s_h} mm, diffusion {diffusion}"),
        mesh: field.mesh,
        build,
        map,
        stitch_mesh,
        report,
    }
}

/// Everything the issue asks of a knitting map, on one plan.
fn check_knittable(p: &Plan) {
    let map = &p.map;
    // Courses are contiguous runs with one stitch per wale, every stitch in exactly one course
    // listed once, directions alternating along regions, end adjacent to next start, apexes
    // paired at course ends.
    map.check_invariants(Some(&p.stitch_mesh))
        .unwrap_or_else(|e| panic!("{}: invariant: {e}", p.name));
    assert_eq!(map.stitches.len(), p.stitch_mesh.faces.len());
    // Every face is a quad or a triangle; triangles are exactly the apexes.
    for (s, f) in map.stitches.iter().zip(&p.stitch_mesh.faces) {
        assert_eq!(&s.vertices, f);
        match s.kind {
            StitchKind::Apex => assert_eq!(f.len(), 3),
            _ => assert_eq!(f.len(), 4),
        }
    }
    // The stitch mesh is an oriented manifold: no directed edge is used twice (an overlap of
    // strips or a flipped face would repeat one).
    let mut directed = std::collections::HashSet::new();
    for (i, f) in p.stitch_mesh.faces.iter().enumerate() {
        for k in 0..f.len() {
            let e = (f[k], f[(k + 1) % f.len()]);
            assert!(directed.insert(e), "face {i} repeats directed edge {e:?}");
        }
    }
    let tris = p.stitch_mesh.faces.iter().filter(|f| f.len() == 3).count();
    assert_eq!(tris % 2, 0, "triangles come in pairs");
    // Bridges respect λ, or the strip reports its enlargement.
    let lambda0 = p.build.params.lambda_mm();
    for (s, i, j) in p.build.bridges() {
        let strip = &p.build.strips[s as usize];
        let len = (p.build.position(strip.lower, i) - p.build.position(strip.upper, j)).norm();
        assert!(
            len < strip.lambda_mm,
            "bridge {len} ≥ λ {}",
            strip.lambda_mm
        );
        if len >= lambda0 {
            assert!(p
                .build
                .report
                .lambda_enlargements
                .iter()
                .any(|e| e.lower_curve == strip.lower && e.upper_curve == strip.upper));
        }
    }
    // Stitch count within 10 % of area / (s_w·s_h) (supports excluded: they are off-surface).
    let params = &p.build.params;
    let expected = p.mesh.area() / (params.stitch_width_mm * params.stitch_height_mm);
    let got = (map.stitches.len() - p.report.supports) as f64;
    assert!(
        (got - expected).abs() <= 0.1 * expected,
        "{}: {got} stitches, expected {expected:.0} ± 10 %\n{:?}\n{:?}",
        p.name,
        p.report,
        p.build.report
    );
}

#[test]
fn flat_sheet() {
    let p = plan(
        Shape::Sheet(Sheet {
            width_mm: 120.0,
            height_mm: 80.0,
            edge_mm: 4.0,
        }),
        FieldSource::Point(Vector3::new(0.0, 40.0, 0.0)),
        3.0,
        2.0,
        true,
    );
    check_knittable(&p);
}

#[test]
fn hemisphere_point_source() {
    let p = plan(
        Shape::Hemisphere(Hemisphere {
            radius_mm: 60.0,
            edge_mm: 3.0,
        }),
        FieldSource::Point(Vector3::new(60.0, 0.0, 0.0)),
        3.0,
        2.0,
        true,
    );
    check_knittable(&p);
    assert!(p.report.apexes > 0);
}

#[test]
fn hemisphere_boundary_source_is_cut_and_knittable() {
    let p = plan(
        Shape::Hemisphere(Hemisphere {
            radius_mm: 60.0,
            edge_mm: 3.0,
        }),
        FieldSource::Boundary,
        3.0,
        2.0,
        true,
    );
    check_knittable(&p);
}

#[test]
fn triple_peak_point_source() {
    let p = plan(
        Shape::TriplePeak(TriplePeak {
            size_mm: 160.0,
            height_mm: 50.0,
            edge_mm: 4.0,
        }),
        FieldSource::Point(Vector3::new(-80.0, -80.0, 0.0)),
        3.0,
        2.0,
        true,
    );
    check_knittable(&p);
    assert!(p.report.boundary_apex_pairs_to_quads > 0, "{:?}", p.report);
}

#[test]
fn triple_peak_plane_source_exercises_the_appendix_a_operators() {
    // With the exact field the corner point needs no support stitches any more (the old field's
    // errors made it); a plane through the peaks does.
    let p = plan(
        Shape::TriplePeak(TriplePeak {
            size_mm: 160.0,
            height_mm: 50.0,
            edge_mm: 4.0,
        }),
        FieldSource::Plane {
            point: Vector3::zeros(),
            normal: Vector3::new(1.0, 0.3, 0.0),
        },
        3.0,
        2.0,
        true,
    );
    check_knittable(&p);
    // The checks above cover the operators' output.
    assert!(p.report.supports > 0, "{:?}", p.report);
    assert!(p.report.boundary_apex_pairs_to_quads > 0, "{:?}", p.report);
}

#[test]
fn cut_cylinder_sleeve() {
    let p = plan(
        Shape::Sleeve(Sleeve {
            length_mm: 150.0,
            radius_start_mm: 40.0,
            radius_end_mm: 30.0,
            edge_mm: 4.0,
        }),
        FieldSource::Plane {
            point: Vector3::zeros(),
            normal: Vector3::new(0.0, 0.0, 1.0),
        },
        3.0,
        2.0,
        true,
    );
    check_knittable(&p);
}

#[test]
fn apex_diffusion_spreads_apexes_on_the_hemisphere() {
    let shape = || {
        Shape::Hemisphere(Hemisphere {
            radius_mm: 60.0,
            edge_mm: 3.0,
        })
    };
    let source = || FieldSource::Point(Vector3::new(60.0, 0.0, 0.0));
    let on = plan(shape(), source(), 3.0, 2.0, true);
    let off = plan(shape(), source(), 3.0, 2.0, false);
    let (a, b) = (on.build.report.apex_spacing, off.build.report.apex_spacing);
    assert!(a.mean_mm > b.mean_mm, "diffusion on: {a:?}; off: {b:?}");
}

#[test]
fn same_design_gives_byte_identical_outputs() {
    let run = || {
        let p = plan(
            Shape::Hemisphere(Hemisphere {
                radius_mm: 40.0,
                edge_mm: 3.0,
            }),
            FieldSource::Boundary,
            3.0,
            2.0,
            true,
        );
        (
            p.map.to_json_bytes().expect("json"),
            p.stitch_mesh.to_obj_bytes(),
            knitting_map_png(&p.map, &RenderOptions::default()).expect("png"),
        )
    };
    assert_eq!(run(), run());
}

knitd_test!(bench_pipeline_runs_and_prints_figures, |_dir| {
    let out = crate::util::knitd()
        .args([
            "bench",
            "pipeline",
            "--triangles",
            "3000",
            "--radius-mm",
            "40",
            "--stitch-width-mm",
            "3",
            "--stitch-height-mm",
            "2",
        ])
        .output()
        .expect("run knitd");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("stitches/s"), "{text}");
    assert!(text.contains("stitch mesh"), "{text}");
});

#[test]
fn flat_sheet_signed_field_from_a_symmetry_plane() {
    let p = plan(
        Shape::Sheet(Sheet {
            width_mm: 120.0,
            height_mm: 80.0,
            edge_mm: 4.0,
        }),
        FieldSource::Plane {
            point: Vector3::new(60.0, 0.0, 0.0),
            normal: Vector3::new(1.0, 0.0, 0.0),
        },
        3.0,
        2.0,
        true,
    );
    check_knittable(&p);
    // Negative levels on one side, positive on the other: wales straddle the source line.
    assert!(p.build.base_level < 0);
    // Curves at F = −60 … 60, both boundary edges included.
    assert_eq!(p.map.wales, 40);
}

#[test]
fn sleeve_from_a_cuff_point_and_fine_triple_peak() {
    let sleeve = plan(
        Shape::Sleeve(Sleeve {
            length_mm: 120.0,
            radius_start_mm: 35.0,
            radius_end_mm: 25.0,
            edge_mm: 4.0,
        }),
        FieldSource::Point(Vector3::new(35.0, 0.0, 0.0)),
        2.5,
        2.0,
        true,
    );
    check_knittable(&sleeve);
    let peaks = plan(
        Shape::TriplePeak(TriplePeak {
            size_mm: 160.0,
            height_mm: 50.0,
            edge_mm: 3.0,
        }),
        FieldSource::Boundary,
        2.0,
        1.5,
        true,
    );
    check_knittable(&peaks);
}

/// A sweep of stitch sizes over the curved shapes: every plan must stay knittable.
#[test]
fn stitch_size_sweep_stays_knittable() {
    let shapes = [
        (
            Shape::Hemisphere(Hemisphere {
                radius_mm: 45.0,
                edge_mm: 3.0,
            }),
            FieldSource::Boundary,
        ),
        (
            Shape::TriplePeak(TriplePeak {
                size_mm: 120.0,
                height_mm: 40.0,
                edge_mm: 4.0,
            }),
            FieldSource::Point(Vector3::new(60.0, 10.0, 0.0)),
        ),
        (
            Shape::Sleeve(Sleeve {
                length_mm: 100.0,
                radius_start_mm: 30.0,
                radius_end_mm: 15.0,
                edge_mm: 4.0,
            }),
            FieldSource::Boundary,
        ),
    ];
    for (shape, source) in &shapes {
        for (s_w, s_h) in [(2.0, 2.0), (3.5, 1.5), (1.7, 2.9)] {
            for diffusion in [false, true] {
                let p = plan(shape.clone(), source.clone(), s_w, s_h, diffusion);
                check_knittable(&p);
            }
        }
    }
}
