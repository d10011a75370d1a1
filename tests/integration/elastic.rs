//! Integration tests: tubes opened along seams, bodies and motions, the `[elastic]` keys, and
//! the inverse design of distributed elasticity on the bundled examples.

use std::fs;
use std::path::Path;

use knitd::design::{self, DesignError};

/// `[knitting]` with the field starting at the plane z = `z` (the end of a tube).
fn knitting(z: f64) -> String {
    format!("[knitting]\nstitch_width_mm = 3.0\nstitch_height_mm = 2.0\n[knitting.source]\nplane = {{ point = [0.0, 0.0, {z:.1}], normal = [0.0, 0.0, 1.0] }}\n")
}

/// An open tube of radius 30 mm and length 60 mm along +z: 16 vertices per ring, 4 rings.
fn tube_obj() -> String {
    tube_obj_with(16, 4)
}

/// An open tube of radius 30 mm and length 60 mm along +z, `around` vertices per ring.
fn tube_obj_with(around: usize, rings: usize) -> String {
    let mut obj = String::new();
    for j in 0..rings {
        for i in 0..around {
            let a = std::f64::consts::TAU * i as f64 / around as f64;
            obj.push_str(&format!(
                "v {} {} {}\n",
                30.0 * a.cos(),
                30.0 * a.sin(),
                60.0 * j as f64 / (rings - 1) as f64
            ));
        }
    }
    let at = |i: usize, j: usize| j * around + i % around + 1;
    for j in 0..rings - 1 {
        for i in 0..around {
            obj.push_str(&format!(
                "f {} {} {}\nf {} {} {}\n",
                at(i, j),
                at(i + 1, j),
                at(i + 1, j + 1),
                at(i, j),
                at(i + 1, j + 1),
                at(i, j + 1)
            ));
        }
    }
    obj
}

fn write(dir: &Path, garment: &str, rest: &str, obj: Option<&str>) {
    // The OBJ tube starts at z = 0, the fitted leg ends at z = -700.
    let source_z = if garment.contains("fitted") {
        -700.0
    } else {
        0.0
    };
    fs::write(
        dir.join("design.toml"),
        format!(
            "name = \"t\"\n[garment]\n{garment}\n{}{rest}",
            knitting(source_z)
        ),
    )
    .unwrap();
    if let Some(obj) = obj {
        fs::write(dir.join("garment.obj"), obj).unwrap();
    }
}

fn refused(dir: &Path) -> String {
    match design::load(dir) {
        Ok(_) => panic!("the design in {} was accepted", dir.display()),
        Err(e) => {
            let text = e.to_string();
            assert!(!text.contains('\n'), "one sentence: {text}");
            text
        }
    }
}

knitd_test!(a_tube_opens_along_an_auto_seam, |dir| {
    write(
        dir,
        "mesh = \"garment.obj\"\ncut = \"auto\"",
        "",
        Some(&tube_obj()),
    );
    let d = design::load(dir).unwrap();
    assert_eq!(d.seams.len(), 1);
    let seam = &d.seams[0];
    // Straight along the tube: from ring 0 to ring 3, 60 mm.
    assert_eq!(seam.path.len(), 4);
    assert!((seam.length_mm - 60.0).abs() < 1e-9, "{}", seam.length_mm);
    assert_eq!(d.worn.vertex_count(), 64);
    assert_eq!(d.garment.vertex_count(), 68);
    assert_eq!(d.garment.triangles.len(), d.worn.triangles.len());
    let topo = knitd::mesh::check_topology(&d.garment).unwrap();
    assert!(topo.is_disk());
    // The same seam given as a chain.
    let chain: Vec<String> = seam.path.iter().map(|v| v.to_string()).collect();
    write(
        dir,
        &format!("mesh = \"garment.obj\"\ncut = [{}]", chain.join(", ")),
        "",
        None,
    );
    let by_hand = design::load(dir).unwrap();
    assert_eq!(by_hand.garment, d.garment);
});

knitd_test!(a_tube_plans_with_its_seam_reported_and_drawn, |dir| {
    let bundle = dir.join("tube");
    fs::create_dir(&bundle).unwrap();
    write(
        &bundle,
        "mesh = \"garment.obj\"\ncut = \"auto\"",
        "[machine]\ntargets = [\"kh868\"]\n",
        Some(&tube_obj_with(48, 21)),
    );
    let out = dir.join("plan");
    let run = crate::util::knitd()
        .args([
            "plan",
            bundle.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let seams = report["garment"]["seams"].as_array().unwrap();
    assert_eq!(seams.len(), 1);
    assert!((seams[0]["length_mm"].as_f64().unwrap() - 60.0).abs() < 1e-9);
    assert_eq!(seams[0]["path"].as_array().unwrap().len(), 21);
    // Both sides of the seam run along the stitches of (nearly) every wale: 60 mm / 3 mm = 20
    // wales, one stitch edge per wale and side; the corners at the cuffs may count for the cuff.
    let edges = report["garment"]["seam_stitch_edges"].as_u64().unwrap();
    assert!(
        (30..=44).contains(&edges),
        "{edges} stitch edges along the seam"
    );
    let img = image::open(out.join("knitting_map.png")).unwrap().to_rgb8();
    let seam_pixels = img
        .pixels()
        .filter(|p| p.0 == knitd::render::GARMENT_SEAM.0)
        .count();
    assert!(seam_pixels as u64 >= edges, "{seam_pixels} seam pixels");
});

knitd_test!(tube_refusals_are_one_sentence, |dir| {
    // Without a cut: not a disk, and the help says how to cut.
    write(dir, "mesh = \"garment.obj\"", "", Some(&tube_obj()));
    match design::load(dir) {
        Err(e @ DesignError::NotADisk { .. }) => {
            assert!(
                e.help_text().contains("cut = \"auto\""),
                "{}",
                e.help_text()
            )
        }
        other => panic!("unexpected {other:?}"),
    }
    // A chain whose ends are on the same loop.
    write(dir, "mesh = \"garment.obj\"\ncut = [0, 1]", "", None);
    let text = refused(dir);
    assert!(text.contains("does not join two boundary loops"), "{text}");
    // A chain that stops inside.
    write(dir, "mesh = \"garment.obj\"\ncut = [0, 16]", "", None);
    assert!(refused(dir).contains("not on a boundary loop"));
    // Not a chain at all.
    write(
        dir,
        "mesh = \"garment.obj\"\ncut = \"along the side\"",
        "",
        None,
    );
    assert!(refused(dir).contains("garment.cut"));
    // A closed surface: a tetrahedron.
    let tet = "v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 10\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n";
    write(dir, "mesh = \"garment.obj\"\ncut = \"auto\"", "", Some(tet));
    let text = refused(dir);
    assert!(text.contains("closed surface with no boundary"), "{text}");
});

const LEG: &str =
    "shape = \"fitted\"\ntop_mm = -60.0\nbottom_mm = -700.0\nedge_mm = 20.0\ncut = \"auto\"";

fn elastic(body: &str, rest: &str) -> String {
    format!("[elastic]\nmax_sliding_mm = 20.0\n{rest}\n[elastic.body]\n{body}\n")
}

knitd_test!(a_fitted_leg_loads_with_its_body, |dir| {
    write(
        dir,
        LEG,
        &elastic(
            "builtin = \"leg-squat\"\nposes = 5\nduration_s = 1.5\nknee_flexion_deg = 100.0",
            "ease_mm = 2.0\n[[elastic.sliding_region]]\nbox = { min = [-200.0, -200.0, -400.0], max = [200.0, 200.0, 0.0] }",
        ),
        None,
    );
    let d = design::load(dir).unwrap();
    let e = d.elastic.as_ref().unwrap();
    assert_eq!(e.track.frames.len(), 5);
    assert_eq!(e.track.times[4], 1.5);
    e.track.validate().unwrap();
    // Fitted 1 mm (contact) + 2 mm (ease) outside the skin.
    let limb = knitd::body::builtin::LEG_SQUAT.limb();
    for p in &d.worn.positions {
        let r = (p.x * p.x + p.y * p.y).sqrt();
        assert!((r - limb.radius_at(p.z) - 3.0).abs() < 1e-9);
    }
    // Ω: the vertices of the thigh only.
    assert_eq!(e.sliding_region.len(), d.worn.vertex_count());
    for (p, &inside) in d.worn.positions.iter().zip(&e.sliding_region) {
        if p.z < -420.0 {
            assert!(!inside);
        }
        if p.z > -380.0 {
            assert!(inside);
        }
    }
    assert!(e.fixed_levels.iter().all(Option::is_none));
    // A negative ease knits the tube smaller than the leg: its stress-free shape lies inside
    // the contact surface (here 1 mm − 3 mm = 2 mm inside the skin).
    write(
        dir,
        LEG,
        &elastic("builtin = \"leg-squat\"", "ease_mm = -3.0"),
        None,
    );
    let d = design::load(dir).unwrap();
    for p in &d.worn.positions {
        let r = (p.x * p.x + p.y * p.y).sqrt();
        assert!((r - limb.radius_at(p.z) + 2.0).abs() < 1e-9);
    }
});

knitd_test!(bad_elastic_keys_are_refused_naming_the_key, |dir| {
    let squat = "builtin = \"leg-squat\"";
    for (body, rest, key) in [
        (squat, "friction = -0.1", "elastic.friction"),
        (
            squat,
            "contact_thickness_mm = 0.0",
            "elastic.contact_thickness_mm",
        ),
        (squat, "ease_mm = nan", "elastic.ease_mm"),
        (squat, "ease_mm = -60.0", "elastic.ease_mm"),
        // Within the key's bounds, but more than half the calf's radius inside the skin.
        (squat, "ease_mm = -30.0", "garment"),
        (squat, "steps_per_pose = 0", "elastic.steps_per_pose"),
        (squat, "max_iterations = 1000", "elastic.max_iterations"),
        (
            squat,
            "gravity_m_per_s2 = [0.0, 0.0, 1e9]",
            "elastic.gravity_m_per_s2",
        ),
        ("builtin = \"cartwheel\"", "", "elastic.body.builtin"),
        (
            "builtin = \"leg-squat\"\nelbow_flexion_deg = 10.0",
            "",
            "elastic.body.elbow_flexion_deg",
        ),
        ("builtin = \"arm-raise\"\nposes = 1", "", "elastic.body"),
        (
            "builtin = \"arm-raise\"\nshoulder_abduction_deg = 720.0",
            "",
            "elastic.body",
        ),
        ("fps = 30.0", "", "elastic.body"),
        (
            squat,
            "[[elastic.sliding_region]]\nsphere = { center = [0.0, 0.0, 5000.0], radius_mm = 1.0 }",
            "elastic.sliding_region",
        ),
        (
            squat,
            "[[elastic.sliding_region]]\nfaces = [1]\ngroup = \"x\"",
            "elastic.sliding_region",
        ),
    ] {
        write(dir, LEG, &elastic(body, rest), None);
        let text = refused(dir);
        assert!(text.contains(&format!("`{key}`")), "{key}: {text}");
    }
    // d̄ is required.
    write(
        dir,
        LEG,
        "[elastic]\n[elastic.body]\nbuiltin = \"leg-squat\"\n",
        None,
    );
    assert!(refused(dir).contains("max_sliding_mm"));
    // A default level other than firm conflicts with the inverse design.
    write(
        dir,
        LEG,
        &format!("[material]\ndefault_level = 2\n{}", elastic(squat, "")),
        None,
    );
    assert!(refused(dir).contains("material.default_level"));
    // A fitted garment needs a built-in body.
    write(dir, LEG, "", None);
    assert!(refused(dir).contains("built-in body"));
});

/// Writes a body mesh sequence: `frames` copies of a small closed box moving along +x.
fn write_frames(dir: &Path, frames: usize, break_topology_at: Option<usize>) {
    let folder = dir.join("motion");
    fs::create_dir_all(&folder).unwrap();
    for k in 0..frames {
        let dx = 5.0 * k as f64;
        let mut obj = String::new();
        for (x, y, z) in [
            (0.0, 0.0, 0.0),
            (10.0, 0.0, 0.0),
            (0.0, 10.0, 0.0),
            (0.0, 0.0, 10.0),
        ] {
            obj.push_str(&format!("v {} {y} {z}\n", x + dx));
        }
        if break_topology_at == Some(k) {
            obj.push_str("f 1 2 3\nf 1 2 4\nf 2 3 4\nf 1 4 3\n");
        } else {
            obj.push_str("f 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n");
        }
        // Natural order: frame_2 before frame_10.
        fs::write(folder.join(format!("frame_{k}.obj")), obj).unwrap();
    }
    fs::write(folder.join("README.txt"), "not a frame").unwrap();
}

knitd_test!(a_mesh_sequence_body_loads_in_natural_order, |dir| {
    write_frames(dir, 12, None);
    write(
        dir,
        "mesh = \"garment.obj\"\ncut = \"auto\"",
        &elastic("frames = \"motion\"\nfps = 24.0", ""),
        Some(&tube_obj()),
    );
    let d = design::load(dir).unwrap();
    let track = &d.elastic.as_ref().unwrap().track;
    track.validate().unwrap();
    assert_eq!(track.frames.len(), 12);
    assert!((track.times[11] - 11.0 / 24.0).abs() < 1e-12);
    // frame_10 is the eleventh frame: moved by 50 mm.
    assert!((track.frames[10][0].x - 50.0).abs() < 1e-12);
    // A frame with another topology, a missing fps, keys of built-in bodies, a folder outside.
    write_frames(dir, 12, Some(7));
    let text = refused(dir);
    assert!(text.contains("frame_7.obj has another topology"), "{text}");
    write_frames(dir, 12, None);
    for (body, want) in [
        ("frames = \"motion\"", "elastic.body.fps"),
        (
            "frames = \"motion\"\nfps = 24.0\nposes = 10",
            "elastic.body.poses",
        ),
        ("frames = \"motion\"\nfps = 0.0", "elastic.body.fps"),
        ("frames = \"../motion\"\nfps = 24.0", "leads outside"),
        ("frames = \"garment.obj\"\nfps = 24.0", "not a folder"),
    ] {
        write(
            dir,
            "mesh = \"garment.obj\"\ncut = \"auto\"",
            &elastic(body, ""),
            None,
        );
        let text = refused(dir);
        assert!(text.contains(want), "{body}: {text}");
    }
});

// The README's format block shows every `[elastic]` key with a value the loader accepts, and
// the loader gives those keys the values the block says (drift between the two fails here).
knitd_test!(the_readme_elastic_keys_load_as_documented, |dir| {
    let readme = fs::read_to_string(crate::util::repo_root().join("README.md")).unwrap();
    let start = readme
        .find("\n[elastic]")
        .expect("an [elastic] table in the README")
        + 1;
    let end = start + readme[start..].find("\n\n").expect("a blank line after it");
    let block = &readme[start..end];
    for key in [
        "max_sliding_mm",
        "friction",
        "contact_thickness_mm",
        "ease_mm",
        "steps_per_pose",
        "settle_steps",
        "gravity_m_per_s2",
        "max_iterations",
        "write_poses",
        "[[elastic.sliding_region]]",
        "[elastic.body]",
        "builtin",
        "poses",
        "duration_s",
        "frames",
        "fps",
        "hip_flexion_deg",
        "knee_flexion_deg",
        "shoulder_abduction_deg",
        "elbow_flexion_deg",
    ] {
        assert!(
            block.contains(key),
            "the README's [elastic] block lacks {key}"
        );
    }
    write(dir, LEG, block, None);
    let d = design::load(dir).unwrap_or_else(|e| panic!("the README's [elastic] block: {e}"));
    let e = d.elastic.unwrap();
    // The values the block gives are the defaults it names.
    assert_eq!(
        (e.friction, e.contact_thickness_mm, e.ease_mm),
        (0.3, 1.0, 0.0)
    );
    assert_eq!(
        (e.steps_per_pose, e.settle_steps, e.max_iterations),
        (2, 10, 12)
    );
    assert_eq!(e.track.frames.len(), 24);
    assert!(!e.write_poses);
    let defaults = fs::read_to_string(dir.join("design.toml"))
        .unwrap()
        .lines()
        .filter(|l| {
            ![
                "friction",
                "contact_thickness_mm",
                "ease_mm",
                "steps_per_pose",
                "settle_steps",
                "max_iterations",
                "write_poses",
                "poses",
                "gravity",
            ]
            .iter()
            .any(|k| l.starts_with(k))
        })
        .collect::<Vec<_>>()
        .join("\n");
    fs::write(dir.join("design.toml"), defaults).unwrap();
    let d = design::load(dir).unwrap();
    let without = d.elastic.unwrap();
    assert_eq!(
        (
            without.friction,
            without.contact_thickness_mm,
            without.ease_mm,
            without.steps_per_pose,
            without.settle_steps,
            without.max_iterations,
            without.write_poses,
            without.track.frames.len(),
            without.gravity_m_per_s2,
        ),
        (
            e.friction,
            e.contact_thickness_mm,
            e.ease_mm,
            e.steps_per_pose,
            e.settle_steps,
            e.max_iterations,
            e.write_poses,
            e.track.frames.len(),
            e.gravity_m_per_s2,
        ),
        "the README's values are the defaults"
    );
});
