//! Field area: `knitd shape`, OBJ/PLY files, topology of the shapes, the field on read meshes.

use knitd::field::{prepare_field, FieldSource};
use knitd::mesh::{check_topology, format_ply_with_distance, parse_obj};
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
    let prepared = prepare_field(&mesh, &source, 3.0).expect("prepared");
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
