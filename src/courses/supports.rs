//! Appendix A, second operator: support stitches. When a boundary course c ends short of the
//! next course d above it (the yarn would float from c's end to d's start), d is extended with
//! support stitches sitting on c's last stitches so that d starts where c ends. Applied only
//! when c has no successor and d no predecessor, so the course graph never forms a tree.

use std::collections::BTreeMap;

use nalgebra::Vector3;

use super::{Corners, Courses, OutFace, VertexKey, NONE};
use crate::knitmap::{Direction, StitchKind};
use crate::stitch::{FaceShape, StitchMeshBuild};

// `c` indexes several parallel tables (succ, courses, pred), so a range loop is clearest.
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
pub(crate) fn add(
    build: &StitchMeshBuild,
    next_in_strip: &[u32],
    courses: &mut Courses,
    out: &mut Vec<OutFace>,
    extra: &mut Vec<Vector3<f64>>,
    succ: &mut [u32],
    pred: &mut [u32],
    max_support: u32,
) -> usize {
    let nf = build.faces.len() as u32;
    let mut runs = 0;
    let mut extrapolated: BTreeMap<(u32, u32), VertexKey> = BTreeMap::new();
    for c in 0..courses.faces.len() {
        if succ[c] != NONE {
            continue;
        }
        let faces = courses.faces[c].clone();
        let right = courses.direction[c] == Direction::Right;
        // Walk from c's end towards its start until a face has something after it in its strip.
        let order: Vec<usize> = if right {
            (0..faces.len()).rev().collect()
        } else {
            (0..faces.len()).collect()
        };
        let mut found = None;
        for (step, &k) in order.iter().enumerate() {
            let f = faces[k];
            if f >= nf {
                break; // a support stitch: never stack supports on supports
            }
            let g = next_in_strip[f as usize];
            if g != NONE {
                if step > 0 && step as u32 <= max_support {
                    found = Some((k, g));
                }
                break;
            }
        }
        let Some((k, g)) = found else { continue };
        let d = courses.course_of[g as usize] as usize;
        if d == c
            || pred[d] != NONE
            || courses.start(d) != g
            || courses.direction[d] == courses.direction[c]
            || build.faces[g as usize].shape != FaceShape::Quad
        {
            continue;
        }
        let under: Vec<u32> = if right {
            faces[k + 1..].to_vec()
        } else {
            faces[..k].to_vec()
        };
        let mut new_faces = Vec::with_capacity(under.len());
        for &f in &under {
            let face = build.faces[f as usize];
            let strip = &build.strips[face.strip as usize];
            let (ta, tb) = match face.shape {
                FaceShape::Quad => (face.a + 1, face.b + 1),
                FaceShape::TriangleOnA => (face.a + 1, face.b),
                FaceShape::TriangleOnB => (face.a, face.b + 1),
            };
            let mut key = |curve: u32, j: u32| -> VertexKey {
                let pts = &build.curves[curve as usize].points;
                if (j as usize) < pts.len() {
                    return VertexKey::Sample(build.vertex(curve, j));
                }
                *extrapolated.entry((curve, j)).or_insert_with(|| {
                    // One segment beyond the curve's end, continuing its last segment.
                    let n = pts.len();
                    let p = pts[n - 1] * 2.0 - pts[n - 2];
                    let p = p + (pts[n - 1] - pts[n - 2]) * (j as usize - n) as f64;
                    extra.push(p);
                    VertexKey::Extra(extra.len() as u32 - 1)
                })
            };
            let corners = Corners::new(&[
                key(strip.lower, ta),
                key(strip.upper, tb),
                key(strip.upper, tb + 1),
                key(strip.lower, ta + 1),
            ]);
            let id = out.len() as u32;
            out.push(OutFace {
                wale: strip.wale,
                kind: StitchKind::Support,
                corners,
            });
            courses.course_of.push(d as u32);
            new_faces.push(id);
        }
        if right {
            courses.faces[d].extend_from_slice(&new_faces);
        } else {
            new_faces.extend_from_slice(&courses.faces[d]);
            courses.faces[d] = new_faces;
        }
        succ[c] = d as u32;
        pred[d] = c as u32;
        runs += 1;
    }
    runs
}
