//! Stitch-size compensation: the inverse geometry M̃ (paper §5.1).
//!
//! Each SJJ pattern knits stitches of its own average size s̃_w × s̃_h, while the stitch mesh is
//! built with the standard (all-firm) size s_w × s_h. So each triangle of the garment M is scaled
//! by s_w/s̃_w along its course direction (∇F) and s_h/s̃_h along its wale direction (n × ∇F),
//! and the scaled triangles are blended into one mesh M̃ by a local/global iteration
//! (Bouaziz et al. 2012, "Shape-Up"; the same as ARAP with per-triangle targets):
//!
//! - local: for each triangle, the rotation (3×2, orthonormal columns) that best maps its scaled
//!   flat target onto the current triangle (polar part of the 3×2 covariance, by SVD);
//! - global: the positions minimising Σ_t A_t Σ_corners |(x_k − x̄_t) − R_t (q_k − q̄_t)|², one
//!   sparse SPD solve whose matrix never changes, so it is factorised once (faer sparse Cholesky)
//!   and only the right-hand side is rebuilt.
//!
//! One vertex per connected component is pinned to its input position (the energy does not see
//! translations, so the pin removes the null space without biasing the shape).
//!
//! M̃ has the connectivity of M: vertex `v` of M̃ is vertex `v` of M. Geodesic sources given as
//! vertex indices therefore carry over unchanged; sources given as surface points (triangle +
//! barycentric coordinates) are mapped by [`map_surface_point`]. The stitch mesh is built on M̃
//! with F̃ recomputed there, and [`carry_levels`] brings each stitch's material level back from
//! its location.

mod anderson;
pub mod locate;
mod parallel;
mod solve;

pub use solve::solve_inverse_geometry;

use nalgebra::{Matrix3x2, Vector3};
use serde::{Deserialize, Serialize};

use crate::knitmap::{KnittingMap, StitchMesh};
use crate::material::LEVELS;
use crate::material::{PatternError, PatternLibrary};
use crate::mesh::TriMesh;
use crate::progress::NoProgress;

use locate::TriangleLocator;
use solve::check_inputs;

/// Errors of the compensation stage.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum CompensateError {
    #[error("compensation option `{key}` is {problem}")]
    #[diagnostic(help(
        "remove the key to use its default, which suits garments of every size (docs/patterns.md)"
    ))]
    BadOption { key: &'static str, problem: String },

    #[error("{what}: {found} given for {expected} triangles")]
    #[diagnostic(help(
        "pass one course frame and one scale pair per triangle of the garment mesh"
    ))]
    CountMismatch {
        what: &'static str,
        expected: usize,
        found: usize,
    },

    #[error("triangle {triangle}: scale ({course}, {wale}) is not a positive finite pair")]
    #[diagnostic(help(
        "scales are s_w/s̃_w and s_h/s̃_h of the pattern on that triangle, around 1.0"
    ))]
    BadScale {
        triangle: usize,
        course: f64,
        wale: f64,
    },

    #[error("triangle {triangle} uses vertex {vertex}, but the mesh has {vertices} vertices")]
    #[diagnostic(help("the garment mesh is corrupt; reload it from the design"))]
    VertexOutOfRange {
        triangle: usize,
        vertex: u32,
        vertices: usize,
    },

    #[error("the inverse-geometry system could not be factorised: {message}")]
    #[diagnostic(help(
        "the mesh probably has many degenerate (zero-area) triangles; clean it up and retry"
    ))]
    Factorisation { message: String },

    #[error("the garment mesh M̃ has no triangles")]
    #[diagnostic(help(
        "levels are carried back from the nearest triangle; the mesh must not be empty"
    ))]
    EmptyMesh,

    #[error("{found} triangle levels given for {expected} triangles")]
    #[diagnostic(help("pass the material level of every triangle (MaterialSpec::levels)"))]
    LevelCount { expected: usize, found: usize },

    #[error("stitch {stitch} (course {course}, wale {wale}) uses vertex {vertex}, but the stitch mesh has {vertices} vertices")]
    #[diagnostic(help("the knitting map and the stitch mesh must come from the same run"))]
    StitchVertexOutOfRange {
        stitch: usize,
        course: u32,
        wale: u32,
        vertex: u32,
        vertices: usize,
    },

    #[error("surface point on triangle {triangle}, but the mesh has {triangles} triangles")]
    #[diagnostic(help("surface points must refer to triangles of M, which M̃ shares"))]
    TriangleOutOfRange { triangle: u32, triangles: usize },

    #[error(transparent)]
    #[diagnostic(transparent)]
    Pattern(#[from] PatternError),

    #[error(transparent)]
    #[diagnostic(transparent)]
    Field(#[from] crate::field::FieldError),
}

/// Anything that gives a triangle's course direction (∇F): the field stage's frames, or a bare
/// vector. It need not be unit length or exactly tangent; it is projected onto the triangle.
pub trait CourseDirection {
    fn course_direction(&self) -> Vector3<f64>;
}

impl CourseDirection for Vector3<f64> {
    fn course_direction(&self) -> Vector3<f64> {
        *self
    }
}

impl CourseDirection for crate::field::Frame {
    fn course_direction(&self) -> Vector3<f64> {
        self.course
    }
}

pub use crate::design::CompensateOptions;

/// The result of [`solve_inverse_geometry`].
#[derive(Debug, Clone)]
pub struct InverseGeometry {
    pub mesh: TriMesh,
    /// Local/global iterations run (each one global solve).
    pub iterations: usize,
    /// |G(x) − x|∞ at the last iterate: the most one more iteration would move a vertex, mm.
    pub residual_mm: f64,
    /// The tolerance the residual was held to: `tolerance` × the bounding-box diagonal, mm.
    pub tolerance_mm: f64,
    /// Whether the residual reached the tolerance within `max_iterations`.
    pub converged: bool,
    /// The energy Σ A_t |X_t − R_t Q_t|² (mm⁴) of M itself and of the result.
    pub initial_energy: f64,
    pub energy: f64,
    /// Anderson proposals that would have raised the energy (the plain step was taken).
    pub rejected_extrapolations: usize,
    /// Triangles whose course direction was (nearly) normal to them; their first edge was used.
    pub fallback_frames: usize,
}

/// A point on a triangle of M (or M̃: they share connectivity).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SurfacePoint {
    pub triangle: u32,
    pub barycentric: [f64; 3],
}

/// The position of `point` on `mesh` (e.g. a geodesic source point of M on M̃).
pub fn map_surface_point(
    mesh: &TriMesh,
    point: &SurfacePoint,
) -> Result<Vector3<f64>, CompensateError> {
    let t = point.triangle as usize;
    if t >= mesh.triangle_count() {
        return Err(CompensateError::TriangleOutOfRange {
            triangle: point.triangle,
            triangles: mesh.triangle_count(),
        });
    }
    let [a, b, c] = mesh.corners(t);
    let [u, v, w] = point.barycentric;
    Ok(a * u + b * v + c * w)
}

/// Per-triangle scales (s_w/s̃_w, s_h/s̃_h) of the patterns realising `levels`.
pub fn scales_from_levels(
    levels: &[u8],
    lib: &PatternLibrary,
) -> Result<Vec<(f64, f64)>, CompensateError> {
    let sizes = lib.stitch_sizes_by_level();
    levels
        .iter()
        .map(|&l| {
            let size = sizes.get(l as usize).copied().flatten().ok_or_else(|| {
                PatternError::NoPatternForLevel {
                    source_name: lib.source_name.clone(),
                    level: l,
                }
            })?;
            Ok((1.0 / size.course, 1.0 / size.wale))
        })
        .collect()
}

/// The inverse geometry M̃ (paper §5.1): `mesh` with each triangle scaled by its
/// `per_triangle_scale` (s_w/s̃_w along the course, s_h/s̃_h along the wale) and blended.
pub fn inverse_geometry<F: CourseDirection>(
    mesh: &TriMesh,
    frames: &[F],
    per_triangle_scale: &[(f64, f64)],
    options: &CompensateOptions,
) -> Result<TriMesh, CompensateError> {
    solve_inverse_geometry(mesh, frames, per_triangle_scale, options, &NoProgress).map(|r| r.mesh)
}

/// Each stitch's material level, read from the triangle of M̃ nearest to the stitch centroid.
pub fn carry_levels(
    mesh_tilde: &TriMesh,
    triangle_levels: &[u8],
    map: &KnittingMap,
    stitch_mesh: &StitchMesh,
) -> Result<Vec<u8>, CompensateError> {
    if triangle_levels.len() != mesh_tilde.triangle_count() {
        return Err(CompensateError::LevelCount {
            expected: mesh_tilde.triangle_count(),
            found: triangle_levels.len(),
        });
    }
    if mesh_tilde.triangle_count() == 0 {
        return Err(CompensateError::EmptyMesh);
    }
    let locator = TriangleLocator::new(mesh_tilde);
    map.stitches
        .iter()
        .enumerate()
        .map(|(s, stitch)| {
            let mut centroid = Vector3::zeros();
            for &v in &stitch.vertices {
                let p = stitch_mesh.vertices.get(v as usize).ok_or(
                    CompensateError::StitchVertexOutOfRange {
                        stitch: s,
                        course: stitch.course,
                        wale: stitch.wale,
                        vertex: v,
                        vertices: stitch_mesh.vertices.len(),
                    },
                )?;
                centroid += p;
            }
            centroid /= stitch.vertices.len().max(1) as f64;
            // Invariant: the mesh has triangles (checked above), so a nearest one exists.
            let (t, _) = locator
                .nearest(centroid)
                .ok_or(CompensateError::EmptyMesh)?;
            Ok(triangle_levels[t])
        })
        .collect()
}

/// Per-level outcome of the compensation, for `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelCompensation {
    pub level: u8,
    pub triangles: usize,
    /// Area on the garment M and on the inverse geometry M̃, mm².
    pub area_mm2: f64,
    pub area_tilde_mm2: f64,
    /// Wanted scales (s_w/s̃_w, s_h/s̃_h) and the area-weighted mean stretch M → M̃ achieved along
    /// the course and the wale.
    pub target_course_scale: f64,
    pub target_wale_scale: f64,
    pub achieved_course_scale: f64,
    pub achieved_wale_scale: f64,
    /// The pattern's relative stitch size (s̃_w/s_w, s̃_h/s_h) in that region.
    pub stitch_size_course: f64,
    pub stitch_size_wale: f64,
}

/// The compensation report: per material level, what was asked and what M̃ achieved.
pub fn compensation_report<F: CourseDirection>(
    mesh: &TriMesh,
    mesh_tilde: &TriMesh,
    frames: &[F],
    triangle_levels: &[u8],
    per_triangle_scale: &[(f64, f64)],
) -> Result<Vec<LevelCompensation>, CompensateError> {
    check_inputs(mesh, frames, per_triangle_scale)?;
    if triangle_levels.len() != mesh.triangle_count()
        || mesh_tilde.triangle_count() != mesh.triangle_count()
    {
        return Err(CompensateError::LevelCount {
            expected: mesh.triangle_count(),
            found: triangle_levels.len(),
        });
    }
    let levels = LEVELS;
    let mut acc = vec![[0.0f64; 7]; levels];
    let mut count = vec![0usize; levels];
    for t in 0..mesh.triangle_count() {
        let l = (triangle_levels[t] as usize).min(levels - 1);
        let [a, b, c] = mesh.corners(t);
        let [at, bt, ct] = mesh_tilde.corners(t);
        let area = mesh.triangle_area(t);
        count[l] += 1;
        acc[l][0] += area;
        acc[l][1] += mesh_tilde.triangle_area(t);
        if area <= 1e-14 {
            continue;
        }
        let n = (b - a).cross(&(c - a)).normalize();
        let d = frames[t].course_direction();
        let mut course = d - n * d.dot(&n);
        if course.norm() <= 1e-12 {
            course = b - a;
        }
        let course = course.normalize();
        let wale = n.cross(&course);
        // Deformation gradient applied to a tangent vector: write it in the edge basis of M,
        // apply the same combination of M̃'s edges.
        let e = Matrix3x2::from_columns(&[b - a, c - a]);
        let et = Matrix3x2::from_columns(&[bt - at, ct - at]);
        let Some(gram_inv) = (e.transpose() * e).try_inverse() else {
            continue;
        };
        let stretch = |dir: Vector3<f64>| (et * (gram_inv * (e.transpose() * dir))).norm();
        let (sc, sw) = per_triangle_scale[t];
        acc[l][2] += area * sc;
        acc[l][3] += area * sw;
        acc[l][4] += area * stretch(course);
        acc[l][5] += area * stretch(wale);
        acc[l][6] += area;
    }
    Ok((0..levels)
        .filter(|&l| count[l] > 0)
        .map(|l| {
            let w = acc[l][6].max(f64::MIN_POSITIVE);
            LevelCompensation {
                level: l as u8,
                triangles: count[l],
                area_mm2: acc[l][0],
                area_tilde_mm2: acc[l][1],
                target_course_scale: acc[l][2] / w,
                target_wale_scale: acc[l][3] / w,
                achieved_course_scale: acc[l][4] / w,
                achieved_wale_scale: acc[l][5] / w,
                stitch_size_course: w / acc[l][2].max(f64::MIN_POSITIVE),
                stitch_size_wale: w / acc[l][3].max(f64::MIN_POSITIVE),
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tiling::synthetic::SyntheticSheet;

    /// A grid of `nx × ny` cells over [0, w] × [0, h], mapped through `place`.
    fn grid(nx: u32, ny: u32, w: f64, h: f64, place: impl Fn(f64, f64) -> Vector3<f64>) -> TriMesh {
        let mut pos = Vec::new();
        for j in 0..=ny {
            for i in 0..=nx {
                pos.push(place(i as f64 * w / nx as f64, j as f64 * h / ny as f64));
            }
        }
        let id = |i: u32, j: u32| j * (nx + 1) + i;
        let mut tris = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                tris.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                tris.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        TriMesh::new(pos, tris)
    }

    fn planar(x: f64, y: f64) -> Vector3<f64> {
        Vector3::new(x, y, 0.0)
    }

    fn polyline_length(mesh: &TriMesh, ids: impl Iterator<Item = u32>) -> f64 {
        let pts: Vec<Vector3<f64>> = ids.map(|v| mesh.positions[v as usize]).collect();
        pts.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }

    #[test]
    fn unit_scales_keep_the_mesh() {
        let mesh = grid(10, 6, 30.0, 20.0, |x, y| Vector3::new(x, y, 0.02 * x * y));
        let frames = vec![Vector3::x(); mesh.triangle_count()];
        let scales = vec![(1.0, 1.0); mesh.triangle_count()];
        let out = inverse_geometry(&mesh, &frames, &scales, &CompensateOptions::default()).unwrap();
        for (a, b) in mesh.positions.iter().zip(&out.positions) {
            assert!((a - b).norm() < 1e-6, "{a} {b}");
        }
    }

    #[test]
    fn narrower_stitches_give_proportionally_more_stitches_along_the_course() {
        // Half a cylinder (radius 30 mm, 40 mm tall), courses running around it. A uniform
        // pattern with stitches 20 % narrower (s̃_w = 0.8 s_w) must get 1/0.8 times the stitches
        // along every course.
        let (nx, ny) = (40u32, 16u32);
        let r = 30.0;
        let mesh = grid(nx, ny, std::f64::consts::PI, 40.0, |a, y| {
            Vector3::new(r * a.cos(), y, r * a.sin())
        });
        let frames: Vec<Vector3<f64>> = (0..mesh.triangle_count())
            .map(|t| {
                let [a, b, c] = mesh.corners(t);
                let m = (a + b + c) / 3.0;
                Vector3::new(-m.z, 0.0, m.x) // tangent around the y axis
            })
            .collect();
        let scales = vec![(1.0 / 0.8, 1.0); mesh.triangle_count()];
        let res = solve_inverse_geometry(
            &mesh,
            &frames,
            &scales,
            &CompensateOptions::default(),
            &NoProgress,
        )
        .unwrap();
        let s_w = 1.25;
        for j in [0, ny / 2, ny] {
            let row = |m: &TriMesh| polyline_length(m, (0..=nx).map(|i| j * (nx + 1) + i));
            let before = (row(&mesh) / s_w).round();
            let after = (row(&res.mesh) / s_w).round();
            let ratio = after / before;
            assert!(
                (ratio - 1.25).abs() < 0.02 * 1.25,
                "course {j}: {before} → {after} stitches"
            );
        }
        // Wales keep their length.
        let col = |m: &TriMesh| polyline_length(m, (0..=ny).map(|j| j * (nx + 1) + nx / 2));
        assert!((col(&res.mesh) / col(&mesh) - 1.0).abs() < 0.02);
        assert_eq!(res.fallback_frames, 0);
    }

    #[test]
    fn two_regions_get_stitch_counts_of_their_patterns() {
        let lib = PatternLibrary::bundled().unwrap();
        let (s_w, s_h) = (1.25, 1.0);
        let mesh = grid(32, 20, 80.0, 50.0, planar);
        let levels: Vec<u8> = (0..mesh.triangle_count())
            .map(|t| {
                let [a, b, c] = mesh.corners(t);
                if (a.x + b.x + c.x) / 3.0 < 40.0 {
                    0
                } else {
                    2
                }
            })
            .collect();
        let frames = vec![Vector3::x(); mesh.triangle_count()];
        let scales = scales_from_levels(&levels, &lib).unwrap();
        let tilde =
            inverse_geometry(&mesh, &frames, &scales, &CompensateOptions::default()).unwrap();

        // Standard-size stitches over M̃ (a sheet covering its bounding box; keep the stitches
        // whose centroid lies on M̃), then carry the levels back.
        let (mut lo, mut hi) = (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        );
        for p in &tilde.positions {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let wales = ((hi.x - lo.x) / s_w).ceil() as usize + 1;
        let mut sheet = SyntheticSheet::new(&vec![(hi.y - lo.y) + 2.0 * s_h; wales + 1], s_w, s_h);
        for v in &mut sheet.mesh.vertices {
            // Stitch centroids at lo + (k + ½)·size: no column sits exactly on the boundary.
            *v += Vector3::new(lo.x, lo.y - s_h, 0.0);
        }
        let locator = TriangleLocator::new(&tilde);
        let on_surface: Vec<usize> = (0..sheet.map.stitches.len())
            .filter(|&s| {
                let vs = &sheet.map.stitches[s].vertices;
                let c = vs
                    .iter()
                    .map(|&v| sheet.mesh.vertices[v as usize])
                    .sum::<Vector3<f64>>()
                    / vs.len() as f64;
                locator.nearest(c).is_some_and(|(_, d)| d < 1e-9)
            })
            .collect();
        let stitch_levels = carry_levels(&tilde, &levels, &sheet.map, &sheet.mesh).unwrap();
        let report = compensation_report(&mesh, &tilde, &frames, &levels, &scales).unwrap();
        for level in [0u8, 2] {
            let count = on_surface
                .iter()
                .filter(|&&s| stitch_levels[s] == level)
                .count() as f64;
            let area: f64 = (0..mesh.triangle_count())
                .filter(|&t| levels[t] == level)
                .map(|t| mesh.triangle_area(t))
                .sum();
            let size = lib.for_level(level).unwrap().stitch_size;
            let expected = area / (size.course * s_w * size.wale * s_h);
            assert!(
                (count / expected - 1.0).abs() < 0.03,
                "level {level}: {count} stitches, expected {expected:.0}"
            );
        }
        assert_eq!(report.len(), 2);
        for r in &report {
            assert!(
                (r.achieved_course_scale / r.target_course_scale - 1.0).abs() < 0.03,
                "{r:?}"
            );
            assert!(
                (r.achieved_wale_scale / r.target_wale_scale - 1.0).abs() < 0.03,
                "{r:?}"
            );
        }
    }

    #[test]
    fn surface_points_and_bad_inputs() {
        let mesh = grid(2, 2, 2.0, 2.0, planar);
        let p = map_surface_point(
            &mesh,
            &SurfacePoint {
                triangle: 0,
                barycentric: [0.5, 0.5, 0.0],
            },
        )
        .unwrap();
        assert!((p - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-12);
        let err = map_surface_point(
            &mesh,
            &SurfacePoint {
                triangle: 9,
                barycentric: [1.0, 0.0, 0.0],
            },
        )
        .unwrap_err();
        assert!(matches!(
            err,
            CompensateError::TriangleOutOfRange { triangle: 9, .. }
        ));
        let frames = vec![Vector3::x(); 8];
        let opts = CompensateOptions::default();
        let err = inverse_geometry(&mesh, &frames[..7], &[(1.0, 1.0); 8], &opts).unwrap_err();
        assert!(matches!(
            err,
            CompensateError::CountMismatch {
                what: "course frames",
                ..
            }
        ));
        let mut scales = vec![(1.0, 1.0); 8];
        scales[3] = (0.0, 1.0);
        let err = inverse_geometry(&mesh, &frames, &scales, &opts).unwrap_err();
        assert!(matches!(err, CompensateError::BadScale { triangle: 3, .. }));
        let one = PatternLibrary::bundled().unwrap();
        let err = scales_from_levels(&[0, 7], &one).unwrap_err();
        assert!(matches!(
            err,
            CompensateError::Pattern(PatternError::NoPatternForLevel { level: 7, .. })
        ));
        let sheet = SyntheticSheet::new(&[2.0; 3], 1.0, 1.0);
        let err = carry_levels(&mesh, &[0; 3], &sheet.map, &sheet.mesh).unwrap_err();
        assert!(matches!(
            err,
            CompensateError::LevelCount {
                expected: 8,
                found: 3
            }
        ));
        let mut map = sheet.map.clone();
        map.stitches[1].vertices[0] = 99;
        let err = carry_levels(&mesh, &[0; 8], &map, &sheet.mesh).unwrap_err();
        assert!(matches!(
            err,
            CompensateError::StitchVertexOutOfRange {
                stitch: 1,
                vertex: 99,
                ..
            }
        ));
    }
}
