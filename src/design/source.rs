//! `[knitting.source]`: where the geodesic field starts, as the user writes it (paper §4.1).
//! Resolving it onto a mesh is the field stage's work (`field::source`).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// The geodesic source, as written in `[knitting.source]` (exactly one key).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SourceTable", into = "SourceTable")]
pub enum FieldSource {
    /// `boundary = true`: the whole boundary of the garment.
    Boundary,
    /// `vertices = [..]`: a chain of mesh vertices joined by edges (one vertex = a point).
    Vertices(Vec<u32>),
    /// `plane = { point, normal }`: the mesh's intersection with a plane. The field is signed:
    /// negative on the side the normal points away from.
    Plane {
        point: Vector3<f64>,
        normal: Vector3<f64>,
    },
    /// `point = [x, y, z]`: the boundary point nearest to this position.
    Point(Vector3<f64>),
}

/// The TOML shape of [`FieldSource`]: every key optional, exactly one must be given.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SourceTable {
    #[serde(skip_serializing_if = "Option::is_none")]
    boundary: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    vertices: Option<Vec<u32>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    plane: Option<PlaneTable>,
    #[serde(skip_serializing_if = "Option::is_none")]
    point: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlaneTable {
    point: [f64; 3],
    normal: [f64; 3],
}

impl TryFrom<SourceTable> for FieldSource {
    type Error = String;

    fn try_from(t: SourceTable) -> Result<Self, String> {
        let given = [
            t.boundary.is_some(),
            t.vertices.is_some(),
            t.plane.is_some(),
            t.point.is_some(),
        ]
        .iter()
        .filter(|&&g| g)
        .count();
        if given != 1 {
            return Err(format!(
                "give exactly one of `boundary`, `vertices`, `plane`, `point` ({given} given)"
            ));
        }
        let source = if let Some(b) = t.boundary {
            if !b {
                return Err(
                    "`boundary = false` names no source; use `boundary = true` or another key"
                        .into(),
                );
            }
            FieldSource::Boundary
        } else if let Some(v) = t.vertices {
            FieldSource::Vertices(v)
        } else if let Some(p) = t.plane {
            FieldSource::Plane {
                point: p.point.into(),
                normal: p.normal.into(),
            }
        } else if let Some(p) = t.point {
            FieldSource::Point(p.into())
        } else {
            unreachable!("exactly one key was counted above")
        };
        source.validate()?;
        Ok(source)
    }
}

impl From<FieldSource> for SourceTable {
    fn from(s: FieldSource) -> SourceTable {
        let mut t = SourceTable::default();
        match s {
            FieldSource::Boundary => t.boundary = Some(true),
            FieldSource::Vertices(v) => t.vertices = Some(v),
            FieldSource::Plane { point, normal } => {
                t.plane = Some(PlaneTable {
                    point: point.into(),
                    normal: normal.into(),
                })
            }
            FieldSource::Point(p) => t.point = Some(p.into()),
        }
        t
    }
}

impl FieldSource {
    /// Checks what can be checked without a mesh: finite coordinates, a non-zero normal, a
    /// non-empty vertex list.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |v: &Vector3<f64>| v.iter().all(|c| c.is_finite());
        let invalid = |reason: &str| Err(reason.to_string());
        match self {
            FieldSource::Boundary => Ok(()),
            FieldSource::Vertices(v) if v.is_empty() => invalid("`vertices` is empty"),
            FieldSource::Vertices(_) => Ok(()),
            FieldSource::Plane { point, normal } => {
                if !finite(point) || !finite(normal) {
                    invalid("`plane` has a coordinate that is not a finite number")
                } else if normal.norm() == 0.0 {
                    invalid("`plane.normal` is the zero vector")
                } else {
                    Ok(())
                }
            }
            FieldSource::Point(p) if !finite(p) => {
                invalid("`point` has a coordinate that is not a finite number")
            }
            FieldSource::Point(_) => Ok(()),
        }
    }

    /// Whether the field from this source is signed (negative on one side).
    pub fn is_signed(&self) -> bool {
        matches!(self, FieldSource::Plane { .. })
    }
}
