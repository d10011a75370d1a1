//! Building the garment mesh of a design: from a mesh file in the bundle, a procedural shape or
//! a tube fitted around the built-in body; a tube is opened along its seams (`cut`).

use std::path::Path;

use super::error::DesignError;
use super::paths::{read_design_file, resolve_in_bundle, MAX_DESIGN_FILE_BYTES};
use crate::body::builtin::BuiltinBody;
use crate::body::fit::FittedTube;
use crate::mesh::seam::{open_along_seams, OpenedGarment, SeamSpec};
use crate::mesh::shapes::Shape;
use crate::mesh::{obj, topology, MeshError, TriMesh};

/// The garment as built from `[garment]`: the knitted (opened) surface and the garment as worn.
#[derive(Debug, Clone)]
pub(super) struct BuiltGarment {
    /// The surface that is knitted: a topological disk.
    pub opened: OpenedGarment,
    /// The garment as given (a tube keeps its seam closed): what the body wears.
    pub worn: TriMesh,
}

/// Builds and checks the garment named by the `[garment]` table. `body` is the built-in body of
/// `[elastic]` with the offset of a fitted garment from its skin, for `shape = "fitted"`.
pub(super) fn build(
    design_toml: &Path,
    dir: &Path,
    table: &toml::Table,
    body: Option<(&BuiltinBody, f64)>,
) -> Result<BuiltGarment, DesignError> {
    let mut table = table.clone();
    let seam = table
        .remove("cut")
        .map(|value| seam_spec(design_toml, &value))
        .transpose()?;
    let (mesh, origin) = match table.get("mesh") {
        Some(value) => {
            if table.len() > 1 {
                return Err(invalid(
                    design_toml,
                    "garment",
                    "a mesh file and other keys at once",
                    "give either `mesh = \"file.obj\"` or `shape = \"...\"` with its parameters (and `cut` for a tube)",
                ));
            }
            let Some(file) = value.as_str() else {
                return Err(invalid(
                    design_toml,
                    "garment.mesh",
                    "not a string",
                    "write `mesh = \"garment.obj\"`",
                ));
            };
            let path = resolve_in_bundle(design_toml, dir, "garment.mesh", file)?;
            let text = read_design_file(&path, MAX_DESIGN_FILE_BYTES)?;
            let mesh = obj::parse_obj(&text, &path.display().to_string()).map_err(|source| {
                let help = help_of(&source);
                DesignError::MeshFile { source, help }
            })?;
            (mesh, path)
        }
        None if table.get("shape").and_then(|s| s.as_str()) == Some(FITTED) => (
            fitted(design_toml, &table, body)?,
            design_toml.to_path_buf(),
        ),
        None => {
            let shape: Shape = table.clone().try_into().map_err(|e: toml::de::Error| {
                invalid(design_toml, "garment", &format!("not a known garment ({})", e.message()),
                    "give `mesh = \"garment.obj\"` or `shape = \"hemisphere\" | \"triple-peak\" | \"sleeve\" | \"sheet\" | \"fitted\"` with its parameters")
            })?;
            let mesh = shape
                .build()
                .map_err(|source| mesh_error(design_toml, source))?;
            (mesh, design_toml.to_path_buf())
        }
    };
    let topo = topology::check_topology(&mesh).map_err(|source| mesh_error(&origin, source))?;
    if topo.boundary_loops == 0 {
        return Err(mesh_error(&origin, MeshError::ClosedSurface));
    }
    let opened = match (&seam, topo.is_disk()) {
        (None, true) => open_along_seams(&mesh, &SeamSpec::Auto),
        (None, false) => {
            return Err(DesignError::NotADisk {
                path: origin,
                boundary_loops: topo.boundary_loops,
                genus: topo.genus,
            })
        }
        (Some(spec), _) => {
            if topo.components != 1 {
                return Err(DesignError::NotADisk {
                    path: origin,
                    boundary_loops: topo.boundary_loops,
                    genus: topo.genus,
                });
            }
            open_along_seams(&mesh, spec)
        }
    }
    .map_err(|source| mesh_error(design_toml, source))?;
    let after =
        topology::check_topology(&opened.mesh).map_err(|source| mesh_error(&origin, source))?;
    if !after.is_disk() {
        return Err(DesignError::NotADisk {
            path: origin,
            boundary_loops: after.boundary_loops,
            genus: after.genus,
        });
    }
    Ok(BuiltGarment { opened, worn: mesh })
}

/// `shape = "fitted"`: a tube around the built-in body of `[elastic]`.
const FITTED: &str = "fitted";

fn fitted(
    design_toml: &Path,
    table: &toml::Table,
    body: Option<(&BuiltinBody, f64)>,
) -> Result<TriMesh, DesignError> {
    let Some((body, offset)) = body else {
        return Err(invalid(
            design_toml,
            "garment.shape",
            "\"fitted\" without a built-in body",
            "a fitted garment is built around `[elastic.body] builtin = \"leg-squat\"` or \"arm-raise\"; for a mesh-sequence body give the garment as `mesh = \"garment.obj\"` in pose 0",
        ));
    };
    let mut params = table.clone();
    params.remove("shape");
    let tube: FittedTube = params.try_into().map_err(|e: toml::de::Error| {
        invalid(
            design_toml,
            "garment",
            &format!("not a fitted tube ({})", e.message()),
            "a fitted garment takes top_mm, bottom_mm and edge_mm (and cut)",
        )
    })?;
    tube.build(body, offset).map_err(|e| {
        use miette::Diagnostic as _;
        let help = e.help().map(|h| h.to_string()).unwrap_or_default();
        invalid(design_toml, "garment", &e.to_string(), &help)
    })
}

/// `cut = "auto"`, `cut = [v0, v1, ..]` (one chain) or `cut = [[..], [..]]` (one per extra loop).
fn seam_spec(design_toml: &Path, value: &toml::Value) -> Result<SeamSpec, DesignError> {
    let refuse = || {
        invalid(
            design_toml,
            "garment.cut",
            "not a cut",
            "write `cut = \"auto\"`, a vertex chain `cut = [12, 40, 77]` from one boundary loop to another, or one chain per extra loop `cut = [[..], [..]]`",
        )
    };
    let index = |v: &toml::Value| {
        v.as_integer()
            .and_then(|i| u32::try_from(i).ok())
            .ok_or_else(refuse)
    };
    match value {
        toml::Value::String(s) if s == "auto" => Ok(SeamSpec::Auto),
        toml::Value::Array(items) if items.iter().all(|i| i.is_integer()) && !items.is_empty() => {
            Ok(SeamSpec::Chains(vec![items
                .iter()
                .map(index)
                .collect::<Result<_, _>>()?]))
        }
        toml::Value::Array(items) if items.iter().all(|i| i.is_array()) && !items.is_empty() => {
            let mut chains = Vec::with_capacity(items.len());
            for item in items {
                let chain = item.as_array().ok_or_else(refuse)?;
                chains.push(chain.iter().map(index).collect::<Result<_, _>>()?);
            }
            Ok(SeamSpec::Chains(chains))
        }
        _ => Err(refuse()),
    }
}

fn mesh_error(path: &Path, source: crate::mesh::MeshError) -> DesignError {
    let help = help_of(&source);
    DesignError::Mesh {
        path: path.to_path_buf(),
        source,
        help,
    }
}

fn help_of(error: &crate::mesh::MeshError) -> String {
    use miette::Diagnostic as _;
    error
        .help()
        .map(|h| h.to_string())
        .unwrap_or_else(|| "repair the mesh in a modelling tool".into())
}

pub(super) fn invalid(path: &Path, key: &str, problem: &str, help: &str) -> DesignError {
    DesignError::InvalidValue {
        path: path.to_path_buf(),
        key: key.to_string(),
        problem: problem.to_string(),
        help: help.to_string(),
    }
}
