//! `FieldError`: what can go wrong computing the geodesic field or preparing (cutting) a mesh.

use miette::Diagnostic;
use thiserror::Error;

use crate::mesh::MeshError;

/// Errors of the field area.
#[derive(Debug, Error, Diagnostic)]
pub enum FieldError {
    #[error(transparent)]
    #[diagnostic(transparent)]
    Mesh(#[from] MeshError),

    #[error("[knitting.source]: {reason}")]
    #[diagnostic(
        code(knitd::field::source_syntax),
        help("give exactly one of `boundary = true`, `vertices = [..]`, `plane = {{ point = [x,y,z], normal = [x,y,z] }}` or `point = [x,y,z]`")
    )]
    InvalidSource { reason: String },

    #[error("source vertex {index} (entry {position} of `vertices`) does not exist: the mesh has {vertex_count} vertices")]
    #[diagnostic(
        code(knitd::field::source_vertex),
        help("source vertices are 0-based indices into the garment mesh (the OBJ's `v` lines, first one is 0)")
    )]
    SourceVertexOutOfRange {
        index: u32,
        position: usize,
        vertex_count: usize,
    },

    #[error("source vertices {a} and {b} (entries {position} and {next} of `vertices`) are not joined by a mesh edge")]
    #[diagnostic(
        code(knitd::field::source_chain),
        help("`vertices` must be a chain: each vertex an edge-neighbour of the one before it")
    )]
    SourceChainBroken {
        a: u32,
        b: u32,
        position: usize,
        next: usize,
    },

    #[error("the source does not lie on the surface: {reason}")]
    #[diagnostic(
        code(knitd::field::source_off_surface),
        help("move the plane so it crosses the garment, or use `boundary = true`")
    )]
    SourceNotOnSurface { reason: String },

    #[error("{count} vertices (first: vertex {first}) cannot be reached from the source: the mesh has parts not connected to it")]
    #[diagnostic(
        code(knitd::field::unreachable),
        help("a garment must be one connected piece; remove stray parts or split the design")
    )]
    Unreachable { count: usize, first: u32 },

    #[error("stitch width {value} mm is not a positive finite number")]
    #[diagnostic(
        code(knitd::field::stitch_width),
        help("set `stitch_width_mm` in [knitting] to a positive size such as 3.0")
    )]
    InvalidStitchWidth { value: f64 },

    #[error("closed isocurves remain after {cuts} cuts (interior extremum at vertex {vertex} still present)")]
    #[diagnostic(
        code(knitd::field::too_many_cuts),
        help("the surface is too bumpy for the chosen source; smooth the mesh, pick another source, or cut it into pieces by hand")
    )]
    TooManyCuts { cuts: usize, vertex: u32 },

    #[error("the deformed copy has {vertices} vertices or other triangles than the garment's {expected} vertices")]
    #[diagnostic(
        code(knitd::field::deformed_mismatch),
        help("a deformed copy (the inverse geometry M̃) must keep the garment's connectivity; this is a bug in knitd")
    )]
    DeformedMeshMismatch { vertices: usize, expected: usize },
}
