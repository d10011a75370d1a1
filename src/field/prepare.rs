//! Preparing the field for wale curves: compute F, and while closed isocurves remain, cut the
//! surface from the extremum inside them to the boundary and compute again (paper §4.1).

use super::check::{straight_line_check, StraightLineCheck};
use super::isocurves::{closing_extrema, shortest_path_to_boundary};
use super::{distance_from, FieldError, FieldSource, FieldStats, ResolvedSource};
use crate::mesh::{cut_along_path, Adjacency, TriMesh};

/// At most this many cuts: each removes one extremum, so a garment needing more is noise.
pub const MAX_CUTS: usize = 64;

/// One cut made to open closed isocurves.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CutReport {
    /// The interior extremum the cut starts from (index in the mesh before this cut, which is
    /// also its index in the final mesh: cutting only appends vertices).
    pub extremum: u32,
    /// F at the extremum (mm).
    pub value_mm: f64,
    /// The level below which isocurves around it were already open (mm).
    pub escape_mm: f64,
    /// The cut path, from the extremum to the boundary (vertex indices before the cut).
    pub path: Vec<u32>,
    /// Length of the cut (mm).
    pub length_mm: f64,
}

/// The cut garment and its field, ready for wale curves.
#[derive(Debug, Clone, PartialEq)]
pub struct PreparedField {
    /// The garment after all cuts (the input when no cut was needed).
    pub mesh: TriMesh,
    /// F per vertex of `mesh` (mm); signed for a plane source.
    pub distance: Vec<f64>,
    /// The cuts made, in order.
    pub cuts: Vec<CutReport>,
    /// For each vertex of `mesh`, the input vertex it comes from.
    pub origin: Vec<u32>,
    /// Whether `distance` is signed.
    pub signed: bool,
    /// The source as resolved on `mesh` (after the cuts): what a field on a deformed copy of
    /// `mesh` (same connectivity, e.g. the inverse geometry) is computed from.
    pub source: ResolvedSource,
    /// How the last field computation went.
    pub stats: FieldStats,
    /// The final field against the straight-line lower bound.
    pub check: StraightLineCheck,
}

/// The field's part of `report.json`: how the final field was computed and what it knows of its
/// own accuracy.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FieldReport {
    /// Windows, merges, pseudo-sources and repairs of the last computation.
    #[serde(flatten)]
    pub stats: FieldStats,
    /// |F| against the straight-line lower bound (must show no vertex below it).
    pub straight_line: StraightLineCheck,
}

impl PreparedField {
    pub fn report(&self) -> FieldReport {
        FieldReport {
            stats: self.stats,
            straight_line: self.check,
        }
    }
}

/// Computes the geodesic field of `source` on `mesh` and cuts the mesh until no wale curve (an
/// isocurve at a multiple of `stitch_width_mm`) is closed. The source is resolved once, on the
/// input mesh: the slits of the cuts become boundary but not source.
pub fn prepare_field(
    mesh: &TriMesh,
    source: &FieldSource,
    stitch_width_mm: f64,
) -> Result<PreparedField, FieldError> {
    if !(stitch_width_mm.is_finite() && stitch_width_mm > 0.0) {
        return Err(FieldError::InvalidStitchWidth {
            value: stitch_width_mm,
        });
    }
    let signed = source.is_signed();
    let mut adjacency = Adjacency::new(mesh)?;
    let resolved = source.resolve(mesh, &adjacency)?;
    let mut current = mesh.clone();
    let mut origin: Vec<u32> = (0..mesh.vertex_count() as u32).collect();
    let mut cuts = Vec::new();
    loop {
        let on_mesh = if cuts.is_empty() {
            resolved.clone()
        } else {
            resolved.remap(&origin, &adjacency)
        };
        let field = distance_from(&current, &adjacency, on_mesh.clone(), signed)?;
        let boundary = adjacency.boundary_vertices(current.vertex_count());
        let extrema = closing_extrema(&adjacency, &field.distance, &boundary, stitch_width_mm);
        let Some(top) = extrema.first().copied() else {
            let check = straight_line_check(&current, &on_mesh, &field.distance);
            return Ok(PreparedField {
                mesh: current,
                distance: field.distance,
                cuts,
                origin,
                signed,
                source: on_mesh,
                stats: field.stats,
                check,
            });
        };
        if cuts.len() >= MAX_CUTS {
            return Err(FieldError::TooManyCuts {
                cuts: cuts.len(),
                vertex: top.vertex,
            });
        }
        let Some(path) = shortest_path_to_boundary(&current, &adjacency, &boundary, top.vertex)
        else {
            return Err(FieldError::TooManyCuts {
                cuts: cuts.len(),
                vertex: top.vertex,
            });
        };
        let length_mm = path
            .windows(2)
            .map(|p| (current.positions[p[1] as usize] - current.positions[p[0] as usize]).norm())
            .sum();
        let cut = cut_along_path(&current, &adjacency, &path)?;
        origin = cut.origin.iter().map(|&o| origin[o as usize]).collect();
        current = cut.mesh;
        adjacency = Adjacency::new(&current)?;
        tracing::debug!(
            vertex = top.vertex,
            value_mm = top.value,
            length_mm,
            "cut to open closed isocurves"
        );
        cuts.push(CutReport {
            extremum: top.vertex,
            value_mm: top.value,
            escape_mm: top.escape,
            path,
            length_mm,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::super::isocurves::closed_isocurve_count;
    use super::*;
    use crate::mesh::check_topology;
    use crate::mesh::shapes::{Hemisphere, Sheet, TriplePeak};
    use nalgebra::Vector3;

    fn closed_wales(mesh: &TriMesh, f: &[f64], stitch_width: f64) -> usize {
        let adj = Adjacency::new(mesh).expect("manifold");
        let top = f.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut closed = 0;
        let mut k = 1.0;
        while k * stitch_width <= top {
            closed += closed_isocurve_count(&adj, f, k * stitch_width);
            closed += closed_isocurve_count(&adj, f, -k * stitch_width);
            k += 1.0;
        }
        closed
    }

    #[test]
    fn triple_peak_from_a_point_needs_cuts() {
        let mesh = TriplePeak::default().build().expect("valid");
        let source = FieldSource::Point(Vector3::new(-100.0, -100.0, 0.0));
        let before = super::super::compute_distance(&mesh, &source).expect("field");
        assert!(
            closed_wales(&mesh, &before.distance, 3.0) > 0,
            "no closed wale to fix"
        );

        let prepared = prepare_field(&mesh, &source, 3.0).expect("prepared");
        for cut in &prepared.cuts {
            eprintln!(
                "cut from vertex {} (F {:.1} mm, escape {:.1} mm), {} edges, {:.1} mm",
                cut.extremum,
                cut.value_mm,
                cut.escape_mm,
                cut.path.len() - 1,
                cut.length_mm
            );
        }
        assert!(!prepared.cuts.is_empty());
        assert!(prepared.cuts.len() <= 3, "{} cuts", prepared.cuts.len());
        assert_eq!(closed_wales(&prepared.mesh, &prepared.distance, 3.0), 0);
        assert!(check_topology(&prepared.mesh).expect("clean").is_disk());
        assert_eq!(prepared.origin.len(), prepared.mesh.vertex_count());
        // Deterministic.
        assert_eq!(
            prepare_field(&mesh, &source, 3.0).expect("prepared"),
            prepared
        );
    }

    #[test]
    fn hemisphere_from_its_boundary_is_cut_once() {
        let mesh = Hemisphere::default().build().expect("valid");
        let prepared = prepare_field(&mesh, &FieldSource::Boundary, 3.0).expect("prepared");
        assert_eq!(prepared.cuts.len(), 1);
        assert_eq!(prepared.cuts[0].extremum, 0, "the pole");
        assert_eq!(closed_wales(&prepared.mesh, &prepared.distance, 3.0), 0);
        // The slit is not a source: the pole keeps its distance πr/2.
        let pole = prepared.distance[0];
        assert!(
            (pole - 0.5 * std::f64::consts::PI * 100.0).abs() < 0.5,
            "{pole}"
        );
    }

    #[test]
    fn flat_sheet_needs_no_cut() {
        let mesh = Sheet::default().build().expect("valid");
        let source = FieldSource::Point(Vector3::new(0.0, 75.0, 0.0));
        let prepared = prepare_field(&mesh, &source, 3.0).expect("prepared");
        assert!(prepared.cuts.is_empty());
        assert_eq!(prepared.mesh, mesh);
        assert!(matches!(
            prepare_field(&mesh, &source, 0.0),
            Err(FieldError::InvalidStitchWidth { .. })
        ));
    }
}
