//! A garment fitted around a built-in body in pose 0: a tube over part of the limb, offset from
//! the skin by the contact thickness plus the ease (`[garment] shape = "fitted"`).

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

use super::builtin::BuiltinBody;
use super::limb::{revolve, rings_between};
use super::BodyError;
use crate::mesh::TriMesh;

/// Largest fitted garment (triangles): the simulator's and the stitch stages' budget.
pub const MAX_FITTED_TRIANGLES: f64 = 400_000.0;

/// `[garment] shape = "fitted"`: the part of the limb between two heights of its rest axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FittedTube {
    /// Top of the tube on the body's rest axis (mm; the root joint is at 0, the limb hangs
    /// towards −z).
    pub top_mm: f64,
    /// Bottom of the tube (mm, below `top_mm`).
    pub bottom_mm: f64,
    /// Target edge length of the garment mesh (mm).
    pub edge_mm: f64,
}

impl FittedTube {
    /// The tube around `body` at rest, `offset_mm` outside the skin (contact thickness + ease).
    /// Two boundary loops (top and bottom), triangles facing outward.
    pub fn build(&self, body: &BuiltinBody, offset_mm: f64) -> Result<TriMesh, BodyError> {
        let limb = body.motion.limb();
        let (top, bottom) = limb.extent();
        let bad = |key: &'static str, value: f64, reason: String| BodyError::FittedTube {
            key,
            value,
            reason,
        };
        if !(self.edge_mm.is_finite() && self.edge_mm > 0.0) {
            return Err(bad("edge_mm", self.edge_mm, "not a positive length".into()));
        }
        for (key, value) in [("top_mm", self.top_mm), ("bottom_mm", self.bottom_mm)] {
            if !(value.is_finite() && value <= top && value >= bottom) {
                return Err(bad(
                    key,
                    value,
                    format!(
                        "outside the {} body, which spans {bottom} to {top} mm",
                        body.motion.name()
                    ),
                ));
            }
        }
        if self.bottom_mm >= self.top_mm {
            return Err(bad(
                "bottom_mm",
                self.bottom_mm,
                format!("not below top_mm = {}", self.top_mm),
            ));
        }
        // A negative offset (a negative ease beyond the contact thickness) knits the tube
        // smaller than the limb, so that it is stretched onto it and presses on the skin; it
        // may shrink the girth by at most half.
        let narrowest = limb
            .profile
            .iter()
            .map(|&(_, r)| r)
            .fold(f64::INFINITY, f64::min);
        if !(offset_mm.is_finite() && offset_mm >= -0.5 * narrowest) {
            return Err(bad(
                "offset",
                offset_mm,
                format!(
                    "not a number or below -{:.1} mm, half the narrowest radius of the limb (contact thickness plus ease)",
                    0.5 * narrowest
                ),
            ));
        }
        let radius = |z: f64| limb.radius_at(z) + offset_mm;
        let widest = limb
            .profile
            .iter()
            .map(|&(_, r)| r + offset_mm)
            .fold(0.0, f64::max);
        let around = ((TAU * widest / self.edge_mm).round() as usize).max(8);
        let estimate = 2.0 * around as f64 * ((self.top_mm - self.bottom_mm) / self.edge_mm + 1.0);
        if estimate > MAX_FITTED_TRIANGLES {
            return Err(bad(
                "edge_mm",
                self.edge_mm,
                format!("gives about {estimate:.0} triangles, more than {MAX_FITTED_TRIANGLES:.0}"),
            ));
        }
        let rings = rings_between(self.top_mm, self.bottom_mm, self.edge_mm);
        Ok(revolve(&rings, around, radius))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::builtin::LEG_SQUAT;

    #[test]
    fn the_tube_sits_outside_the_skin_by_the_offset() {
        let body = BuiltinBody {
            motion: LEG_SQUAT,
            poses: 3,
            duration_s: 1.0,
        };
        let tube = FittedTube {
            top_mm: -20.0,
            bottom_mm: -800.0,
            edge_mm: 12.0,
        };
        let mesh = tube.build(&body, 3.0).expect("valid");
        let limb = LEG_SQUAT.limb();
        for p in &mesh.positions {
            let r = (p.x * p.x + p.y * p.y).sqrt();
            assert!((r - limb.radius_at(p.z) - 3.0).abs() < 1e-9);
            assert!(p.z <= -20.0 + 1e-9 && p.z >= -800.0 - 1e-9);
        }
        let report = crate::mesh::check_topology(&mesh).expect("clean");
        assert_eq!((report.boundary_loops, report.genus), (2, 0));
        for bad in [
            FittedTube {
                top_mm: 500.0,
                ..tube
            },
            FittedTube {
                bottom_mm: 0.0,
                ..tube
            },
            FittedTube {
                edge_mm: 0.0,
                ..tube
            },
            FittedTube {
                edge_mm: 0.01,
                ..tube
            },
        ] {
            assert!(bad.build(&body, 3.0).is_err(), "{bad:?}");
        }
        assert!(tube.build(&body, -1.0).is_ok());
        assert!(tube.build(&body, -30.0).is_err());
    }
}
