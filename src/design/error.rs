//! Errors of design loading: each names the file and the place, and says how to fix it.

use std::path::PathBuf;

use miette::Diagnostic;
use thiserror::Error;

#[derive(Debug, Error, Diagnostic)]
pub enum DesignError {
    #[error("{path}: cannot read the design: {source}")]
    #[diagnostic(
        code(knitd::design::unreadable),
        help("check that the file exists and that knitd may read it (a design is a folder with a design.toml)")
    )]
    Unreadable {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("{path}:{line}:{column}: {message}")]
    #[diagnostic(
        code(knitd::design::toml),
        help("fix the TOML at that line; the README's \"Design bundles\" section lists every key")
    )]
    Toml {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },

    #[error("{path}: `{key}` is {problem}")]
    #[diagnostic(code(knitd::design::invalid_value), help("{help}"))]
    InvalidValue {
        path: PathBuf,
        key: String,
        problem: String,
        help: String,
    },

    #[error("{path}: the file `{file}` named by `{key}` leads outside the design's folder")]
    #[diagnostic(
        code(knitd::design::path_escape),
        help("name files relative to the design folder, without `..`, absolute paths or symlinks that leave it")
    )]
    PathEscapes {
        path: PathBuf,
        key: String,
        file: String,
    },

    #[error("{path} is {kind}; a design file must be a regular file")]
    #[diagnostic(
        code(knitd::design::not_a_file),
        help("copy the file itself into the design folder (knitd does not read pipes, devices or sockets)")
    )]
    NotAFile { path: PathBuf, kind: &'static str },

    #[error("{path}: {size} bytes is too large to be a garment (limit {limit} bytes)")]
    #[diagnostic(
        code(knitd::design::too_large),
        help("a garment mesh of a few hundred thousand triangles is a few tens of MB; decimate the mesh")
    )]
    TooLarge {
        path: PathBuf,
        size: u64,
        limit: u64,
    },

    /// A problem in a mesh file (the message names the file and line itself).
    #[error("{source}")]
    #[diagnostic(code(knitd::design::mesh_file), help("{help}"))]
    MeshFile {
        #[source]
        source: crate::mesh::MeshError,
        help: String,
    },

    /// A problem with the garment surface (procedural or loaded), named by the design file.
    #[error("{path}: {source}")]
    #[diagnostic(code(knitd::design::mesh), help("{help}"))]
    Mesh {
        path: PathBuf,
        #[source]
        source: crate::mesh::MeshError,
        help: String,
    },

    #[error(
        "{path}: the garment is not a topological disk ({boundary_loops} boundary loop(s), genus {genus}); \
         it needs cuts so that it has exactly one boundary loop and genus 0"
    )]
    #[diagnostic(
        code(knitd::design::not_a_disk),
        help("a tube (a sleeve, a legging) opens along a seam: add `cut = \"auto\"` (or a vertex chain from one boundary loop to another) to [garment]; other shapes need cutting into panels, each its own design")
    )]
    NotADisk {
        path: PathBuf,
        boundary_loops: usize,
        genus: i64,
    },

    #[error("{path}: the geodesic source does not lie on the surface: {detail}")]
    #[diagnostic(
        code(knitd::design::source_off_surface),
        help("use a source on the garment: `boundary = true`, boundary vertex indices, a plane through the mesh, or a point near the boundary")
    )]
    SourceOffSurface { path: PathBuf, detail: String },
}

impl DesignError {
    /// The help text of this error, for reports such as the daemon's `error.txt`.
    pub fn help_text(&self) -> String {
        use miette::Diagnostic as _;
        self.help().map(|h| h.to_string()).unwrap_or_default()
    }
}
