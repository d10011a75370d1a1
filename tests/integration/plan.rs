//! Integration tests: `knitd plan` on the bundled examples, end to end.

use std::fs;
use std::path::Path;

use crate::util::{knitd, repo_root};

const EXAMPLES: [&str; 4] = ["default", "triple-peak", "sleeve", "sheet"];

fn plan(example: &str, out: &Path) {
    plan_design(&repo_root().join("examples").join(example), out);
}

/// `knitd plan <design> --out <out>`, which must succeed.
fn plan_design(design: &Path, out: &Path) {
    let run = knitd()
        .args([
            "plan",
            design.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "knitd plan {} failed: {}",
        design.display(),
        String::from_utf8_lossy(&run.stderr)
    );
}

/// `report.json` without its `timings`, the one part allowed to differ between runs.
fn report_without_timings(dir: &Path) -> serde_json::Value {
    let text = fs::read_to_string(dir.join("report.json")).unwrap();
    let mut report: serde_json::Value = serde_json::from_str(&text).unwrap();
    report.as_object_mut().unwrap().remove("timings");
    report
}

knitd_test!(every_example_plans_into_a_complete_folder, |dir| {
    for example in EXAMPLES {
        let out = dir.join(example);
        plan(example, &out);
        for file in [
            "field.ply",
            "stitch_mesh.obj",
            "knitting_map.json",
            "knitting_map.png",
            "report.json",
        ] {
            let len = fs::metadata(out.join(file)).map(|m| m.len()).unwrap_or(0);
            assert!(len > 0, "{example}: {file} missing or empty");
        }
        let text = fs::read_to_string(out.join("knitting_map.json")).unwrap();
        let map: knitd::knitmap::KnittingMap = serde_json::from_str(&text).unwrap();
        assert_eq!(map.format, knitd::knitmap::KNITTING_MAP_FORMAT);
        map.check_invariants(None)
            .unwrap_or_else(|e| panic!("{example}: {e}"));
        // Every stitch is tiled with one of the two yarns of its pattern.
        assert!(
            map.stitches.iter().all(|s| s.pattern.is_some()),
            "{example}: untiled stitch"
        );
        let report = report_without_timings(&out);
        let ratio = report["stitch_count_ratio"].as_f64().unwrap();
        assert!(
            (0.9..=1.1).contains(&ratio),
            "{example}: stitch count ratio {ratio}"
        );
    }
});

knitd_test!(same_design_gives_byte_identical_files, |dir| {
    let (a, b) = (dir.join("a"), dir.join("b"));
    plan("default", &a);
    plan("default", &b);
    let mut names: Vec<_> = fs::read_dir(&a)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort();
    assert!(names.len() >= 9, "{names:?}");
    for name in names {
        if name == "report.json" {
            assert_eq!(report_without_timings(&a), report_without_timings(&b));
        } else {
            let (x, y) = (
                fs::read(a.join(&name)).unwrap(),
                fs::read(b.join(&name)).unwrap(),
            );
            assert!(x == y, "{name:?} differs between two runs");
        }
    }
});

knitd_test!(default_design_makes_every_machine_program, |dir| {
    plan("default", dir);
    let needles = fs::read_to_string(dir.join("needles.jsonl")).unwrap();
    let header: serde_json::Value = serde_json::from_str(needles.lines().next().unwrap()).unwrap();
    assert_eq!(header["format"], "knitd/needle-stream@1");
    assert_eq!(header["machine"], "kh868");
    let knitout = fs::read_to_string(dir.join("program.k")).unwrap();
    assert!(knitout.starts_with(";!knitout-2\n"));
    let dat = fs::read(dir.join("program.dat")).unwrap();
    assert_eq!(u16::from_le_bytes([dat[8], dat[9]]), 1000, "DAT magic");
    // The soft crown of the default design shows up as soft-yarn stitches.
    let report = report_without_timings(dir);
    assert!(report["tiling"]["soft_stitches"].as_u64().unwrap() > 0);
});

/// The black pixels of a PNG (only seams are drawn pure black).
fn black_pixels(png: &Path) -> usize {
    let img = image::open(png).unwrap().to_rgb8();
    img.pixels().filter(|p| p.0 == [0, 0, 0]).count()
}

knitd_test!(seams_are_drawn_only_when_asked, |dir| {
    let toml = fs::read_to_string(repo_root().join("examples/default/design.toml")).unwrap();
    let bundle = dir.join("bundle");
    fs::create_dir(&bundle).unwrap();
    fs::write(
        bundle.join("design.toml"),
        format!("{toml}\n[tiling]\nshow_seams = true\n"),
    )
    .unwrap();
    plan_design(&bundle, &dir.join("with"));
    plan("default", &dir.join("without"));
    let report = report_without_timings(&dir.join("with"));
    let edges = report["tiling"]["seam_edges"]
        .as_array()
        .map_or(0, |a| a.len());
    assert_eq!(
        edges as u64,
        report["tiling"]["seam_mst"]["edges"].as_u64().unwrap()
    );
    assert!(black_pixels(&dir.join("with/knitting_map.png")) > edges);
    assert_eq!(black_pixels(&dir.join("without/knitting_map.png")), 0);
});

/// A binary PLY as `format_ply_with_distance` writes it: positions, distances, faces.
struct Ply {
    positions: Vec<[f32; 3]>,
    distance: Vec<f32>,
    faces: Vec<[i32; 3]>,
}

fn read_ply(path: &Path) -> Ply {
    let bytes = fs::read(path).unwrap();
    let end = b"end_header\n";
    let body = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
    let header = String::from_utf8_lossy(&bytes[..body]).to_string();
    let count = |element: &str| -> usize {
        let line = header
            .lines()
            .find(|l| l.starts_with(&format!("element {element} ")))
            .unwrap();
        line.rsplit(' ').next().unwrap().parse().unwrap()
    };
    let (nv, nf) = (count("vertex"), count("face"));
    let f32_at = |o: usize| f32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
    let i32_at = |o: usize| i32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
    let mut ply = Ply {
        positions: Vec::new(),
        distance: Vec::new(),
        faces: Vec::new(),
    };
    for v in 0..nv {
        let o = body + 16 * v;
        ply.positions
            .push([f32_at(o), f32_at(o + 4), f32_at(o + 8)]);
        ply.distance.push(f32_at(o + 12));
    }
    let faces = body + 16 * nv;
    for f in 0..nf {
        let o = faces + 13 * f;
        assert_eq!(bytes[o], 3);
        ply.faces
            .push([i32_at(o + 1), i32_at(o + 5), i32_at(o + 9)]);
    }
    assert_eq!(faces + 13 * nf, bytes.len());
    ply
}

knitd_test!(
    field_ply_is_the_cut_garment_and_field_compensated_ply_the_inverse_geometry,
    |dir| {
        let bundle = repo_root().join("examples/default");
        plan("default", dir);
        let field = read_ply(&dir.join("field.ply"));
        let tilde = read_ply(&dir.join("field_compensated.ply"));

        // The same run in the library, for the meshes and fields the files must hold.
        let design = knitd::design::load(&bundle).unwrap();
        let config = knitd::pipeline::PlanConfig::bundled().unwrap();
        let planned =
            knitd::pipeline::plan(&design, &config, &knitd::progress::NoProgress).unwrap();
        let surface = &planned.surface;
        let as_f32 = |p: &nalgebra::Vector3<f64>| [p.x as f32, p.y as f32, p.z as f32];
        let m = &surface.field.mesh;
        assert_eq!(
            field.positions,
            m.positions.iter().map(as_f32).collect::<Vec<_>>()
        );
        let f: Vec<f32> = surface.field.distance.iter().map(|&d| d as f32).collect();
        assert_eq!(field.distance, f);
        let mt = &surface.mesh_tilde;
        assert_eq!(
            tilde.positions,
            mt.positions.iter().map(as_f32).collect::<Vec<_>>()
        );
        let ft: Vec<f32> = surface.distance_tilde.iter().map(|&d| d as f32).collect();
        assert_eq!(tilde.distance, ft);

        // field.ply is M: the garment's own points (copies along the cuts), with F from the source;
        // field_compensated.ply is M̃: the same faces in the same order, moved vertices, its own F̃.
        let faces: Vec<[i32; 3]> = m.triangles.iter().map(|t| t.map(|v| v as i32)).collect();
        assert_eq!(field.faces, faces);
        assert_eq!(tilde.faces, faces);
        for (v, &o) in surface.field.origin.iter().enumerate() {
            assert_eq!(
                field.positions[v],
                as_f32(&design.garment.positions[o as usize])
            );
        }
        let moved = field
            .positions
            .iter()
            .zip(&tilde.positions)
            .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>().sqrt())
            .fold(0.0f32, f32::max);
        assert!(
            moved > 0.5,
            "M̃ is M: the soft crown was not compensated ({moved} mm)"
        );
        assert_ne!(field.distance, tilde.distance);
        let report = report_without_timings(dir);
        assert_eq!(report["compensation"]["enabled"], true);
        assert!(report["compensation"]["iterations"].as_u64().unwrap() >= 1);
        assert!(report["compensation"]["residual_mm"]
            .as_f64()
            .unwrap()
            .is_finite());

        // Both files are documented.
        let readme = fs::read_to_string(repo_root().join("README.md")).unwrap();
        assert!(
            readme.contains("| `field.ply` |") && readme.contains("| `field_compensated.ply` |")
        );
    }
);

knitd_test!(
    without_compensation_field_compensated_ply_repeats_field_ply,
    |dir| {
        let toml = fs::read_to_string(repo_root().join("examples/default/design.toml")).unwrap();
        let bundle = dir.join("bundle");
        fs::create_dir(&bundle).unwrap();
        fs::write(
            bundle.join("design.toml"),
            format!("{toml}\n[compensation]\nenabled = false\n"),
        )
        .unwrap();
        plan_design(&bundle, &dir.join("plan"));
        let plan = dir.join("plan");
        assert_eq!(
            fs::read(plan.join("field.ply")).unwrap(),
            fs::read(plan.join("field_compensated.ply")).unwrap()
        );
        let report = report_without_timings(&plan);
        assert_eq!(report["compensation"]["enabled"], false);
        assert_eq!(report["compensation"]["iterations"], 0);
    }
);
