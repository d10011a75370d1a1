//! `MeshError`: everything that can be wrong with a garment mesh or a shape's parameters.
//!
//! Every variant names the place (file and line, face or vertex index) so the user can act on it.

use miette::Diagnostic;
use thiserror::Error;

/// Errors of the mesh area: procedural shapes, OBJ/PLY files, topology checks and cutting.
#[derive(Debug, Error, Diagnostic)]
pub enum MeshError {
    #[error("shape `{shape}`: parameter `{parameter}` = {value} is invalid: {reason}")]
    #[diagnostic(
        code(knitd::mesh::shape_parameter),
        help("give a finite, positive value in millimetres (see docs/field.md for the defaults)")
    )]
    InvalidShapeParameter {
        shape: &'static str,
        parameter: &'static str,
        value: f64,
        reason: &'static str,
    },

    #[error(
        "shape `{shape}` would have about {triangles} triangles, more than the limit of {limit}"
    )]
    #[diagnostic(
        code(knitd::mesh::shape_too_fine),
        help("increase `edge_mm` (the target edge length) or make the shape smaller")
    )]
    ShapeTooFine {
        shape: &'static str,
        triangles: u64,
        limit: u64,
    },

    #[error("{path}:{line}: {message}")]
    #[diagnostic(
        code(knitd::mesh::obj_syntax),
        help("OBJ lines look like `v x y z`, `f a b c` (1-based or negative indices, `a/t/n` allowed), `g name` or `o name`")
    )]
    ObjSyntax {
        path: String,
        line: usize,
        message: String,
    },

    #[error("{path}:{line}: face has {corners} corners; only triangles are supported")]
    #[diagnostic(
        code(knitd::mesh::non_triangle),
        help("triangulate the mesh before export (e.g. Blender: Triangulate Faces, or the OBJ exporter's \"Triangulated Mesh\" option)")
    )]
    NonTriangleFace {
        path: String,
        line: usize,
        corners: usize,
    },

    #[error("{path}:{line}: vertex index {index} does not exist (the file has {vertex_count} vertices before this line)")]
    #[diagnostic(
        code(knitd::mesh::bad_index),
        help("OBJ indices start at 1 (negative ones count back from the last vertex); the vertex must be defined before the face")
    )]
    BadVertexIndex {
        path: String,
        line: usize,
        index: i64,
        vertex_count: usize,
    },

    #[error("{path}:{line}: vertex coordinate is not a finite number")]
    #[diagnostic(
        code(knitd::mesh::non_finite_coordinate),
        help(
            "the exporter wrote NaN or infinity; fix or remove that vertex in the modelling tool"
        )
    )]
    NonFiniteCoordinate { path: String, line: usize },

    #[error("`{path}` contains no triangles")]
    #[diagnostic(
        code(knitd::mesh::empty),
        help("export the garment surface as triangles (`f` lines) in millimetres")
    )]
    Empty { path: String },

    #[error("vertex {vertex} has a coordinate that is not a finite number")]
    #[diagnostic(
        code(knitd::mesh::non_finite_vertex),
        help("every vertex position must be finite; check the stage that produced the mesh")
    )]
    NonFiniteVertex { vertex: usize },

    #[error("face {face} uses vertex {index}, but the mesh has only {vertex_count} vertices")]
    #[diagnostic(
        code(knitd::mesh::face_index),
        help("the mesh index buffer is corrupt; rebuild the mesh")
    )]
    FaceIndexOutOfRange {
        face: usize,
        index: u32,
        vertex_count: usize,
    },

    #[error("face {face} is degenerate (repeated vertex or zero area)")]
    #[diagnostic(
        code(knitd::mesh::degenerate_face),
        help("remove zero-area triangles (e.g. Blender: Merge by Distance, Degenerate Dissolve)")
    )]
    DegenerateFace { face: usize },

    #[error("face {face} uses the same three vertices as face {first}")]
    #[diagnostic(
        code(knitd::mesh::duplicate_face),
        help(
            "remove duplicated triangles (they usually come from merging two copies of a surface)"
        )
    )]
    DuplicateFace { face: usize, first: usize },

    #[error("edge between vertices {a} and {b} is shared by {faces} faces (at most 2 allowed); first faces: {first_faces:?}")]
    #[diagnostic(
        code(knitd::mesh::non_manifold_edge),
        help("a garment must be a manifold surface: split the fins or remove the extra faces at that edge")
    )]
    NonManifoldEdge {
        a: u32,
        b: u32,
        faces: usize,
        first_faces: Vec<usize>,
    },

    #[error("vertex {vertex} is non-manifold: its faces form {fans} separate fans")]
    #[diagnostic(
        code(knitd::mesh::non_manifold_vertex),
        help(
            "two surface pieces touch at a single vertex; split that vertex or connect the pieces"
        )
    )]
    NonManifoldVertex { vertex: u32, fans: usize },

    #[error("faces {face} and {other} have inconsistent orientation across edge {a}-{b}")]
    #[diagnostic(
        code(knitd::mesh::orientation),
        help("recalculate normals consistently outside (e.g. Blender: Recalculate Outside)")
    )]
    InconsistentOrientation {
        face: usize,
        other: usize,
        a: u32,
        b: u32,
    },

    #[error("cannot cut along the vertex path: {reason}")]
    #[diagnostic(
        code(knitd::mesh::cut_path),
        help("a cut path must be a chain of mesh edges that starts at an interior vertex, does not repeat vertices and ends on the boundary")
    )]
    InvalidCutPath { reason: String },

    #[error("the cut chain does not join two boundary loops: {reason}")]
    #[diagnostic(
        code(knitd::mesh::seam),
        help("a `cut` chain is a list of vertex indices joined by mesh edges, from a vertex on one boundary loop through interior vertices to a vertex on another loop; or write `cut = \"auto\"`")
    )]
    InvalidSeam { reason: String },

    #[error("the garment is a closed surface with no boundary, so it cannot be knitted open")]
    #[diagnostic(
        code(knitd::mesh::closed_surface),
        help("a knitted garment needs at least one opening: remove the faces of an opening (a neck, a cuff) in a modelling tool")
    )]
    ClosedSurface,

    #[error("the garment has {loops} boundary loops but {chains} cut chain(s); {needed} needed to open it into one piece")]
    #[diagnostic(
        code(knitd::mesh::seam_count),
        help("give one chain per extra boundary loop (`cut = [[..], [..]]`), or write `cut = \"auto\"`")
    )]
    SeamCount {
        loops: usize,
        chains: usize,
        needed: usize,
    },
}
