//! Integration tests: loading design bundles, and every way a bundle is refused.

use std::fs;
use std::path::Path;

use knitd::design::{self, DesignError};

/// A valid OBJ: a 2×2-quad square sheet, 40 mm wide (a disk).
const SHEET_OBJ: &str = "\
v 0 0 0\nv 20 0 0\nv 40 0 0\nv 0 20 0\nv 20 20 0\nv 40 20 0\nv 0 40 0\nv 20 40 0\nv 40 40 0\n\
f 1 2 5\nf 1 5 4\nf 2 3 6\nf 2 6 5\nf 4 5 8\nf 4 8 7\nf 5 6 9\nf 5 9 8\n";

fn design_toml(garment: &str, knitting: &str, source: &str) -> String {
    format!(
        "name = \"test\"\n[garment]\n{garment}\n[knitting]\n{knitting}\n[knitting.source]\n{source}\n"
    )
}

const KNITTING: &str = "stitch_width_mm = 3.0\nstitch_height_mm = 2.0";

fn write_bundle(dir: &Path, toml: &str, mesh: Option<&str>) {
    fs::write(dir.join("design.toml"), toml).unwrap();
    if let Some(obj) = mesh {
        fs::write(dir.join("garment.obj"), obj).unwrap();
    }
}

fn load_err(dir: &Path) -> DesignError {
    match design::load(dir) {
        Ok(_) => panic!("the design in {} was accepted", dir.display()),
        Err(e) => e,
    }
}

knitd_test!(loads_a_mesh_file_bundle, |dir| {
    write_bundle(
        dir,
        &design_toml("mesh = \"garment.obj\"", KNITTING, "boundary = true"),
        Some(SHEET_OBJ),
    );
    let d = design::load(dir).unwrap();
    assert_eq!(d.name, "test");
    assert_eq!(d.garment.triangle_count(), 8);
    assert_eq!(d.machine.targets, vec!["kh868", "knitout", "shima-dat"]);
    assert!(d.knitting.apex_diffusion);
});

knitd_test!(loads_a_procedural_garment_given_the_toml_path, |dir| {
    let toml = design_toml(
        "shape = \"sheet\"\nwidth_mm = 60.0\nheight_mm = 30.0",
        KNITTING,
        "boundary = true",
    );
    write_bundle(dir, &toml, None);
    let d = design::load(&dir.join("design.toml")).unwrap();
    assert!((d.garment.area() - 1800.0).abs() < 1e-6);
});

knitd_test!(missing_mesh_file_is_named, |dir| {
    write_bundle(
        dir,
        &design_toml("mesh = \"garment.obj\"", KNITTING, "boundary = true"),
        None,
    );
    let err = load_err(dir);
    assert!(matches!(err, DesignError::Unreadable { .. }), "{err}");
    assert!(err.to_string().contains("garment.obj"), "{err}");
});

knitd_test!(toml_error_names_the_line, |dir| {
    let toml = "name = \"test\"\n[garment]\nshape = \"sheet\"\n[knitting]\nstitch_width_mm = = 3\n";
    write_bundle(dir, toml, None);
    match load_err(dir) {
        DesignError::Toml { line, .. } => assert_eq!(line, 5),
        other => panic!("unexpected: {other}"),
    }
});

knitd_test!(unknown_keys_are_refused, |dir| {
    let toml = design_toml(
        "shape = \"sheet\"",
        "stitch_width_mm = 3.0\nstitch_height_mm = 2.0\nstich_typo = 1",
        "boundary = true",
    );
    write_bundle(dir, &toml, None);
    let err = load_err(dir);
    assert!(err.to_string().contains("stich_typo"), "{err}");
});

knitd_test!(non_triangle_faces_are_refused_with_the_line, |dir| {
    let obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
    write_bundle(
        dir,
        &design_toml("mesh = \"garment.obj\"", KNITTING, "boundary = true"),
        Some(obj),
    );
    let err = load_err(dir);
    let text = err.to_string();
    assert!(text.contains("garment.obj:5"), "{text}");
    assert!(text.contains("corners"), "{text}");
});

knitd_test!(non_finite_coordinates_are_refused, |dir| {
    let obj = SHEET_OBJ.replacen("v 40 40 0", "v 40 nan 0", 1);
    write_bundle(
        dir,
        &design_toml("mesh = \"garment.obj\"", KNITTING, "boundary = true"),
        Some(&obj),
    );
    let err = load_err(dir);
    assert!(err.to_string().contains("finite"), "{err}");
});

knitd_test!(degenerate_and_duplicate_faces_are_refused, |dir| {
    for extra in ["f 1 2 3\n", "f 1 2 5\n", "f 1 1 2\n"] {
        let obj = format!("{SHEET_OBJ}{extra}");
        write_bundle(
            dir,
            &design_toml("mesh = \"garment.obj\"", KNITTING, "boundary = true"),
            Some(&obj),
        );
        let err = load_err(dir);
        assert!(matches!(err, DesignError::Mesh { .. }), "{extra}: {err}");
    }
});

knitd_test!(non_manifold_edges_are_refused, |dir| {
    // A third triangle on the edge 1–5 of the sheet, sticking up.
    let obj = format!("{SHEET_OBJ}v 10 10 30\nf 1 5 10\n");
    write_bundle(
        dir,
        &design_toml("mesh = \"garment.obj\"", KNITTING, "boundary = true"),
        Some(&obj),
    );
    let err = load_err(dir);
    assert!(matches!(err, DesignError::Mesh { .. }), "{err}");
});

knitd_test!(a_tube_is_not_a_disk_and_the_message_says_why, |dir| {
    // An open square tube: 2 boundary loops, genus 0.
    let mut obj = String::new();
    let ring = [(0.0, 0.0), (30.0, 0.0), (30.0, 30.0), (0.0, 30.0)];
    for z in [0.0, 30.0] {
        for (x, y) in ring {
            obj.push_str(&format!("v {x} {y} {z}\n"));
        }
    }
    for i in 0..4 {
        let (a, b) = (i + 1, (i + 1) % 4 + 1);
        obj.push_str(&format!("f {a} {b} {}\nf {a} {} {}\n", b + 4, b + 4, a + 4));
    }
    write_bundle(
        dir,
        &design_toml("mesh = \"garment.obj\"", KNITTING, "boundary = true"),
        Some(&obj),
    );
    match load_err(dir) {
        DesignError::NotADisk {
            boundary_loops,
            genus,
            ..
        } => {
            assert_eq!((boundary_loops, genus), (2, 0));
        }
        other => panic!("unexpected: {other}"),
    }
});

knitd_test!(absurd_stitch_sizes_are_refused, |dir| {
    for knitting in [
        "stitch_width_mm = 0.0\nstitch_height_mm = 2.0",
        "stitch_width_mm = -3.0\nstitch_height_mm = 2.0",
        "stitch_width_mm = 3.0\nstitch_height_mm = 0.01",
        "stitch_width_mm = 30.0\nstitch_height_mm = 2.0",
        "stitch_width_mm = nan\nstitch_height_mm = 2.0",
    ] {
        write_bundle(
            dir,
            &design_toml("mesh = \"garment.obj\"", knitting, "boundary = true"),
            Some(SHEET_OBJ),
        );
        let err = load_err(dir);
        assert!(
            matches!(err, DesignError::InvalidValue { .. }),
            "{knitting}: {err}"
        );
    }
});

knitd_test!(a_source_off_the_surface_is_refused, |dir| {
    for source in [
        "vertices = [0, 99]",
        "point = [500.0, 500.0, 500.0]",
        "plane = { point = [0.0, 0.0, 100.0], normal = [0.0, 0.0, 1.0] }",
    ] {
        write_bundle(
            dir,
            &design_toml("mesh = \"garment.obj\"", KNITTING, source),
            Some(SHEET_OBJ),
        );
        let err = load_err(dir);
        assert!(
            matches!(err, DesignError::SourceOffSurface { .. }),
            "{source}: {err}"
        );
    }
});

knitd_test!(a_plane_without_a_normal_is_refused, |dir| {
    let source = "plane = { point = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 0.0] }";
    write_bundle(
        dir,
        &design_toml("mesh = \"garment.obj\"", KNITTING, source),
        Some(SHEET_OBJ),
    );
    let err = load_err(dir);
    assert!(err.to_string().contains("zero"), "{err}");
});

knitd_test!(two_sources_at_once_are_refused, |dir| {
    write_bundle(
        dir,
        &design_toml(
            "mesh = \"garment.obj\"",
            KNITTING,
            "boundary = true\nvertices = [0]",
        ),
        Some(SHEET_OBJ),
    );
    assert!(matches!(load_err(dir), DesignError::Toml { .. }));
});

knitd_test!(paths_out_of_the_bundle_are_refused, |dir| {
    let bundle = dir.join("bundle");
    fs::create_dir(&bundle).unwrap();
    fs::write(dir.join("outside.obj"), SHEET_OBJ).unwrap();
    std::os::unix::fs::symlink(dir.join("outside.obj"), bundle.join("link.obj")).unwrap();
    let outside = dir.join("outside.obj");
    for file in ["../outside.obj", outside.to_str().unwrap(), "link.obj"] {
        let toml = design_toml(&format!("mesh = {file:?}"), KNITTING, "boundary = true");
        write_bundle(&bundle, &toml, None);
        let err = load_err(&bundle);
        assert!(
            matches!(err, DesignError::PathEscapes { .. }),
            "{file}: {err}"
        );
    }
});

knitd_test!(a_file_too_large_to_be_a_garment_is_refused, |dir| {
    write_bundle(
        dir,
        &design_toml("mesh = \"garment.obj\"", KNITTING, "boundary = true"),
        None,
    );
    // A sparse file: no disk space used.
    let f = fs::File::create(dir.join("garment.obj")).unwrap();
    f.set_len(design::MAX_DESIGN_FILE_BYTES + 1).unwrap();
    assert!(matches!(load_err(dir), DesignError::TooLarge { .. }));
});

knitd_test!(plan_reports_a_bad_design_in_one_sentence_and_fails, |dir| {
    write_bundle(
        dir,
        &design_toml("mesh = \"missing.obj\"", KNITTING, "boundary = true"),
        None,
    );
    let out = crate::util::knitd()
        .args([
            "plan",
            dir.to_str().unwrap(),
            "--out",
            dir.join("plan").to_str().unwrap(),
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("missing.obj"), "{stderr}");
    assert!(stderr.contains("help"), "{stderr}");
    assert!(!dir.join("plan").join("knitting_map.json").exists());
});

knitd_test!(
    absurd_compensation_options_are_refused_naming_the_key,
    |dir| {
        let base = design_toml("mesh = \"garment.obj\"", KNITTING, "boundary = true");
        for (table, key) in [
            (
                "max_iterations = 9223372036854775807\ntolerance = -1",
                "compensation.max_iterations",
            ),
            ("max_iterations = 0", "compensation.max_iterations"),
            ("tolerance = -1", "compensation.tolerance"),
            ("tolerance = nan", "compensation.tolerance"),
            ("tolerance = inf", "compensation.tolerance"),
            ("tolerance = 0.5", "compensation.tolerance"),
            ("tolerance = 0.0", "compensation.tolerance"),
        ] {
            write_bundle(
                dir,
                &format!("{base}[compensation]\n{table}\n"),
                Some(SHEET_OBJ),
            );
            let err = load_err(dir);
            let text = err.to_string();
            assert!(
                matches!(&err, DesignError::InvalidValue { key: k, .. } if k == key),
                "{table}: {text}"
            );
            assert!(text.contains(key) && text.contains("design.toml"), "{text}");
            assert_eq!(text.lines().count(), 1, "one sentence: {text}");
        }
        // In range, and the table may be left out or partly given.
        for table in [
            "",
            "[compensation]\nenabled = false\n",
            "[compensation]\nmax_iterations = 200\ntolerance = 1e-8\n",
        ] {
            write_bundle(dir, &format!("{base}{table}"), Some(SHEET_OBJ));
            let d = design::load(dir).unwrap_or_else(|e| panic!("{table}: {e}"));
            assert!(d.compensation.validate().is_ok());
        }
        write_bundle(
            dir,
            &format!("{base}[compensation]\nmax_iteration = 5\n"),
            Some(SHEET_OBJ),
        );
        assert!(matches!(load_err(dir), DesignError::Toml { .. }));
    }
);
