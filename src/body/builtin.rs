//! The built-in bodies and motions: a leg doing a half squat and an arm raised sideways.
//!
//! Dimensions of an adult (docs/elastic.md and the team's cloth-simulation reference): thigh
//! about 78 mm in radius at the top tapering to 47 mm at the knee, calf up to 52 mm, ankle
//! 35 mm; upper arm 50 → 38 mm, forearm up to 42 mm, wrist 28 mm. Coordinates are mm with z
//! up, y forward (the way the body faces), x to the body's side (outward for the right limb).
//! The motion eases in and out (a smooth step in time) from the rest pose at pose 0 to the full
//! angles at the last pose.

use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

use super::limb::{Joint, Limb, Skin};
use super::{BodyError, BodyTrack};

/// Most poses a motion may have (the paper's longest had 72).
pub const MAX_POSES: usize = 1000;
/// Longest motion in seconds.
pub const MAX_DURATION_S: f64 = 600.0;

/// Spacing of the skin's rings along the limb (mm) and vertices per ring.
const SKIN_EDGE_MM: f64 = 10.0;
const SKIN_AROUND: usize = 48;

/// A built-in motion with its angles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "motion", rename_all = "kebab-case")]
pub enum Motion {
    /// A right leg: hip flexion (the thigh swings forward) and knee flexion (the shank back).
    LegSquat {
        hip_flexion_deg: f64,
        knee_flexion_deg: f64,
    },
    /// A right arm: shoulder abduction (the arm rises sideways) and elbow flexion (the forearm
    /// comes forward).
    ArmRaise {
        shoulder_abduction_deg: f64,
        elbow_flexion_deg: f64,
    },
}

/// Default angles of the built-in motions (degrees).
pub const HIP_FLEXION_DEG: f64 = 70.0;
pub const KNEE_FLEXION_DEG: f64 = 90.0;
pub const SHOULDER_ABDUCTION_DEG: f64 = 90.0;
pub const ELBOW_FLEXION_DEG: f64 = 90.0;

/// The default half squat: hip 70°, knee 90°.
pub const LEG_SQUAT: Motion = Motion::LegSquat {
    hip_flexion_deg: HIP_FLEXION_DEG,
    knee_flexion_deg: KNEE_FLEXION_DEG,
};
/// The default arm raise: shoulder 90°, elbow 90°.
pub const ARM_RAISE: Motion = Motion::ArmRaise {
    shoulder_abduction_deg: SHOULDER_ABDUCTION_DEG,
    elbow_flexion_deg: ELBOW_FLEXION_DEG,
};

/// A built-in body doing a built-in motion over `poses` poses in `duration_s` seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BuiltinBody {
    #[serde(flatten)]
    pub motion: Motion,
    pub poses: usize,
    pub duration_s: f64,
}

impl Motion {
    /// The motion's name as written in `design.toml`.
    pub fn name(&self) -> &'static str {
        match self {
            Motion::LegSquat { .. } => "leg-squat",
            Motion::ArmRaise { .. } => "arm-raise",
        }
    }

    /// The limb that does this motion.
    pub fn limb(&self) -> Limb {
        match self {
            Motion::LegSquat { .. } => leg(),
            Motion::ArmRaise { .. } => arm(),
        }
    }

    /// The full angles (degrees) and the names of the keys that set them.
    pub fn angles(&self) -> [(&'static str, f64); 2] {
        match *self {
            Motion::LegSquat {
                hip_flexion_deg,
                knee_flexion_deg,
            } => [
                ("hip_flexion_deg", hip_flexion_deg),
                ("knee_flexion_deg", knee_flexion_deg),
            ],
            Motion::ArmRaise {
                shoulder_abduction_deg,
                elbow_flexion_deg,
            } => [
                ("shoulder_abduction_deg", shoulder_abduction_deg),
                ("elbow_flexion_deg", elbow_flexion_deg),
            ],
        }
    }

    /// The joint rotations at fraction `s` (0 rest, 1 full) of the motion.
    pub fn rotations(&self, s: f64) -> Vec<UnitQuaternion<f64>> {
        let [(_, a), (_, b)] = self.angles();
        let (a, b) = (a.to_radians() * s, b.to_radians() * s);
        match self {
            // Rotating −z about +x by a positive angle turns it towards +y (forward).
            Motion::LegSquat { .. } => vec![
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), a),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -b),
            ],
            // Rotating −z about +y by a negative angle turns it towards +x (sideways); the
            // elbow then bends about the upper arm's own x axis, bringing the forearm forward.
            Motion::ArmRaise { .. } => vec![
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -a),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), b),
            ],
        }
    }
}

/// A right leg from the hip down: the root above the hip joint (z = 0) is the pelvis, the knee
/// is 430 mm below the hip, the ankle 410 mm below the knee.
fn leg() -> Limb {
    Limb {
        profile: vec![
            (80.0, 88.0),
            (0.0, 78.0),
            (-150.0, 70.0),
            (-430.0, 47.0),
            (-560.0, 52.0),
            (-840.0, 35.0),
            (-880.0, 34.0),
        ],
        joints: vec![
            Joint {
                z_mm: 0.0,
                blend_mm: 70.0,
            },
            Joint {
                z_mm: -430.0,
                blend_mm: 55.0,
            },
        ],
    }
}

/// A right arm from the shoulder down: the root above the shoulder joint (z = 0) is the
/// shoulder girdle, the elbow is 300 mm below, the wrist 260 mm below the elbow.
fn arm() -> Limb {
    Limb {
        profile: vec![
            (60.0, 56.0),
            (0.0, 50.0),
            (-120.0, 46.0),
            (-300.0, 38.0),
            (-380.0, 42.0),
            (-560.0, 28.0),
            (-600.0, 27.0),
        ],
        joints: vec![
            Joint {
                z_mm: 0.0,
                blend_mm: 55.0,
            },
            Joint {
                z_mm: -300.0,
                blend_mm: 40.0,
            },
        ],
    }
}

/// Ease in and out: the fraction of the motion done at time fraction `t`.
fn ease(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl BuiltinBody {
    /// Checks the counts and angles (every value comes from a design file).
    pub fn validate(&self) -> Result<(), BodyError> {
        if !(2..=MAX_POSES).contains(&self.poses) {
            return Err(BodyError::PoseCount {
                poses: self.poses,
                max: MAX_POSES,
            });
        }
        if !(self.duration_s.is_finite()
            && self.duration_s > 0.0
            && self.duration_s <= MAX_DURATION_S)
        {
            return Err(BodyError::Duration {
                seconds: self.duration_s,
                max: MAX_DURATION_S,
            });
        }
        for (key, deg) in self.motion.angles() {
            if !(deg.is_finite() && (0.0..=150.0).contains(&deg)) {
                return Err(BodyError::Angle { key, degrees: deg });
            }
        }
        Ok(())
    }

    /// The limb's skin at rest with its skinning weights.
    pub fn skin(&self) -> Skin {
        self.motion.limb().skin(SKIN_EDGE_MM, SKIN_AROUND)
    }

    /// The body through the motion: the skinned mesh at every pose.
    pub fn track(&self) -> Result<BodyTrack, BodyError> {
        self.validate()?;
        let limb = self.motion.limb();
        let skin = limb.skin(SKIN_EDGE_MM, SKIN_AROUND);
        let last = (self.poses - 1) as f64;
        let mut times_s = Vec::with_capacity(self.poses);
        let mut frames_mm = Vec::with_capacity(self.poses);
        for k in 0..self.poses {
            let t = k as f64 / last;
            let transforms = limb.bone_transforms(&self.motion.rotations(ease(t)));
            times_s.push(self.duration_s * t);
            frames_mm.push(skin.deform(&transforms));
        }
        Ok(BodyTrack {
            triangles: skin.rest.triangles.clone(),
            times: times_s,
            frames: frames_mm,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn the_squat_bends_hip_and_knee_to_the_given_angles() {
        let body = BuiltinBody {
            motion: LEG_SQUAT,
            poses: 9,
            duration_s: 2.0,
        };
        let track = body.track().expect("valid");
        assert_eq!(track.frames.len(), 9);
        assert_eq!(track.times[8], 2.0);
        let limb = LEG_SQUAT.limb();
        let t = limb.bone_transforms(&LEG_SQUAT.rotations(1.0));
        let hip = t[1] * Point3::new(0.0, 0.0, 0.0);
        let knee = t[1] * Point3::new(0.0, 0.0, -430.0);
        let ankle = t[2] * Point3::new(0.0, 0.0, -840.0);
        let thigh = (knee - hip).normalize();
        let shank = (ankle - knee).normalize();
        // Hip flexion: the angle between the thigh and straight down, the thigh forward.
        assert!((thigh.angle(&-Vector3::z()).to_degrees() - 70.0).abs() < 1e-9);
        assert!(thigh.y > 0.0);
        // Knee flexion: the angle between thigh and shank.
        assert!((thigh.angle(&shank).to_degrees() - 90.0).abs() < 1e-9);
        // Pose 0 is the rest pose.
        for (a, b) in track.frames[0].iter().zip(&body.skin().rest.positions) {
            assert!((a - b).norm() < 1e-9);
        }
    }

    #[test]
    fn the_arm_rises_sideways_and_bends_forward() {
        let limb = ARM_RAISE.limb();
        let t = limb.bone_transforms(&ARM_RAISE.rotations(1.0));
        let elbow = t[1] * Point3::new(0.0, 0.0, -300.0);
        let wrist = t[2] * Point3::new(0.0, 0.0, -560.0);
        let upper = elbow.coords.normalize();
        assert!((upper - Vector3::x()).norm() < 1e-9, "{upper}");
        let fore = (wrist - elbow).normalize();
        assert!((fore - Vector3::y()).norm() < 1e-9, "{fore}");
    }

    #[test]
    fn bad_counts_and_angles_are_refused() {
        for body in [
            BuiltinBody {
                motion: LEG_SQUAT,
                poses: 1,
                duration_s: 1.0,
            },
            BuiltinBody {
                motion: LEG_SQUAT,
                poses: 5000,
                duration_s: 1.0,
            },
            BuiltinBody {
                motion: ARM_RAISE,
                poses: 5,
                duration_s: f64::NAN,
            },
            BuiltinBody {
                motion: Motion::ArmRaise {
                    shoulder_abduction_deg: 400.0,
                    elbow_flexion_deg: 0.0,
                },
                poses: 5,
                duration_s: 1.0,
            },
        ] {
            assert!(body.track().is_err(), "{body:?}");
        }
    }
}
