//! Integration tests: tiling, stitch-size compensation and floats through the real pipeline
//! (shapes → field → inverse geometry → stitch mesh → knitting map → tiling).

use std::collections::BTreeMap;

use knitd::design::material::MaterialSpec;
use knitd::field::FieldSource;
use knitd::material::{PatternLibrary, PatternOverride, StitchSize};
use knitd::mesh::shapes::{Hemisphere, Sheet, TriplePeak};
use knitd::mesh::TriMesh;
use knitd::pipeline::{plan_surface, SurfaceParams, SurfacePlan};
use knitd::progress::NoProgress;
use knitd::tiling::floats::{analyse, break_long_floats};

use crate::util::knitd;

fn library() -> PatternLibrary {
    PatternLibrary::bundled().expect("bundled library")
}

fn plan(
    mesh: &TriMesh,
    source: &FieldSource,
    levels: &[u8],
    lib: &PatternLibrary,
    params: &SurfaceParams,
) -> SurfacePlan {
    let plan = plan_surface(mesh, source, levels, lib, params, &NoProgress).expect("plan");
    plan.map
        .check_invariants(Some(&plan.stitch_mesh))
        .expect("knittable map");
    plan
}

/// The vertices on the sheet's left edge x = 0, bottom to top: a source chain giving F = x.
fn left_edge(mesh: &TriMesh) -> FieldSource {
    let mut chain: Vec<u32> = (0..mesh.vertex_count() as u32)
        .filter(|&v| mesh.positions[v as usize].x.abs() < 1e-9)
        .collect();
    chain.sort_by(|&a, &b| {
        mesh.positions[a as usize]
            .y
            .total_cmp(&mesh.positions[b as usize].y)
    });
    FieldSource::Vertices(chain)
}

fn median_course_width(plan: &SurfacePlan) -> f64 {
    let mut widths: Vec<u32> = plan.map.course_order.iter().map(|c| c.width()).collect();
    widths.sort_unstable();
    widths[widths.len() / 2] as f64
}

fn assert_mst_markedly_shorter(plan: &SurfacePlan, what: &str) {
    let t = &plan.report.tiling;
    eprintln!(
        "{what}: {} stitches, {} apexes, seam MST {} edges / {:.1} mm, BFS {} edges / {:.1} mm",
        plan.map.stitches.len(),
        plan.course_report.apexes,
        t.seam_mst.edges,
        t.seam_mst.mm,
        t.seam_bfs.edges,
        t.seam_bfs.mm
    );
    assert!(t.seam_bfs.edges > 0, "{what}: BFS found no seam at all");
    assert!(
        t.seam_mst.mm < 0.5 * t.seam_bfs.mm,
        "{what}: MST seam {:?} not markedly shorter than BFS {:?}",
        t.seam_mst,
        t.seam_bfs
    );
    // report.json carries both lengths.
    let json = serde_json::to_value(&plan.report).expect("report json");
    assert!(json["tiling"]["seam_mst"]["mm"].is_number());
    assert!(json["tiling"]["seam_bfs"]["edges"].is_number());
}

#[test]
fn hemisphere_mst_seams_are_markedly_shorter_than_bfs() {
    let mesh = Hemisphere {
        radius_mm: 60.0,
        edge_mm: 4.0,
    }
    .build()
    .expect("hemisphere");
    let levels = MaterialSpec::uniform(0).levels(&mesh).expect("levels");
    let params = SurfaceParams::new(3.0, 2.0, 11);
    let plan = plan(&mesh, &FieldSource::Boundary, &levels, &library(), &params);
    assert_mst_markedly_shorter(&plan, "hemisphere");
}

#[test]
fn triple_peak_mst_seams_are_markedly_shorter_than_bfs() {
    let mesh = TriplePeak {
        size_mm: 160.0,
        height_mm: 45.0,
        edge_mm: 4.0,
    }
    .build()
    .expect("triple peak");
    let levels = MaterialSpec::uniform(1).levels(&mesh).expect("levels");
    let params = SurfaceParams::new(3.0, 2.0, 11);
    let source = FieldSource::Point(nalgebra::Vector3::new(-80.0, -80.0, 0.0));
    let plan = plan(&mesh, &source, &levels, &library(), &params);
    assert_mst_markedly_shorter(&plan, "triple peak");
}

#[test]
fn stitches_twenty_percent_narrower_give_one_over_point_eight_more_along_the_course() {
    let mesh = Sheet {
        width_mm: 150.0,
        height_mm: 40.0,
        edge_mm: 2.5,
    }
    .build()
    .expect("sheet");
    let source = left_edge(&mesh);
    let levels = vec![0u8; mesh.triangle_count()];
    let standard = PatternLibrary::bundled()
        .expect("lib")
        .with_overrides(
            &BTreeMap::from([(
                "A-firm".to_string(),
                PatternOverride {
                    stitch_size: Some(StitchSize {
                        course: 1.0,
                        wale: 1.0,
                    }),
                    ..Default::default()
                },
            )]),
            "test",
        )
        .expect("override");
    let narrow = standard
        .with_overrides(
            &BTreeMap::from([(
                "A-firm".to_string(),
                PatternOverride {
                    stitch_size: Some(StitchSize {
                        course: 0.8,
                        wale: 1.0,
                    }),
                    ..Default::default()
                },
            )]),
            "test",
        )
        .expect("override");
    let params = SurfaceParams::new(1.5, 2.0, 11);
    let base = plan(&mesh, &source, &levels, &standard, &params);
    let comp = plan(&mesh, &source, &levels, &narrow, &params);
    let (before, after) = (median_course_width(&base), median_course_width(&comp));
    let ratio = after / before;
    eprintln!("stitches per course: {before} → {after} (ratio {ratio:.4})");
    assert!(
        (ratio - 1.0 / 0.8).abs() <= 0.02 / 0.8,
        "{before} → {after} stitches per course, ratio {ratio}"
    );
    // The wale direction is untouched: the same number of courses.
    let courses = |p: &SurfacePlan| p.map.course_order.len() as f64;
    assert!((courses(&comp) / courses(&base) - 1.0).abs() < 0.06);
    let per_level = &comp.report.compensation.per_level;
    assert!((per_level[0].achieved_course_scale - 1.25).abs() < 0.01);
}

#[test]
fn two_region_stitch_counts_match_area_over_pattern_stitch_size() {
    let mesh = Sheet {
        width_mm: 240.0,
        height_mm: 60.0,
        edge_mm: 2.5,
    }
    .build()
    .expect("sheet");
    let spec: MaterialSpec = toml::from_str(
        r#"
default_level = 0
[[region]]
level = 2
box = { min = [120.0, -1.0, -1.0], max = [241.0, 61.0, 1.0] }
"#,
    )
    .expect("material");
    let levels = spec.levels(&mesh).expect("levels");
    let lib = library();
    // Small stitches against the regions: the stitch mesh starts at the first wale curve
    // (F = s_w), so each region loses up to one wale at its outer edge.
    let (s_w, s_h) = (1.0, 1.0);
    let params = SurfaceParams::new(s_w, s_h, 11);
    let plan = plan(&mesh, &left_edge(&mesh), &levels, &lib, &params);
    for level in [0u8, 2] {
        let area: f64 = (0..mesh.triangle_count())
            .filter(|&t| levels[t] == level)
            .map(|t| mesh.triangle_area(t))
            .sum();
        let size = lib.for_level(level).expect("pattern").stitch_size;
        let expected = area / (size.course * s_w * size.wale * s_h);
        let got = plan.report.stitches_per_level[level as usize] as f64;
        eprintln!("level {level}: {got} stitches, expected {expected:.0}");
        assert!(
            (got / expected - 1.0).abs() < 0.03,
            "level {level}: {got} stitches, expected {expected:.0}"
        );
    }
    // Every stitch carries its level's pattern and a coordinate inside the tile; the JSON has
    // the new fields.
    for (s, &l) in plan.map.stitches.iter().zip(&plan.stitch_levels) {
        let p = lib.for_level(l).expect("pattern");
        assert_eq!(s.pattern.as_deref(), Some(p.name.as_str()));
        assert_eq!(s.level, l);
        assert!((s.pattern_coord[0] as usize) < p.rows());
        assert!((s.pattern_coord[1] as usize) < p.cols());
        assert_eq!(s.yarn, p.yarn_at(s.pattern_coord[0], s.pattern_coord[1]));
    }
    let json = serde_json::to_value(&plan.map).expect("map json");
    let first = &json["stitches"][0];
    assert!(first["pattern"].is_string());
    assert!(first["pattern_coord"].is_array());
    assert!(first["yarn"] == "firm" || first["yarn"] == "soft");
    assert_eq!(plan.report.tiling.regions.len(), 2);
}

#[test]
fn floats_on_a_real_map_are_reported_and_broken() {
    let mesh = Hemisphere {
        radius_mm: 40.0,
        edge_mm: 4.0,
    }
    .build()
    .expect("hemisphere");
    let levels = MaterialSpec::uniform(0).levels(&mesh).expect("levels");
    let params = SurfaceParams::new(3.0, 2.0, 11);
    let plan = plan(&mesh, &FieldSource::Boundary, &levels, &library(), &params);
    let report = &plan.report.floats;
    assert_eq!(report.per_course.len(), plan.map.course_order.len());
    // The firm pattern ties the soft yarn in every fourth stitch: inside a course the soft
    // yarn floats at most 3 stitches away from seams; seams can add a few.
    assert!(report.longest_in_course_soft >= 3);
    let mut map = plan.map.clone();
    let strict = 2;
    let before = analyse(&map, strict);
    assert!(!before.ok());
    let changed = break_long_floats(&mut map, strict);
    let after = analyse(&map, strict);
    assert!(changed > 0);
    assert!(
        after.longest_in_course_soft <= strict,
        "{}",
        after.longest_in_course_soft
    );
    assert!(after.over_limit.len() < before.over_limit.len());
}

#[test]
fn bench_tiling_runs_and_prints_figures() {
    let out = knitd()
        .args([
            "bench",
            "tiling",
            "--stitches",
            "6000",
            "--triangles",
            "600",
        ])
        .output()
        .expect("run knitd bench tiling");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for figure in ["compensation:", "tile (Mst):", "tile (Bfs):", "floats:"] {
        assert!(stdout.contains(figure), "missing {figure:?} in:\n{stdout}");
    }
}
