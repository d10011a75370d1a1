//! The SJJ part of the pipeline in one call (paper §3.2 steps 1–3): inverse geometry M̃, field F̃
//! on M̃, stitch mesh and knitting map on M̃, levels carried back, tiling and floats.
//!
//! `pipeline` (the `knitd plan` driver) calls [`plan_sjj`] with the garment, its field source,
//! the per-triangle material levels (`MaterialSpec::levels`, later the inverse design) and the
//! pattern library; it writes `knitting_map.json` from [`SjjPlan::map`] and puts
//! [`SjjPlan::report`] into `report.json`.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::courses::{knitting_map, CourseParams, CourseReport};
use crate::field::{compute_distance, prepare_field, triangle_frames, FieldSource, PreparedField};
use crate::knitmap::{KnittingMap, StitchMesh};
use crate::mesh::TriMesh;
use crate::progress::Progress;
use crate::stitch::{stitch_mesh, StitchParams};
use crate::tiling::floats::{analyse, break_long_floats, FloatReport};
use crate::tiling::{tile, PatternLibrary, TilingOptions, TilingReport};

use super::{
    compensation_report, scales_from_levels, solve_inverse_geometry, CompensateError,
    CompensateOptions, LevelCompensation,
};

/// Everything [`plan_sjj`] needs besides the garment and levels.
#[derive(Debug, Clone)]
pub struct SjjParams {
    pub stitch: StitchParams,
    pub courses: CourseParams,
    pub compensate: CompensateOptions,
    pub tiling: TilingOptions,
    /// The machine's longest float (`MachineProfile::max_float`).
    pub max_float: u32,
    /// Tie long floats in at their middle (the report counts the changed stitches).
    pub break_long_floats: bool,
    /// Skip the inverse geometry (M̃ = M): for comparisons and for all-firm designs.
    pub compensate_enabled: bool,
}

impl SjjParams {
    /// Defaults for stitch size `s_w × s_h` (mm) and a machine float limit: compensation on, MST
    /// seams, long floats reported but not broken.
    pub fn new(stitch_width_mm: f64, stitch_height_mm: f64, max_float: u32) -> SjjParams {
        SjjParams {
            stitch: StitchParams::new(stitch_width_mm, stitch_height_mm),
            courses: CourseParams::default(),
            compensate: CompensateOptions::default(),
            tiling: TilingOptions::default(),
            max_float,
            break_long_floats: false,
            compensate_enabled: true,
        }
    }
}

/// The SJJ section of `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SjjReport {
    pub compensation: CompensationSummary,
    pub tiling: TilingReport,
    pub floats: FloatReport,
    /// Stitches whose yarn was changed to break long floats.
    pub float_breaks: usize,
    /// Stitches per material level (after carrying the levels back from M̃).
    pub stitches_per_level: Vec<usize>,
}

/// The compensation part of the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompensationSummary {
    pub enabled: bool,
    pub iterations: usize,
    pub last_move_mm: f64,
    pub per_level: Vec<LevelCompensation>,
}

/// The result of [`plan_sjj`].
#[derive(Debug, Clone)]
pub struct SjjPlan {
    /// The inverse geometry M̃ (connectivity of M).
    pub mesh_tilde: TriMesh,
    /// F̃ on M̃ (after any cuts the field stage made).
    pub field: PreparedField,
    pub map: KnittingMap,
    pub stitch_mesh: StitchMesh,
    pub course_report: CourseReport,
    /// Material level of every stitch, carried back from M̃.
    pub stitch_levels: Vec<u8>,
    pub report: SjjReport,
}

/// The field source of M expressed on M̃ (same connectivity, moved vertices): boundary and
/// vertex sources carry over as they are (vertex identity is preserved); a point source goes to
/// the same barycentric place on M̃; a plane source becomes the plane best fitting the image of
/// the plane's section of M (exact when the image is planar, e.g. a mirror-symmetric garment).
pub fn source_on_tilde(
    mesh: &TriMesh,
    mesh_tilde: &TriMesh,
    source: &FieldSource,
) -> Result<FieldSource, CompensateError> {
    Ok(match source {
        FieldSource::Boundary | FieldSource::Vertices(_) => source.clone(),
        FieldSource::Point(_) => {
            let field = compute_distance(mesh, source)?;
            let r = &field.source;
            let p = if let Some(&([a, b], t)) = r.edge_points.first() {
                mesh_tilde.positions[a as usize] * (1.0 - t) + mesh_tilde.positions[b as usize] * t
            } else if let Some(&v) = r.vertices.first() {
                mesh_tilde.positions[v as usize]
            } else {
                return Err(CompensateError::SourceLost);
            };
            FieldSource::Point(p)
        }
        FieldSource::Plane { point, normal } => {
            let unit = normal.normalize();
            let side = |p: &Vector3<f64>| (p - point).dot(&unit);
            // Crossing points of the plane with M's edges, mapped to M̃.
            let mut crossings = Vec::new();
            for tri in &mesh.triangles {
                for k in 0..3 {
                    let (a, b) = (tri[k] as usize, tri[(k + 1) % 3] as usize);
                    if a > b {
                        continue; // each interior edge once (boundary edges may repeat: harmless)
                    }
                    let (sa, sb) = (side(&mesh.positions[a]), side(&mesh.positions[b]));
                    if (sa <= 0.0) != (sb <= 0.0) {
                        let t = sa / (sa - sb);
                        crossings.push(
                            mesh_tilde.positions[a] * (1.0 - t) + mesh_tilde.positions[b] * t,
                        );
                    }
                }
            }
            if crossings.len() < 3 {
                return Err(CompensateError::SourceLost);
            }
            let centre = crossings.iter().sum::<Vector3<f64>>() / crossings.len() as f64;
            let mut cov = nalgebra::Matrix3::<f64>::zeros();
            for c in &crossings {
                let d = c - centre;
                cov += d * d.transpose();
            }
            let eig = cov.symmetric_eigen();
            let (k, _) = eig
                .eigenvalues
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .ok_or(CompensateError::SourceLost)?;
            let mut n: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
            if n.dot(&unit) < 0.0 {
                n = -n;
            }
            FieldSource::Plane {
                point: centre,
                normal: n,
            }
        }
    })
}

/// Runs compensation, field, stitch mesh, knitting map, level carry-back, tiling and floats.
pub fn plan_sjj(
    mesh: &TriMesh,
    source: &FieldSource,
    triangle_levels: &[u8],
    lib: &PatternLibrary,
    params: &SjjParams,
    progress: &dyn Progress,
) -> Result<SjjPlan, CompensateError> {
    if triangle_levels.len() != mesh.triangle_count() {
        return Err(CompensateError::LevelCount {
            expected: mesh.triangle_count(),
            found: triangle_levels.len(),
        });
    }
    lib.require_levels(triangle_levels)?;
    lib.validate(params.max_float)?;
    let field = compute_distance(mesh, source)?;
    let frames = triangle_frames(mesh, &field.distance);
    let scales = if params.compensate_enabled {
        scales_from_levels(triangle_levels, lib)?
    } else {
        vec![(1.0, 1.0); mesh.triangle_count()]
    };
    let (mesh_tilde, iterations, last_move_mm) = if params.compensate_enabled {
        let solved = solve_inverse_geometry(mesh, &frames, &scales, &params.compensate)?;
        (solved.mesh, solved.iterations, solved.last_move_mm)
    } else {
        (mesh.clone(), 0, 0.0)
    };
    let per_level = compensation_report(mesh, &mesh_tilde, &frames, triangle_levels, &scales)?;
    let source_tilde = source_on_tilde(mesh, &mesh_tilde, source)?;
    let prepared = prepare_field(&mesh_tilde, &source_tilde, params.stitch.stitch_width_mm)?;
    let build = stitch_mesh(&prepared.mesh, &prepared.distance, &params.stitch, progress)?;
    let (mut map, sm, course_report) = knitting_map(&build, &params.courses, progress)?;
    let stitch_levels = super::carry_levels(&mesh_tilde, triangle_levels, &map, &sm)?;
    let tiling = tile(&mut map, &sm, &stitch_levels, lib, &params.tiling)?;
    let float_breaks = if params.break_long_floats {
        break_long_floats(&mut map, params.max_float)
    } else {
        0
    };
    let floats = analyse(&map, params.max_float);
    let mut stitches_per_level = vec![0usize; crate::design::material::MAX_LEVEL as usize + 1];
    for &l in &stitch_levels {
        if let Some(c) = stitches_per_level.get_mut(l as usize) {
            *c += 1;
        }
    }
    Ok(SjjPlan {
        mesh_tilde,
        field: prepared,
        map,
        stitch_mesh: sm,
        course_report,
        stitch_levels,
        report: SjjReport {
            compensation: CompensationSummary {
                enabled: params.compensate_enabled,
                iterations,
                last_move_mm,
                per_level,
            },
            tiling,
            floats,
            float_breaks,
            stitches_per_level,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::Sheet;

    #[test]
    fn sources_follow_the_mesh_onto_the_inverse_geometry() {
        let mesh = Sheet {
            width_mm: 100.0,
            height_mm: 40.0,
            edge_mm: 5.0,
        }
        .build()
        .unwrap();
        let frames = vec![Vector3::x(); mesh.triangle_count()];
        let scales = vec![(1.25, 1.0); mesh.triangle_count()];
        let tilde =
            super::super::inverse_geometry(&mesh, &frames, &scales, &CompensateOptions::default())
                .unwrap();
        // The pinned vertex stays put and a uniform scale is reproduced exactly, so positions
        // scale about it.
        let pin = mesh.positions[0];
        let scaled = |p: Vector3<f64>| Vector3::new(pin.x + 1.25 * (p.x - pin.x), p.y, p.z);
        for (a, b) in mesh.positions.iter().zip(&tilde.positions) {
            assert!((scaled(*a) - b).norm() < 1e-6, "{a} → {b}");
        }
        assert_eq!(
            source_on_tilde(&mesh, &tilde, &FieldSource::Boundary).unwrap(),
            FieldSource::Boundary
        );
        let chain = FieldSource::Vertices(vec![0, 1, 2]);
        assert_eq!(source_on_tilde(&mesh, &tilde, &chain).unwrap(), chain);
        let point = Vector3::new(40.0, 0.0, 0.0);
        let FieldSource::Point(p) =
            source_on_tilde(&mesh, &tilde, &FieldSource::Point(point)).unwrap()
        else {
            panic!("a point stays a point");
        };
        assert!((p - scaled(point)).norm() < 1e-6, "{p}");
        let plane = FieldSource::Plane {
            point: Vector3::new(50.0, 0.0, 0.0),
            normal: Vector3::new(2.0, 0.0, 0.0),
        };
        let FieldSource::Plane { point, normal } = source_on_tilde(&mesh, &tilde, &plane).unwrap()
        else {
            panic!("a plane stays a plane");
        };
        assert!((point.x - scaled(Vector3::new(50.0, 0.0, 0.0)).x).abs() < 1e-6);
        assert!((normal - Vector3::x()).norm() < 1e-9, "{normal}");
    }
}
