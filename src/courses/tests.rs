use super::*;
use crate::knitmap::StitchKind;
use crate::progress::NoProgress;
use crate::stitch::{stitch_mesh, testmesh, StitchParams};

fn plan(
    mesh: &crate::mesh::TriMesh,
    f: &[f64],
    s_w: f64,
    s_h: f64,
    diffusion: bool,
) -> (KnittingMap, StitchMesh, CourseReport, StitchMeshBuild) {
    let mut params = StitchParams::new(s_w, s_h);
    params.apex_diffusion = diffusion;
    let build = stitch_mesh(mesh, f, &params, &NoProgress).unwrap();
    let (map, sm, report) = knitting_map(&build, &CourseParams::default(), &NoProgress).unwrap();
    map.check_invariants(Some(&sm)).unwrap();
    (map, sm, report, build)
}

#[test]
fn flat_sheet_is_a_plain_rectangle_knitted_in_one_yarn() {
    let mesh = testmesh::sheet(60.0, 40.0, 30, 20);
    let f: Vec<f64> = mesh.positions.iter().map(|p| p.x).collect();
    let (map, sm, report, _) = plan(&mesh, &f, 3.0, 2.0, true);
    // 21 curves at x = 0..60 → 20 wales; 20 segments each → 20 courses.
    assert_eq!(map.wales, 20);
    assert_eq!(map.courses, 20);
    assert_eq!(report.apexes, 0);
    assert_eq!(report.yarn_regions, 1);
    assert_eq!(map.stitches.len(), 20 * 20);
    assert_eq!(sm.faces.len(), map.stitches.len());
    for (k, run) in map.course_order.iter().enumerate() {
        assert_eq!(run.course, k as u32);
        assert_eq!((run.first_wale, run.last_wale), (0, 19));
        let want = if k % 2 == 0 {
            Direction::Right
        } else {
            Direction::Left
        };
        assert_eq!(run.direction, want);
    }
}

#[test]
fn trapezoid_gets_short_rows_and_supports_and_stays_knittable() {
    // A sheet whose height shrinks from 60 mm to 30 mm along x: wale curves shorten.
    let mut mesh = testmesh::sheet(60.0, 60.0, 40, 40);
    for p in &mut mesh.positions {
        p.y *= 1.0 - 0.5 * p.x / 60.0;
    }
    let f: Vec<f64> = mesh.positions.iter().map(|p| p.x).collect();
    let (map, _, report, build) = plan(&mesh, &f, 3.0, 2.0, true);
    assert!(report.apexes > 0, "{report:?}");
    let area = mesh.area();
    let expected = area / 6.0;
    let got = map.stitches.len() as f64;
    assert!(
        (got - expected).abs() / expected < 0.1,
        "{got} vs {expected}"
    );
    // Bridges respect λ of their strip.
    for (s, i, j) in build.bridges() {
        let strip = &build.strips[s as usize];
        let len = (build.position(strip.lower, i) - build.position(strip.upper, j)).norm();
        assert!(len < strip.lambda_mm + 1e-9);
    }
}

#[test]
fn hemisphere_from_a_boundary_point_is_knittable() {
    let mesh = testmesh::hemisphere(50.0, 40, 96);
    let f = testmesh::sphere_distance(&mesh, nalgebra::Vector3::new(50.0, 0.0, 0.0), 50.0);
    let (map, _, report, _) = plan(&mesh, &f, 3.0, 2.0, true);
    let expected = mesh.area() / 6.0;
    let got = map.stitches.len() as f64;
    assert!(
        (got - expected).abs() / expected < 0.1,
        "{got} vs {expected}"
    );
    assert!(report.apexes > 0);
    assert!(map.stitches.iter().any(|s| s.kind == StitchKind::Quad));
}

#[test]
fn same_input_same_bytes() {
    let mesh = testmesh::hemisphere(30.0, 24, 64);
    let f = testmesh::sphere_distance(&mesh, nalgebra::Vector3::new(30.0, 0.0, 0.0), 30.0);
    let (m1, s1, _, _) = plan(&mesh, &f, 3.0, 2.0, true);
    let (m2, s2, _, _) = plan(&mesh, &f, 3.0, 2.0, true);
    assert_eq!(m1.to_json_bytes().unwrap(), m2.to_json_bytes().unwrap());
    assert_eq!(s1.to_obj_bytes(), s2.to_obj_bytes());
}

#[test]
fn apex_diffusion_spreads_apexes_on_the_hemisphere() {
    let mesh = testmesh::hemisphere(50.0, 40, 96);
    let f = testmesh::sphere_distance(&mesh, nalgebra::Vector3::new(50.0, 0.0, 0.0), 50.0);
    let (_, _, _, on) = plan(&mesh, &f, 3.0, 2.0, true);
    let (_, _, _, off) = plan(&mesh, &f, 3.0, 2.0, false);
    let (a, b) = (on.report.apex_spacing, off.report.apex_spacing);
    assert!(a.mean_mm > b.mean_mm, "on {a:?} off {b:?}");
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

        /// Wavy fields on a bumpy sheet: whatever the stitch size, the map stays knittable and
        /// every face of the build is in exactly one course.
        #[test]
        fn wavy_fields_give_knittable_maps(
            amp in 0.0f64..6.0,
            freq in 0.02f64..0.12,
            bump in 0.0f64..15.0,
            s_w in 1.5f64..4.0,
            s_h in 1.0f64..3.0,
            diffusion in any::<bool>(),
        ) {
            let mut mesh = testmesh::sheet(60.0, 50.0, 30, 25);
            for p in &mut mesh.positions {
                p.z = bump * (-((p.x - 30.0).powi(2) + (p.y - 25.0).powi(2)) / 200.0).exp();
            }
            let f: Vec<f64> = mesh
                .positions
                .iter()
                .map(|p| p.x + amp * (freq * p.y).sin())
                .collect();
            let mut params = StitchParams::new(s_w, s_h);
            params.apex_diffusion = diffusion;
            let build = stitch_mesh(&mesh, &f, &params, &NoProgress).unwrap();
            let (map, sm, report) =
                knitting_map(&build, &CourseParams::default(), &NoProgress).unwrap();
            prop_assert!(map.check_invariants(Some(&sm)).is_ok(), "{:?}", map.check_invariants(Some(&sm)));
            prop_assert_eq!(map.stitches.len(), build.faces.len() + report.supports);
            for (s, i, j) in build.bridges() {
                let strip = &build.strips[s as usize];
                let len = (build.position(strip.lower, i) - build.position(strip.upper, j)).norm();
                prop_assert!(len < strip.lambda_mm);
            }
        }
    }
}

#[test]
fn petgraph_dijkstra_and_layered_relaxation_agree() {
    let mesh = testmesh::hemisphere(50.0, 40, 96);
    let f = testmesh::sphere_distance(&mesh, nalgebra::Vector3::new(50.0, 0.0, 0.0), 50.0);
    let total = |solver| {
        let mut params = StitchParams::new(3.0, 2.0);
        params.apex_diffusion = false;
        params.solver = solver;
        let build = stitch_mesh(&mesh, &f, &params, &NoProgress).unwrap();
        let (map, sm, _) = knitting_map(&build, &CourseParams::default(), &NoProgress).unwrap();
        map.check_invariants(Some(&sm)).unwrap();
        // Total bridge length per strip is the path cost without diffusion (plus the source).
        build
            .bridges()
            .map(|(s, i, j)| {
                let st = &build.strips[s as usize];
                (build.position(st.lower, i) - build.position(st.upper, j)).norm()
            })
            .sum::<f64>()
    };
    let (layered, petgraph) = (
        total(crate::stitch::PathSolver::Layered),
        total(crate::stitch::PathSolver::Petgraph),
    );
    assert!(
        (layered - petgraph).abs() < 1e-6 * layered,
        "{layered} vs {petgraph}"
    );
}
