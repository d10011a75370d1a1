//! The material distribution: a material level (0 firm, 1 medium, 2 soft) per garment triangle.
//!
//! For now the design paints it (`[material]` in `design.toml`); the inverse-design stage will
//! later produce the same per-triangle levels by simulation.

use serde::{Deserialize, Serialize};

/// `[material]` of `design.toml`. Later regions win over earlier ones.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Level of every triangle no region covers: 0 firm, 1 medium, 2 soft.
    #[serde(default)]
    pub default_level: u8,
    #[serde(default, rename = "region")]
    pub regions: Vec<MaterialRegion>,
}

/// One painted region (`[[material.region]]`): a level and exactly one selector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialRegion {
    pub level: u8,
    #[serde(default)]
    pub sphere: Option<Sphere>,
    #[serde(default)]
    pub r#box: Option<BoxRegion>,
    #[serde(default)]
    pub faces: Option<Vec<u32>>,
    #[serde(default)]
    pub group: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sphere {
    pub center: [f64; 3],
    pub radius_mm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxRegion {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

use crate::mesh::TriMesh;

use crate::material::MAX_LEVEL;

/// Errors of the material distribution.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum MaterialError {
    #[error("[material] default_level = {level} is above the highest level {max}")]
    #[diagnostic(help("material levels are 0 firm, 1 medium, 2 soft"))]
    DefaultLevelOutOfRange { level: u8, max: u8 },

    #[error("[[material.region]] #{region}: level {level} is above the highest level {max}")]
    #[diagnostic(help("material levels are 0 firm, 1 medium, 2 soft"))]
    LevelOutOfRange { region: usize, level: u8, max: u8 },

    #[error("[[material.region]] #{region} has {count} selectors ({names}); it needs exactly one")]
    #[diagnostic(help(
        "give one of sphere = {{..}}, box = {{..}}, faces = [..] or group = \"..\" per region; use several regions to combine"
    ))]
    SelectorCount {
        region: usize,
        count: usize,
        names: String,
    },

    #[error("[[material.region]] #{region}: face {face} is out of range (the mesh has {triangles} triangles)")]
    #[diagnostic(help("face indices count triangles from 0 in the order of the OBJ file"))]
    FaceOutOfRange {
        region: usize,
        face: u32,
        triangles: usize,
    },

    #[error("[[material.region]] #{region}: the mesh has no group `{group}`{}", known_groups(.known))]
    #[diagnostic(help("group names come from the OBJ's `g`/`o` lines and are case-sensitive"))]
    UnknownGroup {
        region: usize,
        group: String,
        known: Vec<String>,
    },

    #[error("[[material.region]] #{region}: {what}")]
    #[diagnostic(help(
        "a sphere needs a positive finite radius; a box needs min ≤ max on every axis"
    ))]
    BadShape { region: usize, what: String },
}

fn known_groups(known: &[String]) -> String {
    if known.is_empty() {
        " (it has no groups)".to_string()
    } else {
        format!(" (it has: {})", known.join(", "))
    }
}

impl MaterialRegion {
    fn selector_names(&self) -> Vec<&'static str> {
        let mut names = Vec::new();
        if self.sphere.is_some() {
            names.push("sphere");
        }
        if self.r#box.is_some() {
            names.push("box");
        }
        if self.faces.is_some() {
            names.push("faces");
        }
        if self.group.is_some() {
            names.push("group");
        }
        names
    }
}

impl MaterialSpec {
    /// A uniform distribution.
    pub fn uniform(level: u8) -> MaterialSpec {
        MaterialSpec {
            default_level: level,
            regions: Vec::new(),
        }
    }

    /// Checks levels and selectors without a mesh (group names and face ranges need the mesh:
    /// [`MaterialSpec::levels`] checks those too).
    pub fn validate(&self) -> Result<(), MaterialError> {
        if self.default_level > MAX_LEVEL {
            return Err(MaterialError::DefaultLevelOutOfRange {
                level: self.default_level,
                max: MAX_LEVEL,
            });
        }
        for (k, r) in self.regions.iter().enumerate() {
            let region = k + 1;
            if r.level > MAX_LEVEL {
                return Err(MaterialError::LevelOutOfRange {
                    region,
                    level: r.level,
                    max: MAX_LEVEL,
                });
            }
            let names = r.selector_names();
            if names.len() != 1 {
                return Err(MaterialError::SelectorCount {
                    region,
                    count: names.len(),
                    names: if names.is_empty() {
                        "none".to_string()
                    } else {
                        names.join(", ")
                    },
                });
            }
            if let Some(s) = &r.sphere {
                let finite = s.center.iter().all(|c| c.is_finite());
                if !(finite && s.radius_mm.is_finite() && s.radius_mm > 0.0) {
                    return Err(MaterialError::BadShape {
                        region,
                        what: format!(
                            "sphere center {:?} radius {} mm is not a sphere",
                            s.center, s.radius_mm
                        ),
                    });
                }
            }
            if let Some(b) = &r.r#box {
                let ok = (0..3)
                    .all(|a| b.min[a].is_finite() && b.max[a].is_finite() && b.min[a] <= b.max[a]);
                if !ok {
                    return Err(MaterialError::BadShape {
                        region,
                        what: format!("box min {:?} max {:?} is empty or not finite", b.min, b.max),
                    });
                }
            }
        }
        Ok(())
    }

    /// The material level of every triangle of `mesh`: `default_level`, then each region in
    /// order painting the triangles it selects (later regions win). Spheres and boxes select a
    /// triangle by its centroid.
    pub fn levels(&self, mesh: &TriMesh) -> Result<Vec<u8>, MaterialError> {
        self.validate()?;
        let n = mesh.triangle_count();
        let mut levels = vec![self.default_level; n];
        let centroid = |t: usize| {
            let [a, b, c] = mesh.corners(t);
            (a + b + c) / 3.0
        };
        for (k, r) in self.regions.iter().enumerate() {
            let region = k + 1;
            if let Some(s) = &r.sphere {
                let center = nalgebra::Vector3::from(s.center);
                for (t, level) in levels.iter_mut().enumerate() {
                    if (centroid(t) - center).norm() <= s.radius_mm {
                        *level = r.level;
                    }
                }
            } else if let Some(b) = &r.r#box {
                for (t, level) in levels.iter_mut().enumerate() {
                    let c = centroid(t);
                    if (0..3).all(|a| b.min[a] <= c[a] && c[a] <= b.max[a]) {
                        *level = r.level;
                    }
                }
            } else if let Some(faces) = &r.faces {
                for &face in faces {
                    let slot =
                        levels
                            .get_mut(face as usize)
                            .ok_or(MaterialError::FaceOutOfRange {
                                region,
                                face,
                                triangles: n,
                            })?;
                    *slot = r.level;
                }
            } else if let Some(group) = &r.group {
                let g = mesh
                    .group_names
                    .iter()
                    .position(|name| name == group)
                    .ok_or_else(|| MaterialError::UnknownGroup {
                        region,
                        group: group.clone(),
                        known: mesh.group_names.clone(),
                    })?;
                for (level, &fg) in levels.iter_mut().zip(&mesh.face_groups) {
                    if fg as usize == g {
                        *level = r.level;
                    }
                }
            }
        }
        Ok(levels)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// Two triangles side by side along x, in groups "left" and "right".
    fn two_triangles() -> TriMesh {
        let p = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(10.0, 0.0, 0.0),
            Vector3::new(0.0, 10.0, 0.0),
            Vector3::new(100.0, 0.0, 0.0),
            Vector3::new(110.0, 0.0, 0.0),
            Vector3::new(100.0, 10.0, 0.0),
        ];
        let mut m = TriMesh::new(p, vec![[0, 1, 2], [3, 4, 5]]);
        m.face_groups = vec![0, 1];
        m.group_names = vec!["left".into(), "right".into()];
        m
    }

    fn parse(text: &str) -> MaterialSpec {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn selectors_paint_in_order() {
        let m = two_triangles();
        assert_eq!(MaterialSpec::uniform(1).levels(&m).unwrap(), vec![1, 1]);
        let spec = parse(
            r#"
default_level = 0
[[region]]
level = 2
sphere = { center = [0.0, 0.0, 0.0], radius_mm = 20.0 }
[[region]]
level = 1
box = { min = [90.0, -1.0, -1.0], max = [120.0, 20.0, 1.0] }
"#,
        );
        assert_eq!(spec.levels(&m).unwrap(), vec![2, 1]);
        let spec =
            parse("[[region]]\nlevel = 2\ngroup = \"right\"\n[[region]]\nlevel = 1\nfaces = [1]\n");
        assert_eq!(spec.levels(&m).unwrap(), vec![0, 1]);
    }

    #[test]
    fn bad_specs_are_rejected() {
        let m = two_triangles();
        let err = parse("default_level = 3").levels(&m).unwrap_err();
        assert!(matches!(
            err,
            MaterialError::DefaultLevelOutOfRange { level: 3, .. }
        ));
        let err = parse("[[region]]\nlevel = 5\nfaces = [0]")
            .levels(&m)
            .unwrap_err();
        assert!(matches!(
            err,
            MaterialError::LevelOutOfRange { region: 1, .. }
        ));
        let err = parse("[[region]]\nlevel = 1").levels(&m).unwrap_err();
        assert!(matches!(err, MaterialError::SelectorCount { count: 0, .. }));
        let err = parse("[[region]]\nlevel = 1\nfaces = [0]\ngroup = \"left\"")
            .levels(&m)
            .unwrap_err();
        assert!(
            matches!(err, MaterialError::SelectorCount { count: 2, .. }),
            "{err}"
        );
        let err = parse("[[region]]\nlevel = 1\nfaces = [0, 7]")
            .levels(&m)
            .unwrap_err();
        assert!(matches!(
            err,
            MaterialError::FaceOutOfRange {
                face: 7,
                triangles: 2,
                ..
            }
        ));
        let err = parse("[[region]]\nlevel = 1\ngroup = \"sleeve\"")
            .levels(&m)
            .unwrap_err();
        assert!(err.to_string().contains("left, right"), "{err}");
        let err =
            parse("[[region]]\nlevel = 1\nsphere = { center = [0.0, 0.0, 0.0], radius_mm = -1.0 }")
                .levels(&m)
                .unwrap_err();
        assert!(matches!(err, MaterialError::BadShape { .. }));
        let err =
            parse("[[region]]\nlevel = 1\nbox = { min = [1.0, 0.0, 0.0], max = [0.0, 1.0, 1.0] }")
                .levels(&m)
                .unwrap_err();
        assert!(matches!(err, MaterialError::BadShape { .. }));
    }
}
