//! Bodies in motion: the moving surface a garment is worn on (paper §3.1, §6.3).
//!
//! The inverse design simulates a garment on a body that moves through a motion (a half squat,
//! an arm raised sideways). Whatever the body comes from — a folder of OBJ frames with one
//! topology, or a built-in articulated body of capsule segments skinned by linear blending — the
//! simulator sees the same thing: a [`BodyTrack`], one triangle surface whose vertices move
//! through keyframes. Positions between keyframes are linear interpolations.
//!
//! This module is pure data: no files (mesh sequences are read in `design`), no clock.
//!
//! - [`builtin`]: the built-in bodies, articulated limbs of tapered capsule segments whose skin
//!   mesh is deformed by linear-blend skinning ([`limb`]), doing a half squat or a sideways arm
//!   raise;
//! - [`fit`]: a garment tube fitted around a built-in body in pose 0.

pub mod builtin;
pub mod fit;
pub mod limb;

use nalgebra::Vector3;

/// A body surface moving through keyframes: one topology, one set of positions per keyframe.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyTrack {
    /// Triangles of the body surface, counter-clockwise seen from outside (normals point away
    /// from the body), the same for every keyframe.
    pub triangles: Vec<[u32; 3]>,
    /// Vertex positions in millimetres, one vector per keyframe, each as long as the others.
    pub frames: Vec<Vec<Vector3<f64>>>,
    /// Time of each keyframe in seconds: the first is 0, strictly increasing.
    pub times: Vec<f64>,
}

/// Why a [`BodyTrack`] is not usable.
#[derive(Debug, Clone, PartialEq, thiserror::Error, miette::Diagnostic)]
pub enum BodyError {
    #[error("the body has no keyframes")]
    #[diagnostic(help(
        "give at least one pose (a mesh sequence folder with OBJ frames, or a built-in motion)"
    ))]
    NoFrames,
    #[error("body keyframe {frame} has {found} vertices where keyframe 0 has {expected}")]
    #[diagnostic(help("every frame of a body mesh sequence must have the same topology"))]
    VertexCount {
        frame: usize,
        expected: usize,
        found: usize,
    },
    #[error(
        "body triangle {triangle} names vertex {vertex}, but the body has {vertices} vertices"
    )]
    #[diagnostic(help("check the body mesh's face lines"))]
    BadIndex {
        triangle: usize,
        vertex: u32,
        vertices: usize,
    },
    #[error(
        "body keyframe times must start at 0 and increase strictly (keyframe {frame} at {time} s)"
    )]
    #[diagnostic(help("check the body's fps or keyframe times"))]
    Times { frame: usize, time: f64 },
    #[error("body keyframe {frame} has a non-finite coordinate at vertex {vertex}")]
    #[diagnostic(help("check the body mesh sequence for NaN or infinite coordinates"))]
    NonFinite { frame: usize, vertex: usize },
    #[error("a motion of {poses} poses: it needs 2 to {max}")]
    #[diagnostic(help("set `poses` in [elastic.body]; the paper's squat had 72"))]
    PoseCount { poses: usize, max: usize },
    #[error("a motion of {seconds} s: it needs a positive duration of at most {max} s")]
    #[diagnostic(help("set `duration_s` in [elastic.body], e.g. 2.0 for a half squat"))]
    Duration { seconds: f64, max: f64 },
    #[error("`{key}` = {degrees}°, outside 0° to 150°")]
    #[diagnostic(help(
        "joint angles are in degrees: a half squat is about 70° at the hip and 90° at the knee"
    ))]
    Angle { key: &'static str, degrees: f64 },
    #[error("the fitted garment's `{key}` = {value} is {reason}")]
    #[diagnostic(help("a fitted tube spans top_mm down to bottom_mm on the body's rest axis (the root joint at 0, the limb towards −z), with a positive edge_mm"))]
    FittedTube {
        key: &'static str,
        value: f64,
        reason: String,
    },
}

impl BodyTrack {
    /// Checks the invariants the simulator relies on.
    pub fn validate(&self) -> Result<(), BodyError> {
        let first = self.frames.first().ok_or(BodyError::NoFrames)?;
        if self.times.len() != self.frames.len() {
            return Err(BodyError::Times {
                frame: self.times.len().min(self.frames.len()),
                time: f64::NAN,
            });
        }
        let n = first.len();
        for (t, tri) in self.triangles.iter().enumerate() {
            if let Some(&v) = tri.iter().find(|&&v| v as usize >= n) {
                return Err(BodyError::BadIndex {
                    triangle: t,
                    vertex: v,
                    vertices: n,
                });
            }
        }
        for (f, frame) in self.frames.iter().enumerate() {
            if frame.len() != n {
                return Err(BodyError::VertexCount {
                    frame: f,
                    expected: n,
                    found: frame.len(),
                });
            }
            if let Some(v) = frame.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
                return Err(BodyError::NonFinite {
                    frame: f,
                    vertex: v,
                });
            }
        }
        for (f, &time) in self.times.iter().enumerate() {
            let ok = time.is_finite()
                && if f == 0 {
                    time == 0.0
                } else {
                    time > self.times[f - 1]
                };
            if !ok {
                return Err(BodyError::Times { frame: f, time });
            }
        }
        Ok(())
    }

    /// The length of the motion in seconds (0 for a body that does not move).
    pub fn duration(&self) -> f64 {
        self.times.last().copied().unwrap_or(0.0)
    }

    /// Vertex positions at time `t` (clamped to the motion), linearly interpolated between the
    /// two keyframes around it. The track must be valid.
    pub fn positions_at(&self, t: f64) -> Vec<Vector3<f64>> {
        let Some(last) = self.frames.len().checked_sub(1) else {
            return Vec::new();
        };
        if t <= 0.0 || last == 0 {
            return self.frames[0].clone();
        }
        if t >= self.times[last] {
            return self.frames[last].clone();
        }
        // The first keyframe after t; times increase strictly, so k ≥ 1.
        let k = self.times.partition_point(|&time| time <= t).clamp(1, last);
        let (t0, t1) = (self.times[k - 1], self.times[k]);
        let w = (t - t0) / (t1 - t0);
        self.frames[k - 1]
            .iter()
            .zip(&self.frames[k])
            .map(|(a, b)| a + (b - a) * w)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track() -> BodyTrack {
        BodyTrack {
            triangles: vec![[0, 1, 2]],
            frames: vec![
                vec![Vector3::zeros(), Vector3::x(), Vector3::y()],
                vec![
                    Vector3::new(0.0, 0.0, 2.0),
                    Vector3::new(1.0, 0.0, 2.0),
                    Vector3::new(0.0, 1.0, 2.0),
                ],
            ],
            times: vec![0.0, 0.5],
        }
    }

    #[test]
    fn interpolates_between_keyframes_and_clamps_outside() {
        let b = track();
        assert!(b.validate().is_ok());
        assert_eq!(b.positions_at(0.25)[0], Vector3::new(0.0, 0.0, 1.0));
        assert_eq!(b.positions_at(-1.0)[1], Vector3::x());
        assert_eq!(b.positions_at(9.0)[2], Vector3::new(0.0, 1.0, 2.0));
        assert_eq!(b.duration(), 0.5);
    }

    #[test]
    fn refuses_mismatched_frames_and_bad_times() {
        let mut b = track();
        b.frames[1].pop();
        assert!(matches!(
            b.validate(),
            Err(BodyError::VertexCount { frame: 1, .. })
        ));
        let mut b = track();
        b.times[1] = 0.0;
        assert!(matches!(
            b.validate(),
            Err(BodyError::Times { frame: 1, .. })
        ));
        let mut b = track();
        b.triangles[0][2] = 7;
        assert!(matches!(b.validate(), Err(BodyError::BadIndex { .. })));
    }
}
