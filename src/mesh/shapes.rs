//! Procedural garments for examples, tests and benchmarks.
//!
//! A shape is read from the `[garment]` table of a `design.toml` (`shape = "hemisphere"`, …) or
//! given on the command line (`knitd shape`). Every shape has a resolution parameter `edge_mm`,
//! the target edge length, and builds deterministically into a topological disk (one boundary
//! loop, genus 0) with counter-clockwise triangles seen from the outside.

use std::f64::consts::{PI, TAU};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::{MeshError, TriMesh};

/// Largest triangle count a procedural shape may produce (a garment is ~20k–1M triangles; this
/// stops a typo in `edge_mm` from allocating gigabytes).
pub const MAX_SHAPE_TRIANGLES: u64 = 8_000_000;

/// A procedural garment shape, tagged by `shape = "..."` in TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "kebab-case")]
pub enum Shape {
    Hemisphere(Hemisphere),
    TriplePeak(TriplePeak),
    Sleeve(Sleeve),
    Sheet(Sheet),
}

/// A hemisphere of radius `radius_mm`, pole at `(0, 0, r)`, open along the equator `z = 0`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Hemisphere {
    pub radius_mm: f64,
    /// Target edge length in mm.
    pub edge_mm: f64,
}

/// A square height field `size_mm` wide (centred on the origin, z up) with three steep peaks of
/// height `height_mm`. The peaks have sharp tips, so a geodesic field from a boundary point has
/// interior maxima there: the isocurves around them are closed and the surface needs cuts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TriplePeak {
    pub size_mm: f64,
    pub height_mm: f64,
    /// Target edge length in mm (grid spacing in the plane).
    pub edge_mm: f64,
}

/// A sleeve: a cone (cylinder when both radii are equal) along +z from `z = 0` (radius
/// `radius_start_mm`) to `z = length_mm` (radius `radius_end_mm`), cut open along the line at
/// angle 0 so that it is a topological disk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Sleeve {
    pub length_mm: f64,
    pub radius_start_mm: f64,
    pub radius_end_mm: f64,
    /// Target edge length in mm.
    pub edge_mm: f64,
}

/// A flat rectangle `[0, width_mm] × [0, height_mm]` in the plane z = 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Sheet {
    pub width_mm: f64,
    pub height_mm: f64,
    /// Target edge length in mm.
    pub edge_mm: f64,
}

impl Default for Hemisphere {
    fn default() -> Self {
        Hemisphere {
            radius_mm: 100.0,
            edge_mm: 4.0,
        }
    }
}

impl Default for TriplePeak {
    fn default() -> Self {
        TriplePeak {
            size_mm: 200.0,
            height_mm: 60.0,
            edge_mm: 4.0,
        }
    }
}

impl Default for Sleeve {
    fn default() -> Self {
        Sleeve {
            length_mm: 400.0,
            radius_start_mm: 60.0,
            radius_end_mm: 40.0,
            edge_mm: 5.0,
        }
    }
}

impl Default for Sheet {
    fn default() -> Self {
        Sheet {
            width_mm: 200.0,
            height_mm: 150.0,
            edge_mm: 4.0,
        }
    }
}

impl Shape {
    /// The shape's name as written in `shape = "..."`.
    pub fn name(&self) -> &'static str {
        match self {
            Shape::Hemisphere(_) => "hemisphere",
            Shape::TriplePeak(_) => "triple-peak",
            Shape::Sleeve(_) => "sleeve",
            Shape::Sheet(_) => "sheet",
        }
    }

    /// Builds the triangle mesh. Deterministic: the same parameters give the same mesh.
    pub fn build(&self) -> Result<TriMesh, MeshError> {
        match self {
            Shape::Hemisphere(s) => s.build(),
            Shape::TriplePeak(s) => s.build(),
            Shape::Sleeve(s) => s.build(),
            Shape::Sheet(s) => s.build(),
        }
    }
}

/// Checks that a parameter is finite and strictly positive.
fn positive(shape: &'static str, parameter: &'static str, value: f64) -> Result<f64, MeshError> {
    if !value.is_finite() {
        return Err(MeshError::InvalidShapeParameter {
            shape,
            parameter,
            value,
            reason: "not a finite number",
        });
    }
    if value <= 0.0 {
        return Err(MeshError::InvalidShapeParameter {
            shape,
            parameter,
            value,
            reason: "must be greater than zero",
        });
    }
    Ok(value)
}

/// Rejects parameter sets that would produce more than [`MAX_SHAPE_TRIANGLES`] triangles.
fn check_size(shape: &'static str, estimated_triangles: f64) -> Result<(), MeshError> {
    if estimated_triangles.is_nan() || estimated_triangles > MAX_SHAPE_TRIANGLES as f64 {
        return Err(MeshError::ShapeTooFine {
            shape,
            triangles: if estimated_triangles.is_finite() {
                estimated_triangles as u64
            } else {
                u64::MAX
            },
            limit: MAX_SHAPE_TRIANGLES,
        });
    }
    Ok(())
}

/// Number of segments of length about `edge` that fit in `length` (at least `min`).
fn segments(length: f64, edge: f64, min: usize) -> usize {
    ((length / edge).round() as usize).max(min)
}

impl Hemisphere {
    pub fn build(&self) -> Result<TriMesh, MeshError> {
        let r = positive("hemisphere", "radius_mm", self.radius_mm)?;
        let h = positive("hemisphere", "edge_mm", self.edge_mm)?;
        // Area 2πr² over the area of an equilateral triangle of side h.
        check_size("hemisphere", TAU * r * r / (0.433 * h * h))?;

        // Rings of constant polar angle, evenly spaced along the meridian; each ring gets as
        // many vertices as its circumference needs, so triangles stay near-equilateral from the
        // pole (a fan of 6) down to the equator (unlike a UV sphere, which makes slivers).
        let rings = segments(0.5 * PI * r, h, 2);
        let dtheta = 0.5 * PI / rings as f64;
        let mut positions = vec![Vector3::new(0.0, 0.0, r)];
        let mut ring_start = vec![0usize];
        let mut ring_len = vec![1usize];
        let mut ring_phase = vec![0.0f64];
        for i in 1..=rings {
            let theta = i as f64 * dtheta;
            let count = segments(TAU * r * theta.sin(), h, 6);
            // Stagger alternate rings by half a step so the zipper below makes fewer right angles.
            let phase = if i % 2 == 0 { 0.0 } else { 0.5 };
            ring_start.push(positions.len());
            ring_len.push(count);
            ring_phase.push(phase);
            // The equator ring is placed exactly at z = 0 (cos(π/2) is not exactly 0 in floats).
            let z = if i == rings { 0.0 } else { r * theta.cos() };
            let rho = r * theta.sin();
            for k in 0..count {
                let phi = TAU * (k as f64 + phase) / count as f64;
                positions.push(Vector3::new(rho * phi.cos(), rho * phi.sin(), z));
            }
        }

        let mut triangles = Vec::new();
        for i in 1..=rings {
            zip_rings(
                (ring_start[i - 1], ring_len[i - 1], ring_phase[i - 1]),
                (ring_start[i], ring_len[i], ring_phase[i]),
                &mut triangles,
            );
        }
        Ok(TriMesh::new(positions, triangles))
    }
}

/// Triangulates the band between an inner ring `a` (nearer the pole) and an outer ring `b`, each
/// given as (first vertex, vertex count, phase in steps). Walks both rings by increasing angle
/// and always advances on the ring whose next vertex comes first, which keeps every triangle
/// spanning at most one step of each ring. Triangles are counter-clockwise seen from outside.
fn zip_rings(a: (usize, usize, f64), b: (usize, usize, f64), out: &mut Vec<[u32; 3]>) {
    let (a0, an, aphase) = a;
    let (b0, bn, bphase) = b;
    let angle = |k: usize, n: usize, phase: f64| TAU * (k as f64 + phase) / n as f64;
    let vertex = |start: usize, n: usize, k: usize| (start + k % n) as u32;
    // Start each ring at its vertex of smallest angle ≥ 0; both walks then cover one full turn.
    let (mut p, mut q) = (0usize, 0usize);
    while p < an || q < bn {
        let next_a = if p < an {
            angle(p + 1, an, aphase)
        } else {
            f64::INFINITY
        };
        let next_b = if q < bn {
            angle(q + 1, bn, bphase)
        } else {
            f64::INFINITY
        };
        let (ap, bq) = (vertex(a0, an, p), vertex(b0, bn, q));
        if an > 1 && next_a <= next_b {
            out.push([ap, bq, vertex(a0, an, p + 1)]);
            p += 1;
        } else {
            out.push([ap, bq, vertex(b0, bn, q + 1)]);
            q += 1;
            if an == 1 && q == bn {
                // The pole is a single vertex: the band is a fan, done after one turn of `b`.
                p = an;
            }
        }
    }
}

/// Appends the triangles of a `(nu + 1) × (nv + 1)` vertex grid (vertex `(i, j)` at index
/// `j * (nu + 1) + i`), with the diagonal alternating in a checkerboard so the mesh has no
/// preferred direction. Counter-clockwise when (u, v, normal) is right-handed.
fn grid_triangles(nu: usize, nv: usize, out: &mut Vec<[u32; 3]>) {
    let id = |i: usize, j: usize| (j * (nu + 1) + i) as u32;
    for j in 0..nv {
        for i in 0..nu {
            let (v00, v10, v11, v01) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            if (i + j) % 2 == 0 {
                out.push([v00, v10, v11]);
                out.push([v00, v11, v01]);
            } else {
                out.push([v00, v10, v01]);
                out.push([v10, v11, v01]);
            }
        }
    }
}

impl TriplePeak {
    /// Relative distance of the peak centres from the centre of the square.
    const PEAK_ORBIT: f64 = 0.22;
    /// Relative radius of a peak's foot.
    const PEAK_RADIUS: f64 = 0.17;

    pub fn build(&self) -> Result<TriMesh, MeshError> {
        let size = positive("triple-peak", "size_mm", self.size_mm)?;
        let height = positive("triple-peak", "height_mm", self.height_mm)?;
        let h = positive("triple-peak", "edge_mm", self.edge_mm)?;
        let n = segments(size, h, 4);
        check_size("triple-peak", 2.0 * (n as f64) * (n as f64))?;
        let step = size / n as f64;
        let half = 0.5 * size;

        // Peak centres at 90°, 210° and 330°, snapped to grid nodes so each tip is a vertex (a
        // tip inside a triangle would be flattened away and the closed isocurves with it).
        let snap = |x: f64| ((x + half) / step).round() * step - half;
        let centres: Vec<(f64, f64)> = [90.0f64, 210.0, 330.0]
            .iter()
            .map(|deg| {
                let a = deg.to_radians();
                let orbit = Self::PEAK_ORBIT * size;
                (snap(orbit * a.cos()), snap(orbit * a.sin()))
            })
            .collect();
        let foot = Self::PEAK_RADIUS * size;
        // A quadratic profile: a sharp conical tip (slope 2·height/foot) that meets the plane
        // tangentially at the foot, so only the tips are singular.
        let z = |x: f64, y: f64| {
            centres
                .iter()
                .map(|&(cx, cy)| {
                    let d = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt() / foot;
                    if d < 1.0 {
                        height * (1.0 - d) * (1.0 - d)
                    } else {
                        0.0
                    }
                })
                .fold(0.0, f64::max)
        };

        let mut positions = Vec::with_capacity((n + 1) * (n + 1));
        for j in 0..=n {
            for i in 0..=n {
                let x = i as f64 * step - half;
                let y = j as f64 * step - half;
                positions.push(Vector3::new(x, y, z(x, y)));
            }
        }
        let mut triangles = Vec::with_capacity(2 * n * n);
        grid_triangles(n, n, &mut triangles);
        Ok(TriMesh::new(positions, triangles))
    }
}

impl Sleeve {
    pub fn build(&self) -> Result<TriMesh, MeshError> {
        let length = positive("sleeve", "length_mm", self.length_mm)?;
        let r0 = positive("sleeve", "radius_start_mm", self.radius_start_mm)?;
        let r1 = positive("sleeve", "radius_end_mm", self.radius_end_mm)?;
        let h = positive("sleeve", "edge_mm", self.edge_mm)?;
        let slant = (length * length + (r1 - r0).powi(2)).sqrt();
        // Same vertex count on every ring (the seam must be a straight vertex line); sized for
        // the mean circumference so neither end gets very stretched triangles.
        let nu = segments(TAU * 0.5 * (r0 + r1), h, 3);
        let nv = segments(slant, h, 1);
        check_size("sleeve", 2.0 * nu as f64 * nv as f64)?;

        // nu + 1 columns: column nu sits at the same place as column 0 but is a separate vertex,
        // which is what makes the seam a cut (boundary) rather than a closed tube.
        let mut positions = Vec::with_capacity((nu + 1) * (nv + 1));
        for j in 0..=nv {
            let t = j as f64 / nv as f64;
            let radius = r0 + (r1 - r0) * t;
            for i in 0..=nu {
                let phi = TAU * i as f64 / nu as f64;
                let (s, c) = if i == nu { (0.0, 1.0) } else { phi.sin_cos() };
                positions.push(Vector3::new(radius * c, radius * s, length * t));
            }
        }
        let mut triangles = Vec::with_capacity(2 * nu * nv);
        grid_triangles(nu, nv, &mut triangles);
        Ok(TriMesh::new(positions, triangles))
    }
}

impl Sheet {
    pub fn build(&self) -> Result<TriMesh, MeshError> {
        let w = positive("sheet", "width_mm", self.width_mm)?;
        let ht = positive("sheet", "height_mm", self.height_mm)?;
        let h = positive("sheet", "edge_mm", self.edge_mm)?;
        let nu = segments(w, h, 1);
        let nv = segments(ht, h, 1);
        check_size("sheet", 2.0 * nu as f64 * nv as f64)?;
        let mut positions = Vec::with_capacity((nu + 1) * (nv + 1));
        for j in 0..=nv {
            for i in 0..=nu {
                positions.push(Vector3::new(
                    w * i as f64 / nu as f64,
                    ht * j as f64 / nv as f64,
                    0.0,
                ));
            }
        }
        let mut triangles = Vec::with_capacity(2 * nu * nv);
        grid_triangles(nu, nv, &mut triangles);
        Ok(TriMesh::new(positions, triangles))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_shapes() -> Vec<Shape> {
        vec![
            Shape::Hemisphere(Hemisphere::default()),
            Shape::TriplePeak(TriplePeak::default()),
            Shape::Sleeve(Sleeve::default()),
            Shape::Sheet(Sheet::default()),
        ]
    }

    /// Smallest angle (degrees) of any triangle.
    fn min_angle_deg(mesh: &TriMesh) -> f64 {
        (0..mesh.triangle_count())
            .flat_map(|t| {
                let p = mesh.corners(t);
                (0..3).map(move |k| {
                    let u = p[(k + 1) % 3] - p[k];
                    let v = p[(k + 2) % 3] - p[k];
                    u.angle(&v).to_degrees()
                })
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn parses_from_garment_table() {
        let shape: Shape =
            toml::from_str("shape = \"hemisphere\"\nradius_mm = 50.0\n").expect("valid toml");
        assert_eq!(
            shape,
            Shape::Hemisphere(Hemisphere {
                radius_mm: 50.0,
                edge_mm: 4.0
            })
        );
        let shape: Shape =
            toml::from_str("shape = \"triple-peak\"\nheight_mm = 30.0\n").expect("valid toml");
        assert_eq!(shape.name(), "triple-peak");
        assert!(toml::from_str::<Shape>("shape = \"torus\"\n").is_err());
    }

    #[test]
    fn shapes_are_deterministic_and_well_shaped() {
        for shape in all_shapes() {
            let a = shape.build().expect("default parameters are valid");
            let b = shape.build().expect("default parameters are valid");
            assert_eq!(a, b, "{}", shape.name());
            let min = min_angle_deg(&a);
            assert!(min > 10.0, "{}: smallest angle {min:.1}°", shape.name());
            assert!(a.triangle_count() > 1000, "{}", shape.name());
        }
    }

    #[test]
    fn triangles_face_outwards() {
        let hemi = Hemisphere::default().build().expect("valid");
        for t in 0..hemi.triangle_count() {
            let [a, b, c] = hemi.corners(t);
            let n = (b - a).cross(&(c - a));
            assert!(
                n.dot(&(a + b + c)) > 0.0,
                "hemisphere face {t} points inwards"
            );
        }
        let sleeve = Sleeve::default().build().expect("valid");
        for t in 0..sleeve.triangle_count() {
            let [a, b, c] = sleeve.corners(t);
            let n = (b - a).cross(&(c - a));
            let radial = Vector3::new(a.x + b.x + c.x, a.y + b.y + c.y, 0.0);
            assert!(n.dot(&radial) > 0.0, "sleeve face {t} points inwards");
        }
        for shape in [
            Shape::Sheet(Sheet::default()),
            Shape::TriplePeak(TriplePeak::default()),
        ] {
            let mesh = shape.build().expect("valid");
            for t in 0..mesh.triangle_count() {
                let [a, b, c] = mesh.corners(t);
                assert!((b - a).cross(&(c - a)).z > 0.0, "{} face {t}", shape.name());
            }
        }
    }

    #[test]
    fn hemisphere_area_and_radius() {
        let hemi = Hemisphere {
            radius_mm: 80.0,
            edge_mm: 2.0,
        }
        .build()
        .expect("valid");
        for p in &hemi.positions {
            assert!((p.norm() - 80.0).abs() < 1e-9);
            assert!(p.z >= 0.0);
        }
        let exact = TAU * 80.0 * 80.0;
        assert!((hemi.area() - exact).abs() / exact < 0.01);
    }

    #[test]
    fn rejects_bad_parameters() {
        let bad = [
            Shape::Hemisphere(Hemisphere {
                radius_mm: -1.0,
                ..Default::default()
            }),
            Shape::Sheet(Sheet {
                edge_mm: f64::NAN,
                ..Default::default()
            }),
            Shape::Sleeve(Sleeve {
                radius_end_mm: 0.0,
                ..Default::default()
            }),
            Shape::TriplePeak(TriplePeak {
                height_mm: f64::INFINITY,
                ..Default::default()
            }),
        ];
        for shape in bad {
            assert!(matches!(
                shape.build(),
                Err(MeshError::InvalidShapeParameter { .. })
            ));
        }
        let huge = Shape::Sheet(Sheet {
            edge_mm: 1e-4,
            ..Default::default()
        });
        assert!(matches!(huge.build(), Err(MeshError::ShapeTooFine { .. })));
    }
}
