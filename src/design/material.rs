//! The material distribution: a material level (0 firm, 1 medium, 2 soft) per garment triangle.
//!
//! The design paints it (`[material]` in `design.toml`), or the inverse design of `[elastic]`
//! computes it by simulation (paper §3.1); there the painted regions stay fixed. The region
//! selectors (sphere, box, faces, group) are shared with the sliding region Ω of `[elastic]`.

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

/// A region without a level (`[[elastic.sliding_region]]`): exactly one selector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    #[serde(default)]
    pub sphere: Option<Sphere>,
    #[serde(default)]
    pub r#box: Option<BoxRegion>,
    #[serde(default)]
    pub faces: Option<Vec<u32>>,
    #[serde(default)]
    pub group: Option<String>,
}

/// The one selector of a region, checked.
#[derive(Debug, Clone, Copy)]
enum Selector<'a> {
    Sphere(&'a Sphere),
    Box(&'a BoxRegion),
    Faces(&'a [u32]),
    Group(&'a str),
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

    #[error("[[{table}]] #{region} has {count} selectors ({names}); it needs exactly one")]
    #[diagnostic(help(
        "give one of sphere = {{..}}, box = {{..}}, faces = [..] or group = \"..\" per region; use several regions to combine"
    ))]
    SelectorCount {
        table: &'static str,
        region: usize,
        count: usize,
        names: String,
    },

    #[error(
        "[[{table}]] #{region}: face {face} is out of range (the mesh has {triangles} triangles)"
    )]
    #[diagnostic(help("face indices count triangles from 0 in the order of the OBJ file"))]
    FaceOutOfRange {
        table: &'static str,
        region: usize,
        face: u32,
        triangles: usize,
    },

    #[error("[[{table}]] #{region}: the mesh has no group `{group}`{}", known_groups(.known))]
    #[diagnostic(help("group names come from the OBJ's `g`/`o` lines and are case-sensitive"))]
    UnknownGroup {
        table: &'static str,
        region: usize,
        group: String,
        known: Vec<String>,
    },

    #[error("[[{table}]] #{region}: {what}")]
    #[diagnostic(help(
        "a sphere needs a positive finite radius; a box needs min ≤ max on every axis"
    ))]
    BadShape {
        table: &'static str,
        region: usize,
        what: String,
    },
}

fn known_groups(known: &[String]) -> String {
    if known.is_empty() {
        " (it has no groups)".to_string()
    } else {
        format!(" (it has: {})", known.join(", "))
    }
}

/// The table name used in messages about material regions.
const MATERIAL_TABLE: &str = "material.region";

/// The selectors a region names, in a fixed order.
fn selectors<'a>(
    sphere: &'a Option<Sphere>,
    r#box: &'a Option<BoxRegion>,
    faces: &'a Option<Vec<u32>>,
    group: &'a Option<String>,
) -> Vec<(&'static str, Selector<'a>)> {
    let mut found = Vec::new();
    if let Some(s) = sphere {
        found.push(("sphere", Selector::Sphere(s)));
    }
    if let Some(b) = r#box {
        found.push(("box", Selector::Box(b)));
    }
    if let Some(f) = faces {
        found.push(("faces", Selector::Faces(f)));
    }
    if let Some(g) = group {
        found.push(("group", Selector::Group(g)));
    }
    found
}

/// Exactly one selector, with a sound shape.
fn one_selector<'a>(
    table: &'static str,
    region: usize,
    found: Vec<(&'static str, Selector<'a>)>,
) -> Result<Selector<'a>, MaterialError> {
    if found.len() != 1 {
        return Err(MaterialError::SelectorCount {
            table,
            region,
            count: found.len(),
            names: if found.is_empty() {
                "none".to_string()
            } else {
                found.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
            },
        });
    }
    let selector = found[0].1;
    match selector {
        Selector::Sphere(s) => {
            let finite = s.center.iter().all(|c| c.is_finite());
            if !(finite && s.radius_mm.is_finite() && s.radius_mm > 0.0) {
                return Err(MaterialError::BadShape {
                    table,
                    region,
                    what: format!(
                        "sphere center {:?} radius {} mm is not a sphere",
                        s.center, s.radius_mm
                    ),
                });
            }
        }
        Selector::Box(b) => {
            let ok = (0..3)
                .all(|a| b.min[a].is_finite() && b.max[a].is_finite() && b.min[a] <= b.max[a]);
            if !ok {
                return Err(MaterialError::BadShape {
                    table,
                    region,
                    what: format!("box min {:?} max {:?} is empty or not finite", b.min, b.max),
                });
            }
        }
        Selector::Faces(_) | Selector::Group(_) => {}
    }
    Ok(selector)
}

/// The triangles of `mesh` a selector picks (in increasing order). Spheres and boxes select a
/// triangle by its centroid.
fn select(
    mesh: &TriMesh,
    table: &'static str,
    region: usize,
    selector: Selector<'_>,
) -> Result<Vec<usize>, MaterialError> {
    let n = mesh.triangle_count();
    let centroid = |t: usize| {
        let [a, b, c] = mesh.corners(t);
        (a + b + c) / 3.0
    };
    Ok(match selector {
        Selector::Sphere(s) => {
            let center = nalgebra::Vector3::from(s.center);
            (0..n)
                .filter(|&t| (centroid(t) - center).norm() <= s.radius_mm)
                .collect()
        }
        Selector::Box(b) => (0..n)
            .filter(|&t| {
                let c = centroid(t);
                (0..3).all(|a| b.min[a] <= c[a] && c[a] <= b.max[a])
            })
            .collect(),
        Selector::Faces(faces) => {
            let mut picked = Vec::with_capacity(faces.len());
            for &face in faces {
                if face as usize >= n {
                    return Err(MaterialError::FaceOutOfRange {
                        table,
                        region,
                        face,
                        triangles: n,
                    });
                }
                picked.push(face as usize);
            }
            picked.sort_unstable();
            picked.dedup();
            picked
        }
        Selector::Group(group) => {
            let g = mesh
                .group_names
                .iter()
                .position(|name| name == group)
                .ok_or_else(|| MaterialError::UnknownGroup {
                    table,
                    region,
                    group: group.to_string(),
                    known: mesh.group_names.clone(),
                })?;
            mesh.face_groups
                .iter()
                .enumerate()
                .filter(|(_, &fg)| fg as usize == g)
                .map(|(t, _)| t)
                .collect()
        }
    })
}

impl MaterialRegion {
    fn selector(&self, region: usize) -> Result<Selector<'_>, MaterialError> {
        one_selector(
            MATERIAL_TABLE,
            region,
            selectors(&self.sphere, &self.r#box, &self.faces, &self.group),
        )
    }
}

impl Region {
    /// Checks the region without a mesh (`table` names it in messages, `region` counts from 1).
    pub fn validate(&self, table: &'static str, region: usize) -> Result<(), MaterialError> {
        self.selector(table, region).map(|_| ())
    }

    fn selector(&self, table: &'static str, region: usize) -> Result<Selector<'_>, MaterialError> {
        one_selector(
            table,
            region,
            selectors(&self.sphere, &self.r#box, &self.faces, &self.group),
        )
    }
}

/// The triangles of `mesh` covered by any of `regions` (per triangle); all of them when
/// `regions` is empty.
pub fn covered_triangles(
    mesh: &TriMesh,
    table: &'static str,
    regions: &[Region],
) -> Result<Vec<bool>, MaterialError> {
    if regions.is_empty() {
        return Ok(vec![true; mesh.triangle_count()]);
    }
    let mut covered = vec![false; mesh.triangle_count()];
    for (k, r) in regions.iter().enumerate() {
        for t in select(mesh, table, k + 1, r.selector(table, k + 1)?)? {
            covered[t] = true;
        }
    }
    Ok(covered)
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
            r.selector(region)?;
        }
        Ok(())
    }

    /// The material level of every triangle of `mesh`: `default_level`, then each region in
    /// order painting the triangles it selects (later regions win). Spheres and boxes select a
    /// triangle by its centroid.
    pub fn levels(&self, mesh: &TriMesh) -> Result<Vec<u8>, MaterialError> {
        Ok(self
            .painted(mesh)?
            .into_iter()
            .map(|l| l.unwrap_or(self.default_level))
            .collect())
    }

    /// Per triangle, the level of the last region covering it (`None`: no region does). With
    /// `[elastic]` these are the fixed triangles.
    pub fn painted(&self, mesh: &TriMesh) -> Result<Vec<Option<u8>>, MaterialError> {
        self.validate()?;
        let mut levels = vec![None; mesh.triangle_count()];
        for (k, r) in self.regions.iter().enumerate() {
            let region = k + 1;
            for t in select(mesh, MATERIAL_TABLE, region, r.selector(region)?)? {
                levels[t] = Some(r.level);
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
