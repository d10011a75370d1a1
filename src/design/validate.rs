//! Checks on a parsed design that need the garment: sizes, source, material, targets.

use std::path::Path;

use nalgebra::Vector3;

use super::error::DesignError;
use super::garment::invalid;
use super::material::MaterialSpec;
use super::CompensateOptions;
use super::FieldSource;
use super::{KnittingSettings, MachineSettings};
use crate::mesh::TriMesh;

/// Finer than any knitting machine's stitch.
const MIN_STITCH_MM: f64 = 0.2;
/// More stitches than any garment has (the paper's leggings: 1.8 million).
const MAX_STITCHES: f64 = 20.0e6;
/// Fewest stitches across the garment's extent that still make a shape.
const MIN_STITCHES_ACROSS: f64 = 4.0;

fn extent(mesh: &TriMesh) -> f64 {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in &mesh.positions {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (hi - lo).norm()
}

pub(super) fn stitch_sizes(
    path: &Path,
    mesh: &TriMesh,
    k: &KnittingSettings,
) -> Result<(), DesignError> {
    let diagonal = extent(mesh);
    for (key, value) in [
        ("knitting.stitch_width_mm", k.stitch_width_mm),
        ("knitting.stitch_height_mm", k.stitch_height_mm),
    ] {
        if !value.is_finite() || value <= 0.0 {
            return Err(invalid(
                path,
                key,
                &format!("{value}, not a positive size"),
                "stitch sizes are in millimetres, e.g. 3.0 × 2.0 for a standard-gauge Brother",
            ));
        }
        if value < MIN_STITCH_MM {
            return Err(invalid(
                path,
                key,
                &format!("{value} mm, finer than any knitting machine"),
                "sizes are in millimetres: a 14-gauge V-bed knits about 1.8 × 1.3 mm stitches",
            ));
        }
        if value * MIN_STITCHES_ACROSS > diagonal {
            return Err(invalid(
                path,
                key,
                &format!("{value} mm, too large for a garment of {diagonal:.1} mm across"),
                "the garment mesh is in millimetres; check its units or the stitch size",
            ));
        }
    }
    let stitches = mesh.area() / (k.stitch_width_mm * k.stitch_height_mm);
    if stitches > MAX_STITCHES {
        return Err(invalid(path, "knitting", &format!("a stitch size that gives about {stitches:.0} stitches"), "the garment mesh is in millimetres; check its units (a mesh in micrometres is 1000× too large)"));
    }
    Ok(())
}

pub(super) fn source_on_surface(
    path: &Path,
    mesh: &TriMesh,
    source: &FieldSource,
) -> Result<(), DesignError> {
    let off = |detail: String| DesignError::SourceOffSurface {
        path: path.to_path_buf(),
        detail,
    };
    match source {
        FieldSource::Boundary => Ok(()),
        FieldSource::Vertices(indices) => {
            if indices.is_empty() {
                return Err(off("`vertices` is empty".into()));
            }
            match indices.iter().find(|&&v| v as usize >= mesh.vertex_count()) {
                Some(v) => Err(off(format!(
                    "vertex {v} does not exist (the mesh has {} vertices)",
                    mesh.vertex_count()
                ))),
                None => Ok(()),
            }
        }
        FieldSource::Plane { point, normal } => {
            // FieldSource refuses a zero normal when it is parsed.
            let n = normal.normalize();
            let p = *point;
            let (lo, hi) =
                mesh.positions
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                        let d = (x - p).dot(&n);
                        (lo.min(d), hi.max(d))
                    });
            if lo > 0.0 || hi < 0.0 {
                Err(off(format!(
                    "the plane misses the garment (it lies {:.1} mm away)",
                    lo.max(-hi)
                )))
            } else {
                Ok(())
            }
        }
        FieldSource::Point(point) => {
            let p = *point;
            let nearest = mesh
                .positions
                .iter()
                .map(|x| (x - p).norm())
                .fold(f64::INFINITY, f64::min);
            let tolerance = 0.05 * extent(mesh);
            if nearest > tolerance {
                Err(off(format!("the point is {nearest:.1} mm from the garment (at most {tolerance:.1} mm allowed)")))
            } else {
                Ok(())
            }
        }
    }
}

pub(super) fn material(
    path: &Path,
    mesh: &TriMesh,
    spec: &MaterialSpec,
) -> Result<(), DesignError> {
    spec.levels(mesh).map(|_| ()).map_err(|e| {
        use miette::Diagnostic as _;
        let help = e.help().map(|h| h.to_string()).unwrap_or_default();
        invalid(path, "material", &e.to_string(), &help)
    })
}

/// `[compensation]`: the limits live with the solver (`CompensateOptions::validate`).
pub(super) fn compensation(path: &Path, options: &CompensateOptions) -> Result<(), DesignError> {
    let help =
        "remove the key to use its default, which suits garments of every size (docs/patterns.md)";
    options
        .validate()
        .map_err(|e| invalid(path, &format!("compensation.{}", e.key), &e.problem, help))
}

pub(super) fn targets(path: &Path, machine: &MachineSettings) -> Result<(), DesignError> {
    if machine.targets.is_empty() {
        return Err(invalid(
            path,
            "machine.targets",
            "empty",
            "list at least one of \"kh868\", \"knitout\", \"shima-dat\"",
        ));
    }
    for (i, t) in machine.targets.iter().enumerate() {
        if machine.targets[..i].contains(t) {
            return Err(invalid(
                path,
                "machine.targets",
                &format!("listing {t:?} twice"),
                "name each target once",
            ));
        }
    }
    Ok(())
}
