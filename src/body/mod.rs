//! The body the garment is worn on and its motion (paper §3.1: the human body H under a
//! prescribed motion), as the cloth simulation takes it: a [`BodyTrack`].
//!
//! - [`builtin`]: articulated limbs of tapered capsule segments with linear-blend skinning of a
//!   skin mesh ([`limb`]) doing a half squat or a sideways arm raise;
//! - [`fit`]: a garment tube fitted around a built-in body in pose 0;
//! - a mesh sequence (a folder of OBJ frames) is read by `design` (the IO edge) into the same
//!   [`BodyTrack`].

pub mod builtin;
pub mod fit;
pub mod limb;

use nalgebra::Vector3;

/// A body surface moving through a motion: one triangle mesh topology, one vertex-position frame
/// per pose.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyTrack {
    /// The body's triangles (shared by every frame), counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// Time of each pose in seconds, increasing, starting at 0.
    pub times_s: Vec<f64>,
    /// Vertex positions (mm) of each pose.
    pub frames_mm: Vec<Vec<Vector3<f64>>>,
}

/// Errors of the body and motion inputs.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum BodyError {
    #[error("a motion of {poses} poses: it needs 2 to {max}")]
    #[diagnostic(help("set `poses` in [elastic.body]; the paper's squat had 72"))]
    PoseCount { poses: usize, max: usize },

    #[error("a motion of {seconds} s: it needs a positive duration of at most {max} s")]
    #[diagnostic(help("set `duration_s` in [elastic.body], e.g. 2.0 for a half squat"))]
    Duration { seconds: f64, max: f64 },

    #[error("`{key}` = {degrees}°, outside 0° to 150°")]
    #[diagnostic(help("joint angles are in degrees: a half squat is about 70° at the hip and 90° at the knee"))]
    Angle { key: &'static str, degrees: f64 },

    #[error("the fitted garment's `{key}` = {value} is {reason}")]
    #[diagnostic(help("a fitted tube spans top_mm down to bottom_mm on the body's rest axis (the root joint at 0, the limb towards −z), with a positive edge_mm"))]
    FittedTube {
        key: &'static str,
        value: f64,
        reason: String,
    },
}
