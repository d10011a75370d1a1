//! Building the garment mesh of a design: from a mesh file in the bundle or a procedural shape.

use std::path::Path;

use super::error::DesignError;
use super::paths::{read_design_file, resolve_in_bundle, MAX_DESIGN_FILE_BYTES};
use crate::mesh::shapes::Shape;
use crate::mesh::{obj, topology, TriMesh};

/// Builds and checks the garment named by the `[garment]` table.
pub(super) fn build(
    design_toml: &Path,
    dir: &Path,
    table: &toml::Table,
) -> Result<TriMesh, DesignError> {
    let (mesh, origin) = match table.get("mesh") {
        Some(value) => {
            if table.len() > 1 {
                return Err(invalid(
                    design_toml,
                    "garment",
                    "a mesh file and other keys at once",
                    "give either `mesh = \"file.obj\"` or `shape = \"...\"` with its parameters",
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
        None => {
            let shape: Shape = table.clone().try_into().map_err(|e: toml::de::Error| {
                invalid(design_toml, "garment", &format!("not a known garment ({})", e.message()),
                    "give `mesh = \"garment.obj\"` or `shape = \"hemisphere\" | \"triple-peak\" | \"sleeve\" | \"sheet\"` with its parameters")
            })?;
            let mesh = shape
                .build()
                .map_err(|source| mesh_error(design_toml, source))?;
            (mesh, design_toml.to_path_buf())
        }
    };
    let topo = topology::check_topology(&mesh).map_err(|source| mesh_error(&origin, source))?;
    if !topo.is_disk() {
        return Err(DesignError::NotADisk {
            path: origin,
            boundary_loops: topo.boundary_loops,
            genus: topo.genus,
        });
    }
    Ok(mesh)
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
