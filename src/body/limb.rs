//! An articulated limb: a chain of tapered capsule segments along a straight rest axis, joined
//! at joints, with a skin mesh deformed by linear-blend skinning (LBS).
//!
//! The rest pose is straight along −z (a leg standing, an arm hanging). Each segment between two
//! radius control points is a tapered capsule (a round cone); the skin is their envelope, a
//! surface of revolution sampled in rings. Bones are the parts between joints: bone 0 above the
//! first joint (the root: pelvis, shoulder girdle) never moves; bone k + 1 hangs below joint k.
//! A skin vertex at rest height z is weighted over the bones with a smooth step of half-width
//! `blend_mm` across each joint, so a bend is a smooth fold rather than the crease two rigid
//! capsules would make (which would show up as a stress spike in the simulation).

use std::f64::consts::TAU;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::mesh::TriMesh;

/// A joint of a limb, on the rest axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Joint {
    /// Height of the joint centre on the rest axis (mm).
    pub z_mm: f64,
    /// Half-width of the skinning blend across the joint (mm).
    pub blend_mm: f64,
}

/// A limb: a radius profile along the rest axis and its joints.
#[derive(Debug, Clone, PartialEq)]
pub struct Limb {
    /// Radius control points `(z, radius)` in mm, from the top (largest z) down; the skin spans
    /// from the first to the last.
    pub profile: Vec<(f64, f64)>,
    /// Joints from the root down.
    pub joints: Vec<Joint>,
}

/// A tapered capsule (round cone) between two points, for people and pictures: the skin is the
/// envelope of these.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
    pub radius_a_mm: f64,
    pub radius_b_mm: f64,
}

/// The skin of a limb at rest, with the LBS weights of every vertex.
#[derive(Debug, Clone, PartialEq)]
pub struct Skin {
    pub rest: TriMesh,
    /// Per vertex, the weight of each bone (joints + 1 entries, summing to 1).
    pub weights: Vec<Vec<f64>>,
}

/// C¹ smooth step from 0 (t ≤ 0) to 1 (t ≥ 1).
fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl Limb {
    /// The skin radius at rest height `z` (linear between control points, clamped at the ends).
    pub fn radius_at(&self, z: f64) -> f64 {
        let p = &self.profile;
        if p.is_empty() {
            return 0.0;
        }
        if z >= p[0].0 {
            return p[0].1;
        }
        for w in p.windows(2) {
            let ((z0, r0), (z1, r1)) = (w[0], w[1]);
            if z <= z0 && z >= z1 {
                let t = if z0 > z1 { (z0 - z) / (z0 - z1) } else { 0.0 };
                return r0 + (r1 - r0) * t;
            }
        }
        p[p.len() - 1].1
    }

    /// Top and bottom of the skin on the rest axis.
    pub fn extent(&self) -> (f64, f64) {
        match (self.profile.first(), self.profile.last()) {
            (Some(top), Some(bottom)) => (top.0, bottom.0),
            _ => (0.0, 0.0),
        }
    }

    /// Number of bones (the root plus one per joint).
    pub fn bones(&self) -> usize {
        self.joints.len() + 1
    }

    /// The LBS weights of a point at rest height `z`.
    pub fn weights_at(&self, z: f64) -> Vec<f64> {
        // c[j]: how much of the point has passed below joint j (1 well below it).
        let below: Vec<f64> = self
            .joints
            .iter()
            .map(|j| smoothstep((j.z_mm + j.blend_mm - z) / (2.0 * j.blend_mm)))
            .collect();
        let mut weights = Vec::with_capacity(self.bones());
        for k in 0..self.bones() {
            let upper = if k == 0 { 1.0 } else { below[k - 1] };
            let lower = below.get(k).copied().unwrap_or(0.0);
            weights.push((upper - lower).max(0.0));
        }
        let sum: f64 = weights.iter().sum();
        if sum > 0.0 {
            weights.iter_mut().for_each(|w| *w /= sum);
        }
        weights
    }

    /// The world transform of every bone for the joint rotations `rotations` (one per joint, in
    /// the frame of the bone above it, about the joint centre).
    pub fn bone_transforms(&self, rotations: &[UnitQuaternion<f64>]) -> Vec<Isometry3<f64>> {
        let mut transforms = vec![Isometry3::identity()];
        for (j, joint) in self.joints.iter().enumerate() {
            let rotation = rotations.get(j).copied().unwrap_or_default();
            let centre = Vector3::new(0.0, 0.0, joint.z_mm);
            let about_joint = Translation3::from(centre)
                * Isometry3::from_parts(Translation3::identity(), rotation)
                * Translation3::from(-centre);
            let parent = transforms[j];
            transforms.push(parent * about_joint);
        }
        transforms
    }

    /// The capsule segments of the limb posed by `transforms` (from [`Limb::bone_transforms`]):
    /// one per pair of consecutive control points, moved with the bone of its midpoint.
    pub fn capsules(&self, transforms: &[Isometry3<f64>]) -> Vec<Capsule> {
        self.profile
            .windows(2)
            .map(|w| {
                let ((z0, r0), (z1, r1)) = (w[0], w[1]);
                let mid = 0.5 * (z0 + z1);
                let bone = self.joints.iter().filter(|j| j.z_mm > mid).count();
                let t = transforms.get(bone).copied().unwrap_or_default();
                Capsule {
                    a: (t * Point3::new(0.0, 0.0, z0)).coords,
                    b: (t * Point3::new(0.0, 0.0, z1)).coords,
                    radius_a_mm: r0,
                    radius_b_mm: r1,
                }
            })
            .collect()
    }

    /// The skin at rest: rings about `edge_mm` apart along the axis, `around` vertices per ring,
    /// triangles counter-clockwise seen from outside. An open tube (the ends are far from any
    /// garment).
    pub fn skin(&self, edge_mm: f64, around: usize) -> Skin {
        let (top, bottom) = self.extent();
        let rings = rings_between(top, bottom, edge_mm);
        let mesh = revolve(&rings, around, |z| self.radius_at(z));
        let weights = mesh
            .positions
            .iter()
            .map(|p| self.weights_at(p.z))
            .collect();
        Skin {
            rest: mesh,
            weights,
        }
    }
}

impl Skin {
    /// The skin's vertex positions under the bone transforms (linear-blend skinning).
    pub fn deform(&self, transforms: &[Isometry3<f64>]) -> Vec<Vector3<f64>> {
        self.rest
            .positions
            .iter()
            .zip(&self.weights)
            .map(|(p, w)| {
                let point = Point3::from(*p);
                w.iter()
                    .zip(transforms)
                    .filter(|(w, _)| **w > 0.0)
                    .map(|(w, t)| (t * point).coords * *w)
                    .sum()
            })
            .collect()
    }
}

/// Heights from `top` down to `bottom` (both included), spaced at most about `edge_mm`.
pub fn rings_between(top: f64, bottom: f64, edge_mm: f64) -> Vec<f64> {
    let span = (top - bottom).abs();
    let n = ((span / edge_mm).ceil() as usize).max(1);
    (0..=n)
        .map(|j| top + (bottom - top) * j as f64 / n as f64)
        .collect()
}

/// A surface of revolution about the z axis: one ring per height in `rings` (top first),
/// `around` vertices per ring, radius `radius(z)`. Triangles face outward.
pub fn revolve(rings: &[f64], around: usize, radius: impl Fn(f64) -> f64) -> TriMesh {
    let mut positions = Vec::with_capacity(rings.len() * around);
    for &z in rings {
        let r = radius(z);
        for i in 0..around {
            let (s, c) = (TAU * i as f64 / around as f64).sin_cos();
            positions.push(Vector3::new(r * c, r * s, z));
        }
    }
    let mut triangles = Vec::with_capacity(2 * around * rings.len().saturating_sub(1));
    let at = |i: usize, j: usize| (j * around + i % around) as u32;
    for j in 0..rings.len().saturating_sub(1) {
        for i in 0..around {
            // Rings go down (z decreasing) and angles counter-clockwise seen from +z: this
            // corner order makes the normal point away from the axis.
            triangles.push([at(i, j), at(i + 1, j + 1), at(i + 1, j)]);
            triangles.push([at(i, j), at(i, j + 1), at(i + 1, j + 1)]);
        }
    }
    TriMesh::new(positions, triangles)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two_joint_limb() -> Limb {
        Limb {
            profile: vec![(50.0, 60.0), (0.0, 55.0), (-400.0, 45.0), (-800.0, 35.0)],
            joints: vec![
                Joint {
                    z_mm: 0.0,
                    blend_mm: 40.0,
                },
                Joint {
                    z_mm: -400.0,
                    blend_mm: 40.0,
                },
            ],
        }
    }

    #[test]
    fn weights_blend_smoothly_and_sum_to_one() {
        let limb = two_joint_limb();
        assert_eq!(limb.weights_at(45.0), vec![1.0, 0.0, 0.0]);
        assert_eq!(limb.weights_at(-200.0), vec![0.0, 1.0, 0.0]);
        assert_eq!(limb.weights_at(-700.0), vec![0.0, 0.0, 1.0]);
        let at_knee = limb.weights_at(-400.0);
        assert!((at_knee[1] - 0.5).abs() < 1e-12 && (at_knee[2] - 0.5).abs() < 1e-12);
        let mut last = limb.weights_at(60.0);
        for k in 1..200 {
            let w = limb.weights_at(60.0 - k as f64 * 4.5);
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            // Small height steps change the weights a little: no jump anywhere.
            for (a, b) in w.iter().zip(&last) {
                assert!((a - b).abs() < 0.1, "jump at step {k}");
            }
            last = w;
        }
    }

    #[test]
    fn the_skin_faces_outward_and_follows_the_radius() {
        let limb = two_joint_limb();
        let skin = limb.skin(10.0, 32);
        let report = crate::mesh::check_topology(&skin.rest).expect("clean");
        assert_eq!((report.boundary_loops, report.genus), (2, 0));
        for t in 0..skin.rest.triangle_count() {
            let [a, b, c] = skin.rest.corners(t);
            let n = (b - a).cross(&(c - a));
            let centre = (a + b + c) / 3.0;
            assert!(
                n.dot(&Vector3::new(centre.x, centre.y, 0.0)) > 0.0,
                "face {t}"
            );
        }
        for p in &skin.rest.positions {
            let r = (p.x * p.x + p.y * p.y).sqrt();
            assert!((r - limb.radius_at(p.z)).abs() < 1e-9);
        }
    }

    #[test]
    fn a_bent_joint_moves_the_lower_bone_rigidly_and_the_root_not_at_all() {
        let limb = two_joint_limb();
        let skin = limb.skin(10.0, 32);
        let knee = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -90f64.to_radians());
        let t = limb.bone_transforms(&[UnitQuaternion::identity(), knee]);
        let posed = skin.deform(&t);
        for (rest, now) in skin.rest.positions.iter().zip(&posed) {
            if rest.z > 40.0 || (rest.z < -40.0 && rest.z > -360.0) {
                assert!((rest - now).norm() < 1e-9, "above the knee blend: unmoved");
            }
            if rest.z < -440.0 {
                // Rigidly rotated about the knee centre: the distance to it is kept.
                let knee_centre = Vector3::new(0.0, 0.0, -400.0);
                assert!(((rest - knee_centre).norm() - (now - knee_centre).norm()).abs() < 1e-9);
            }
        }
        // The ankle point on the axis goes backwards (−y) by the shank length.
        let ankle = t[2] * Point3::new(0.0, 0.0, -800.0);
        assert!((ankle.coords - Vector3::new(0.0, -400.0, -400.0)).norm() < 1e-9);
        let caps = limb.capsules(&t);
        assert_eq!(caps.len(), 3);
        assert!((caps[2].b - ankle.coords).norm() < 1e-9);
    }
}
