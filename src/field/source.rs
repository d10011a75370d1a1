//! Where the geodesic field starts: the `[knitting.source]` table and its resolution onto a mesh.

use nalgebra::Vector3;

use super::FieldError;
use crate::mesh::{Adjacency, TriMesh};

pub use crate::design::FieldSource;

// `FieldSource` is what the user wrote (`design` owns it); resolving it onto a mesh is the
// field's work, so that part of its impl lives here.
impl FieldSource {
    /// Resolves the source on `mesh` into vertices, edges and edge points.
    pub fn resolve(
        &self,
        mesh: &TriMesh,
        adjacency: &Adjacency,
    ) -> Result<ResolvedSource, FieldError> {
        self.validate()
            .map_err(|reason| FieldError::InvalidSource { reason })?;
        let mut resolved = ResolvedSource::default();
        match self {
            FieldSource::Boundary => {
                for (e, &edge) in adjacency.edges.iter().enumerate() {
                    if adjacency.is_boundary_edge(e as u32) {
                        resolved.vertices.extend(edge);
                        resolved.edges.push(edge);
                    }
                }
                if resolved.edges.is_empty() {
                    return Err(FieldError::SourceNotOnSurface {
                        reason: "`boundary = true` but the mesh is closed (it has no boundary)"
                            .into(),
                    });
                }
            }
            FieldSource::Vertices(chain) => {
                let n = mesh.vertex_count();
                for (position, &index) in chain.iter().enumerate() {
                    if index as usize >= n {
                        return Err(FieldError::SourceVertexOutOfRange {
                            index,
                            position,
                            vertex_count: n,
                        });
                    }
                }
                for (position, pair) in chain.windows(2).enumerate() {
                    let (a, b) = (pair[0], pair[1]);
                    if a == b {
                        continue;
                    }
                    if adjacency.edge_index(a, b).is_none() {
                        return Err(FieldError::SourceChainBroken {
                            a,
                            b,
                            position,
                            next: position + 1,
                        });
                    }
                    resolved.edges.push([a.min(b), a.max(b)]);
                }
                resolved.vertices.extend(chain.iter().copied());
            }
            FieldSource::Plane { point, normal } => {
                let unit = normal.normalize();
                resolved.plane = Some((*point, unit));
                let side = |v: u32| (mesh.positions[v as usize] - point).dot(&unit);
                // The crossing is stored per face in barycentric coordinates, so it stays the
                // same curve on any mesh with the same faces (a cut copy, the inverse geometry)
                // instead of being re-intersected with the plane there.
                for (f, tri) in mesh.triangles.iter().enumerate() {
                    let sides = tri.map(side);
                    let mut ends: Vec<[f64; 3]> = Vec::with_capacity(3);
                    for k in 0..3 {
                        let (s0, s1) = (sides[k], sides[(k + 1) % 3]);
                        let mut bary = [0.0; 3];
                        if s0 == 0.0 {
                            resolved.vertices.push(tri[k]);
                            bary[k] = 1.0;
                            ends.push(bary);
                        } else if s1 != 0.0 && (s0 < 0.0) != (s1 < 0.0) {
                            let t = s0 / (s0 - s1);
                            bary[k] = 1.0 - t;
                            bary[(k + 1) % 3] = t;
                            ends.push(bary);
                        }
                    }
                    if ends.len() >= 2 {
                        resolved.face_segments.push((f as u32, [ends[0], ends[1]]));
                    }
                }
                let crosses = !resolved.face_segments.is_empty() || !resolved.vertices.is_empty();
                if !crosses {
                    return Err(FieldError::SourceNotOnSurface {
                        reason: format!(
                            "the plane through ({:.3}, {:.3}, {:.3}) with normal ({:.3}, {:.3}, {:.3}) does not cross the mesh",
                            point.x, point.y, point.z, unit.x, unit.y, unit.z
                        ),
                    });
                }
            }
            FieldSource::Point(target) => {
                let mut best: Option<(f64, [u32; 2], f64)> = None;
                for (e, &[a, b]) in adjacency.edges.iter().enumerate() {
                    if !adjacency.is_boundary_edge(e as u32) {
                        continue;
                    }
                    let (pa, pb) = (mesh.positions[a as usize], mesh.positions[b as usize]);
                    let ab = pb - pa;
                    let t = ((target - pa).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                    let d = (pa + ab * t - target).norm();
                    // Strictly smaller wins, so the first (lowest) edge is kept on ties.
                    if best.is_none_or(|(bd, _, _)| d < bd) {
                        best = Some((d, [a, b], t));
                    }
                }
                let Some((offset, [a, b], t)) = best else {
                    return Err(FieldError::SourceNotOnSurface {
                        reason: "`point` needs a boundary, but the mesh is closed".into(),
                    });
                };
                resolved.point_offset_mm = offset;
                // Snap to an end vertex when the point is (numerically) there.
                if t <= 1e-9 {
                    resolved.vertices.push(a);
                } else if t >= 1.0 - 1e-9 {
                    resolved.vertices.push(b);
                } else {
                    resolved.edge_points.push(([a, b], t));
                }
            }
        }
        resolved.vertices.sort_unstable();
        resolved.vertices.dedup();
        resolved.edges.sort_unstable();
        resolved.edges.dedup();
        Ok(resolved)
    }
}

/// A source resolved on a particular mesh, in that mesh's vertex indices.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ResolvedSource {
    /// Vertices at distance zero (sorted).
    pub vertices: Vec<u32>,
    /// Edges `[low, high]` that are entirely source (sorted).
    pub edges: Vec<[u32; 2]>,
    /// Points on edges: `([a, b], t)` is `a + t·(b − a)`.
    pub edge_points: Vec<([u32; 2], f64)>,
    /// Source segments inside faces: `(face, [start, end])` in barycentric coordinates of the
    /// face's corners (plane crossings). Face indices and corner order survive cutting.
    pub face_segments: Vec<(u32, [[f64; 3]; 2])>,
    /// The plane (point, unit normal) of a plane source: only the sign of the field uses it.
    pub plane: Option<(Vector3<f64>, Vector3<f64>)>,
    /// For a `point` source, how far the given position is from the boundary point used (mm).
    pub point_offset_mm: f64,
}

impl ResolvedSource {
    /// The same source on a mesh derived by cutting, where `origin[v]` is the vertex of this
    /// source's mesh that cut vertex `v` was copied from: copies of source vertices are
    /// sources, and so are the cut mesh's edges between copies of a source edge's ends.
    pub fn remap(&self, origin: &[u32], adjacency: &Adjacency) -> ResolvedSource {
        let mut out = ResolvedSource {
            plane: self.plane,
            face_segments: self.face_segments.clone(),
            point_offset_mm: self.point_offset_mm,
            ..Default::default()
        };
        for (v, &o) in origin.iter().enumerate() {
            if self.vertices.binary_search(&o).is_ok() {
                out.vertices.push(v as u32);
            }
        }
        for &[a, b] in &adjacency.edges {
            let (oa, ob) = (origin[a as usize], origin[b as usize]);
            if self.edges.binary_search(&[oa.min(ob), oa.max(ob)]).is_ok() {
                out.edges.push([a, b]);
            }
            for &([pa, pb], t) in &self.edge_points {
                if (oa, ob) == (pa, pb) {
                    out.edge_points.push(([a, b], t));
                } else if (oa, ob) == (pb, pa) {
                    out.edge_points.push(([a, b], 1.0 - t));
                }
            }
        }
        out
    }

    /// Signed side of a position for a plane source (0 for other sources).
    pub fn side(&self, p: &Vector3<f64>) -> f64 {
        match self.plane {
            Some((point, normal)) => (p - point).dot(&normal),
            None => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::{Deserialize, Serialize};

    #[derive(Deserialize)]
    struct Wrapper {
        source: FieldSource,
    }

    fn parse(text: &str) -> Result<FieldSource, toml::de::Error> {
        toml::from_str::<Wrapper>(text).map(|w| w.source)
    }

    #[test]
    fn parses_each_form() {
        assert_eq!(
            parse("[source]\nboundary = true").expect("valid"),
            FieldSource::Boundary
        );
        assert_eq!(
            parse("[source]\nvertices = [0, 5, 9]").expect("valid"),
            FieldSource::Vertices(vec![0, 5, 9])
        );
        assert_eq!(
            parse("[source]\nplane = { point = [0,0,0], normal = [1,0,0] }").expect("valid"),
            FieldSource::Plane {
                point: Vector3::zeros(),
                normal: Vector3::x()
            }
        );
        assert_eq!(
            parse("[source]\npoint = [1.0, 2.0, 3.5]").expect("valid"),
            FieldSource::Point(Vector3::new(1.0, 2.0, 3.5))
        );
    }

    #[test]
    fn rejects_bad_tables() {
        for text in [
            "[source]\n",
            "[source]\nboundary = true\npoint = [0,0,0]",
            "[source]\nboundary = false",
            "[source]\nvertices = []",
            "[source]\nplane = { point = [0,0,0], normal = [0,0,0] }",
            "[source]\npoint = [0, nan, 0]",
            "[source]\nboundry = true",
        ] {
            assert!(parse(text).is_err(), "accepted: {text}");
        }
        let err = parse("[source]\nboundary = true\npoint = [0,0,0]")
            .expect_err("two keys")
            .to_string();
        assert!(err.contains("exactly one"), "{err}");
    }

    #[test]
    fn round_trips_through_toml() {
        let s = FieldSource::Plane {
            point: Vector3::new(1.0, 0.0, 0.0),
            normal: Vector3::y(),
        };
        #[derive(Serialize)]
        struct W<'a> {
            source: &'a FieldSource,
        }
        let text = toml::to_string(&W { source: &s }).expect("serialises");
        assert_eq!(parse(&text).expect("parses back"), s);
    }
}
