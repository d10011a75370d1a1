//! Preparing the field for wale curves: compute F, and while closed isocurves remain, cut the
//! surface from the extremum inside them to the boundary and compute again (paper §4.1).

use super::check::{straight_line_check, StraightLineCheck};
use super::isocurves::{closing_extrema, shortest_path_to_boundary, Extremum};
use super::{distance_from, FieldError, FieldSource, FieldStats, ResolvedSource};
use crate::mesh::{cut_along_path, Adjacency, CutMesh, TriMesh};
use crate::progress::{NoProgress, Progress};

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
    progress: &dyn Progress,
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
        // After a cut the field is computed anew: the bar starts again.
        progress.advance(0);
        let field = distance_from(&current, &adjacency, on_mesh.clone(), signed, progress)?;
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
        let (cut, report) = cut_open(&current, &adjacency, &boundary, top)?;
        origin = cut.origin.iter().map(|&o| origin[o as usize]).collect();
        current = cut.mesh;
        adjacency = Adjacency::new(&current)?;
        cuts.push(report);
    }
}

/// Cuts `mesh` from `extremum` along the shortest edge path to the boundary.
fn cut_open(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    boundary: &[bool],
    extremum: Extremum,
) -> Result<(CutMesh, CutReport), FieldError> {
    let Some(path) = shortest_path_to_boundary(mesh, adjacency, boundary, extremum.vertex) else {
        return Err(FieldError::TooManyCuts {
            cuts: 0,
            vertex: extremum.vertex,
        });
    };
    let length_mm = path
        .windows(2)
        .map(|p| (mesh.positions[p[1] as usize] - mesh.positions[p[0] as usize]).norm())
        .sum();
    let cut = cut_along_path(mesh, adjacency, &path)?;
    tracing::debug!(
        vertex = extremum.vertex,
        value_mm = extremum.value,
        length_mm,
        "cut to open closed isocurves"
    );
    Ok((
        cut,
        CutReport {
            extremum: extremum.vertex,
            value_mm: extremum.value,
            escape_mm: extremum.escape,
            path,
            length_mm,
        },
    ))
}

/// A deformed copy of a prepared garment (same connectivity, e.g. the inverse geometry M̃ of
/// the compensation) with its own field, both cut further where that field needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct DeformedField {
    /// The garment M with every cut, F recomputed on it when a cut was added.
    pub prepared: PreparedField,
    /// The deformed copy, cut like `prepared.mesh` (vertex v of one is vertex v of the other).
    pub mesh: TriMesh,
    /// The field on `mesh` from the same source (signed like `prepared.distance`).
    pub distance: Vec<f64>,
    /// The cuts added for this field (also appended to `prepared.cuts`); paths and lengths are
    /// measured on the deformed copy.
    pub recuts: Vec<CutReport>,
}

/// The field on `deformed`, a copy of `prepared.mesh` with moved vertices, from the source
/// `prepared` was computed from (it carries over by connectivity). Where that field closes an
/// isocurve at a wale level, both meshes are cut from its extremum along the shortest path on
/// `deformed`, as [`prepare_field`] does on the garment: the cuts that open F's isocurves
/// need not open those of the deformed field. Vertices keep the sign they had in F.
pub fn prepare_deformed_field(
    prepared: &PreparedField,
    deformed: &TriMesh,
    stitch_width_mm: f64,
    progress: &dyn Progress,
) -> Result<DeformedField, FieldError> {
    if !(stitch_width_mm.is_finite() && stitch_width_mm > 0.0) {
        return Err(FieldError::InvalidStitchWidth {
            value: stitch_width_mm,
        });
    }
    if deformed.triangles != prepared.mesh.triangles
        || deformed.vertex_count() != prepared.mesh.vertex_count()
    {
        return Err(FieldError::DeformedMeshMismatch {
            vertices: deformed.vertex_count(),
            expected: prepared.mesh.vertex_count(),
        });
    }
    let mut garment = prepared.mesh.clone();
    let mut current = deformed.clone();
    let mut adjacency = Adjacency::new(&current)?;
    let mut source = prepared.source.clone();
    // Per vertex of `current`, the vertex of `prepared.mesh` it comes from (for the signs).
    let mut from_prepared: Vec<u32> = (0..current.vertex_count() as u32).collect();
    let mut origin = prepared.origin.clone();
    let mut recuts = Vec::new();
    loop {
        progress.advance(0);
        let mut field = distance_from(&current, &adjacency, source.clone(), false, progress)?;
        if prepared.signed {
            for (d, &p) in field.distance.iter_mut().zip(&from_prepared) {
                if prepared.distance[p as usize] < 0.0 {
                    *d = -*d;
                }
            }
        }
        let boundary = adjacency.boundary_vertices(current.vertex_count());
        let extrema = closing_extrema(&adjacency, &field.distance, &boundary, stitch_width_mm);
        let Some(top) = extrema.first().copied() else {
            let mut prepared = prepared.clone();
            if !recuts.is_empty() {
                let f = distance_from(
                    &garment,
                    &adjacency,
                    source.clone(),
                    prepared.signed,
                    &NoProgress,
                )?;
                prepared.cuts.extend(recuts.iter().cloned());
                prepared.check = straight_line_check(&garment, &source, &f.distance);
                prepared.stats = f.stats;
                prepared.mesh = garment;
                prepared.distance = f.distance;
                prepared.origin = origin;
                prepared.source = source;
            }
            return Ok(DeformedField {
                prepared,
                mesh: current,
                distance: field.distance,
                recuts,
            });
        };
        if prepared.cuts.len() + recuts.len() >= MAX_CUTS {
            return Err(FieldError::TooManyCuts {
                cuts: prepared.cuts.len() + recuts.len(),
                vertex: top.vertex,
            });
        }
        let (cut, report) = cut_open(&current, &adjacency, &boundary, top)?;
        // The same slit on the garment: cutting depends on connectivity only, so the garment
        // gets the same new vertices, at its own positions.
        garment = TriMesh {
            positions: cut
                .origin
                .iter()
                .map(|&o| garment.positions[o as usize])
                .collect(),
            ..cut.mesh.clone()
        };
        origin = cut.origin.iter().map(|&o| origin[o as usize]).collect();
        from_prepared = cut
            .origin
            .iter()
            .map(|&o| from_prepared[o as usize])
            .collect();
        current = cut.mesh;
        adjacency = Adjacency::new(&current)?;
        source = source.remap(&cut.origin, &adjacency);
        recuts.push(report);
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

    /// Records every `advance` (the field stage's bar).
    #[derive(Default)]
    struct Advances(std::sync::Mutex<Vec<u64>>);

    impl Progress for Advances {
        fn stage(&self, _name: &str, _total: u64) {}
        fn advance(&self, done: u64) {
            self.0.lock().unwrap().push(done);
        }
    }

    #[test]
    fn the_field_bar_counts_vertices_with_their_final_distance() {
        let mesh = Hemisphere {
            radius_mm: 120.0,
            edge_mm: 2.0,
        }
        .build()
        .unwrap();
        let n = mesh.vertex_count() as u64;
        let advances = Advances::default();
        let source = FieldSource::Point(Vector3::new(120.0, 0.0, 0.0));
        let prepared = prepare_field(&mesh, &source, 3.0, &advances).expect("prepared");
        assert!(
            prepared.cuts.is_empty(),
            "one propagation, so one run of the bar"
        );
        let seen = advances.0.into_inner().unwrap();
        assert_eq!(seen.first(), Some(&0), "the bar starts at 0");
        assert!(
            seen.len() > 3,
            "the bar moves during the propagation: {seen:?}"
        );
        assert!(
            seen.windows(2).all(|w| w[0] <= w[1]),
            "it never goes back: {seen:?}"
        );
        let last = *seen.last().unwrap();
        assert!(last <= n && last > n / 2, "{last} of {n} vertices");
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

        let prepared = prepare_field(&mesh, &source, 3.0, &NoProgress).expect("prepared");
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
            prepare_field(&mesh, &source, 3.0, &NoProgress).expect("prepared"),
            prepared
        );
    }

    #[test]
    fn hemisphere_from_its_boundary_is_cut_once() {
        let mesh = Hemisphere::default().build().expect("valid");
        let prepared =
            prepare_field(&mesh, &FieldSource::Boundary, 3.0, &NoProgress).expect("prepared");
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
        let prepared = prepare_field(&mesh, &source, 3.0, &NoProgress).expect("prepared");
        assert!(prepared.cuts.is_empty());
        assert_eq!(prepared.mesh, mesh);
        assert!(matches!(
            prepare_field(&mesh, &source, 0.0, &NoProgress),
            Err(FieldError::InvalidStitchWidth { .. })
        ));
    }

    /// A flat sheet needs no cut from a point on its edge; a copy with a steep cone raised in
    /// it (a cone point of small angle is a local maximum of the distance) does.
    #[test]
    fn a_deformed_copy_is_cut_where_its_own_field_closes_isocurves() {
        let sheet = Sheet {
            width_mm: 100.0,
            height_mm: 60.0,
            edge_mm: 2.0,
        }
        .build()
        .expect("valid");
        let source = FieldSource::Point(Vector3::new(0.0, 30.0, 0.0));
        let prepared = prepare_field(&sheet, &source, 3.0, &NoProgress).expect("prepared");
        assert!(prepared.cuts.is_empty());
        let mut peaked = prepared.mesh.clone();
        let tip = Vector3::new(60.0, 30.0, 0.0);
        for p in &mut peaked.positions {
            let d = ((p.x - tip.x).powi(2) + (p.y - tip.y).powi(2)).sqrt();
            if d < 12.0 {
                p.z = 40.0 * (1.0 - d / 12.0);
            }
        }
        let own = prepare_field(&peaked, &source, 3.0, &NoProgress).expect("its own cuts");
        assert!(!own.cuts.is_empty(), "the cone closes no isocurve");

        let deformed = prepare_deformed_field(&prepared, &peaked, 3.0, &NoProgress).expect("recut");
        assert!(!deformed.recuts.is_empty());
        assert_eq!(closed_wales(&deformed.mesh, &deformed.distance, 3.0), 0);
        // Both meshes got the same slits; the garment keeps its own (flat) positions and its
        // field is computed again on the cut garment.
        let garment = &deformed.prepared;
        assert_eq!(garment.mesh.triangles, deformed.mesh.triangles);
        assert_eq!(garment.cuts.len(), deformed.recuts.len());
        assert_eq!(garment.origin.len(), garment.mesh.vertex_count());
        for (v, &o) in garment.origin.iter().enumerate() {
            assert_eq!(garment.mesh.positions[v], sheet.positions[o as usize]);
            let (a, b) = (deformed.mesh.positions[v], peaked.positions[o as usize]);
            assert_eq!(a, b);
        }
        assert_eq!(garment.distance.len(), garment.mesh.vertex_count());
        assert!(check_topology(&deformed.mesh).expect("clean").is_disk());
        // Deterministic, and nothing to do for the undeformed copy.
        assert_eq!(
            prepare_deformed_field(&prepared, &peaked, 3.0, &NoProgress).expect("recut"),
            deformed
        );
        let same =
            prepare_deformed_field(&prepared, &prepared.mesh, 3.0, &NoProgress).expect("same");
        assert!(same.recuts.is_empty());
        assert_eq!(same.prepared, prepared);
        // A copy with other faces is refused.
        let mut other = peaked.clone();
        other.triangles.swap(0, 1);
        assert!(matches!(
            prepare_deformed_field(&prepared, &other, 3.0, &NoProgress),
            Err(FieldError::DeformedMeshMismatch { .. })
        ));
    }
}
