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
