//! The outside exact reference for the geodesic field: PyPI `gdist` (Kirsanov's implementation
//! of exact MMP, Surazhsky et al. 2005), run by `tests/reference/gdist_field.py` on a mesh and a
//! source in knitd's own terms (the script resolves the source itself). The field tests compare
//! with it and fail without it; `knitd bench field` prints its time beside knitd's.
//!
//! It lives at the edge because it starts a process and writes files.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::field::FieldSource;
use crate::mesh::TriMesh;

/// How to get the reference when it is missing (the message of every failure says it).
pub const INSTALL_HINT: &str =
    "install Python 3 and the reference with `python3 -m pip install \"numpy<2\" gdist` (as .ci/run does)";

/// Source edges are split into this many pieces for the reference (gdist's sources are
/// vertices): the distance to the pieces' vertices is then within 1/16 of an edge length of the
/// distance to the curve.
pub const SOURCE_PIECES: usize = 8;

/// Largest mesh given to the reference (its input is JSON text).
pub const MAX_TRIANGLES: usize = 2_000_000;

/// What the reference computed.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Exact distance per vertex of the input mesh (unsigned).
    pub distance: Vec<f64>,
    /// Seconds `gdist.compute_gdist` took (measured inside the script, without the JSON IO).
    pub seconds: f64,
    /// Triangles of the mesh gdist ran on (refined where the source lies inside edges/faces).
    pub refined_triangles: usize,
}

/// The script, in the source tree this binary was built from.
pub fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/gdist_field.py")
}

/// The source as the script reads it.
pub fn source_spec(source: &FieldSource) -> serde_json::Value {
    match source {
        FieldSource::Boundary => serde_json::json!({"kind": "boundary"}),
        FieldSource::Vertices(chain) => serde_json::json!({"kind": "vertices", "chain": chain}),
        FieldSource::Plane { point, normal } => serde_json::json!({
            "kind": "plane",
            "point": [point.x, point.y, point.z],
            "normal": [normal.x, normal.y, normal.z],
        }),
        FieldSource::Point(p) => serde_json::json!({"kind": "point", "point": [p.x, p.y, p.z]}),
    }
}

/// Runs the reference on `mesh` from `source`, with its input and output files in `dir`
/// (named after `name`). Errors say what is missing and how to install it.
pub fn exact_distances(
    dir: &Path,
    name: &str,
    mesh: &TriMesh,
    source: &FieldSource,
) -> miette::Result<Reference> {
    if mesh.triangle_count() > MAX_TRIANGLES {
        miette::bail!(
            "the mesh has {} triangles; the gdist reference takes at most {MAX_TRIANGLES}",
            mesh.triangle_count()
        );
    }
    let input = dir.join(format!("{name}.in.json"));
    let output = dir.join(format!("{name}.out.json"));
    let json = serde_json::json!({
        "vertices": mesh.positions.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>(),
        "triangles": mesh.triangles,
        "source": source_spec(source),
        "subdivide": SOURCE_PIECES,
    });
    std::fs::write(&input, json.to_string())
        .map_err(|e| miette::miette!("cannot write {}: {e}", input.display()))?;
    let run = Command::new("python3")
        .arg(script())
        .arg(&input)
        .arg(&output)
        .output()
        .map_err(|e| {
            miette::miette!(
                help = INSTALL_HINT,
                "cannot run python3 for the gdist reference: {e}"
            )
        })?;
    if !run.status.success() {
        miette::bail!(
            help = INSTALL_HINT,
            "the gdist reference failed ({}): {}",
            run.status,
            String::from_utf8_lossy(&run.stderr).trim()
        );
    }
    let text = std::fs::read_to_string(&output)
        .map_err(|e| miette::miette!("cannot read {}: {e}", output.display()))?;
    let parsed: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| miette::miette!("the gdist reference wrote no JSON: {e}"))?;
    let distance: Option<Vec<f64>> = parsed["distance"]
        .as_array()
        .map(|a| a.iter().filter_map(|d| d.as_f64()).collect());
    let distance = distance.unwrap_or_default();
    if distance.len() != mesh.vertex_count() {
        miette::bail!(
            "the gdist reference gave {} distances for {} vertices",
            distance.len(),
            mesh.vertex_count()
        );
    }
    Ok(Reference {
        distance,
        seconds: parsed["seconds"].as_f64().unwrap_or(f64::NAN),
        refined_triangles: parsed["refined_triangles"].as_u64().unwrap_or(0) as usize,
    })
}
