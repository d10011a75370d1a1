//! Synthetic knitting maps for tests and benchmarks: a flat sheet of wale strips whose wale
//! curves have different lengths, meshed like the stitch engineer's stitch meshes (quads, and
//! apex triangles in pairs where one wale curve has two more samples than its neighbour).
//!
//! Wale curve k is the vertical line x = k·s_w from y = 0 to y = heights[k], sampled into an even
//! number of segments of about s_h. Strip j lies between curves j and j+1 and is wale j. Courses
//! are the chains of stitches joined across wale curves (paper §4.4), ordered bottom to top.
//! This is a pure function of its inputs (used by `knitd bench tiling` and the tests).

use nalgebra::Vector3;

use crate::knitmap::{
    CourseRun, Direction, KnittingMap, Stitch, StitchKind, StitchMesh, KNITTING_MAP_FORMAT,
};

use super::topology::NONE;

/// A synthetic stitch mesh with its knitting map.
#[derive(Debug, Clone)]
pub struct SyntheticSheet {
    pub map: KnittingMap,
    pub mesh: StitchMesh,
}

/// Wale-curve lengths of a half-disc ("hemisphere seen from above" — its short-row pattern):
/// `wales` strips, the middle curve `peak_rows` stitches tall.
pub fn dome_heights(wales: usize, peak_rows: f64, s_h: f64) -> Vec<f64> {
    (0..=wales)
        .map(|k| {
            let t = 2.0 * k as f64 / wales as f64 - 1.0;
            (peak_rows * s_h * (1.0 - t * t).max(0.0).sqrt()).max(2.0 * s_h)
        })
        .collect()
}

/// Wale-curve lengths of three bumps side by side (the short-row pattern of a triple peak).
pub fn triple_peak_heights(wales: usize, peak_rows: f64, s_h: f64) -> Vec<f64> {
    (0..=wales)
        .map(|k| {
            let x = k as f64 / wales as f64;
            let bump = |c: f64, h: f64| h * (-((x - c) / 0.09).powi(2)).exp();
            let rows = 0.25 * peak_rows
                + bump(0.2, 0.75 * peak_rows)
                + bump(0.5, 0.55 * peak_rows)
                + bump(0.8, 0.75 * peak_rows);
            rows * s_h
        })
        .collect()
}

/// Even number of segments (at least 2) for a wale curve of length `len`.
fn segments(len: f64, s_h: f64) -> usize {
    (2.0 * (len / (2.0 * s_h)).round()).max(2.0) as usize
}

impl SyntheticSheet {
    /// Builds the sheet for wale-curve lengths `heights` (one per curve, `heights.len() - 1`
    /// strips) and stitch size `s_w × s_h` (mm).
    pub fn new(heights: &[f64], s_w: f64, s_h: f64) -> SyntheticSheet {
        let curves = heights.len();
        let counts: Vec<usize> = heights.iter().map(|&h| segments(h, s_h)).collect();
        // Vertices, curve by curve.
        let mut first_vertex = Vec::with_capacity(curves);
        let mut vertices = Vec::new();
        for (k, &n) in counts.iter().enumerate() {
            first_vertex.push(vertices.len() as u32);
            for i in 0..=n {
                let y = i as f64 * heights[k] / n as f64;
                vertices.push(Vector3::new(k as f64 * s_w, y, 0.0));
            }
        }
        let vid = |k: usize, i: usize| first_vertex[k] + i as u32;

        // Faces strip by strip, bottom to top; remember which curve segment each face uses on
        // its left (A) and right (B) side to link courses.
        let mut faces: Vec<(u32, Vec<u32>, StitchKind)> = Vec::new();
        let mut left_seg: Vec<u32> = Vec::new();
        let mut right_seg: Vec<u32> = Vec::new();
        for j in 0..curves.saturating_sub(1) {
            let (na, nb) = (counts[j], counts[j + 1]);
            let (few, many) = (na.min(nb), na.max(nb));
            let pairs = (many - few) / 2;
            // Pair p sits at vertex t_p of the shorter curve, spread evenly.
            let mut at = vec![0usize; few + 1];
            for p in 0..pairs {
                let t = ((p as f64 + 0.5) * (few as f64 + 1.0) / pairs as f64).floor() as usize;
                at[t.min(few)] += 1;
            }
            let (mut ia, mut ib) = (0usize, 0usize);
            let right_is_long = nb >= na;
            for (t, &pairs_here) in at.iter().enumerate() {
                for _ in 0..pairs_here {
                    for _ in 0..2 {
                        if right_is_long {
                            faces.push((
                                j as u32,
                                vec![vid(j, ia), vid(j + 1, ib), vid(j + 1, ib + 1)],
                                StitchKind::Apex,
                            ));
                            left_seg.push(NONE);
                            right_seg.push(ib as u32);
                            ib += 1;
                        } else {
                            faces.push((
                                j as u32,
                                vec![vid(j, ia), vid(j + 1, ib), vid(j, ia + 1)],
                                StitchKind::Apex,
                            ));
                            left_seg.push(ia as u32);
                            right_seg.push(NONE);
                            ia += 1;
                        }
                    }
                }
                if t < few {
                    faces.push((
                        j as u32,
                        vec![
                            vid(j, ia),
                            vid(j + 1, ib),
                            vid(j + 1, ib + 1),
                            vid(j, ia + 1),
                        ],
                        StitchKind::Quad,
                    ));
                    left_seg.push(ia as u32);
                    right_seg.push(ib as u32);
                    ia += 1;
                    ib += 1;
                }
            }
        }

        // Link faces across each wale curve: (curve, segment) -> face on its right / left.
        let seg_base: Vec<usize> = counts
            .iter()
            .scan(0usize, |acc, &n| {
                let b = *acc;
                *acc += n;
                Some(b)
            })
            .collect();
        let total_segs = counts.iter().sum::<usize>();
        let mut right_of_seg = vec![NONE; total_segs];
        for (f, (j, _, _)) in faces.iter().enumerate() {
            if left_seg[f] != NONE {
                right_of_seg[seg_base[*j as usize] + left_seg[f] as usize] = f as u32;
            }
        }
        // Chains: start at faces with nothing on their left, walk right.
        let mut course_of = vec![NONE; faces.len()];
        let mut chains: Vec<Vec<u32>> = Vec::new();
        for start in 0..faces.len() {
            let has_left = left_seg[start] != NONE && faces[start].0 > 0;
            if has_left || course_of[start] != NONE {
                continue;
            }
            let c = chains.len() as u32;
            let mut chain = Vec::new();
            let mut f = start as u32;
            loop {
                course_of[f as usize] = c;
                chain.push(f);
                let (j, _, _) = &faces[f as usize];
                let next_curve = *j as usize + 1;
                if right_seg[f as usize] == NONE || next_curve + 1 >= curves {
                    break;
                }
                let g = right_of_seg[seg_base[next_curve] + right_seg[f as usize] as usize];
                if g == NONE {
                    break;
                }
                f = g;
            }
            chains.push(chain);
        }
        // Order courses bottom to top: Kahn's algorithm over "below in the same strip", taking the
        // lowest-numbered ready chain first (deterministic).
        let nc = chains.len();
        let mut succ: Vec<Vec<u32>> = vec![Vec::new(); nc];
        let mut indegree = vec![0u32; nc];
        for w in faces.windows(2).enumerate() {
            let (f, pair) = w;
            if pair[0].0 == pair[1].0 {
                let (a, b) = (course_of[f], course_of[f + 1]);
                if a != b {
                    succ[a as usize].push(b);
                    indegree[b as usize] += 1;
                }
            }
        }
        let mut ready: std::collections::BinaryHeap<std::cmp::Reverse<u32>> = (0..nc as u32)
            .filter(|&c| indegree[c as usize] == 0)
            .map(std::cmp::Reverse)
            .collect();
        let mut rank = vec![NONE; nc];
        let mut order = Vec::with_capacity(nc);
        while let Some(std::cmp::Reverse(c)) = ready.pop() {
            rank[c as usize] = order.len() as u32;
            order.push(c);
            for &d in &succ[c as usize] {
                indegree[d as usize] -= 1;
                if indegree[d as usize] == 0 {
                    ready.push(std::cmp::Reverse(d));
                }
            }
        }
        // Invariant: chains are monotone in height along every curve, so the graph is acyclic
        // and every chain is ranked.
        let stitches: Vec<Stitch> = faces
            .iter()
            .enumerate()
            .map(|(f, (j, vs, kind))| Stitch {
                course: rank[course_of[f] as usize],
                wale: *j,
                kind: *kind,
                vertices: vs.clone(),
                level: 0,
                pattern: None,
                pattern_coord: [0, 0],
                yarn: Default::default(),
            })
            .collect();
        let course_order = order
            .iter()
            .enumerate()
            .map(|(k, &c)| {
                let chain = &chains[c as usize];
                let wales = chain.iter().map(|&f| faces[f as usize].0);
                CourseRun {
                    course: k as u32,
                    direction: if k % 2 == 0 {
                        Direction::Right
                    } else {
                        Direction::Left
                    },
                    first_wale: wales.clone().min().unwrap_or(0),
                    last_wale: wales.max().unwrap_or(0),
                    yarn_region: 0,
                }
            })
            .collect();
        let mut faces_out = Vec::with_capacity(stitches.len());
        faces_out.extend(stitches.iter().map(|s| s.vertices.clone()));
        SyntheticSheet {
            map: KnittingMap {
                format: KNITTING_MAP_FORMAT.to_string(),
                stitch_width_mm: s_w,
                stitch_height_mm: s_h,
                wales: curves.saturating_sub(1) as u32,
                courses: nc as u32,
                stitches,
                course_order,
            },
            mesh: StitchMesh {
                vertices,
                faces: faces_out,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_curves_give_a_grid_and_courses_cover_contiguous_wales() {
        let sheet = SyntheticSheet::new(&[10.0; 6], 1.25, 1.0);
        assert_eq!(sheet.map.stitches.len(), 50);
        assert_eq!(sheet.map.courses, 10);
        assert!(sheet
            .map
            .stitches
            .iter()
            .all(|s| s.kind == StitchKind::Quad));
        for (c, list) in sheet.map.stitches_by_course().iter().enumerate() {
            let wales: Vec<u32> = list.iter().map(|&i| sheet.map.stitches[i].wale).collect();
            assert_eq!(wales, (0..5).collect::<Vec<_>>(), "course {c}");
        }
    }

    #[test]
    fn longer_curves_get_apex_pairs_and_valid_course_order() {
        let sheet = SyntheticSheet::new(&dome_heights(40, 30.0, 1.0), 1.25, 1.0);
        let apexes = sheet
            .map
            .stitches
            .iter()
            .filter(|s| s.kind == StitchKind::Apex)
            .count();
        assert!(apexes > 20 && apexes % 2 == 0, "{apexes}");
        // Each course is a contiguous wale run with one stitch per wale.
        for list in sheet.map.stitches_by_course() {
            let wales: Vec<u32> = list.iter().map(|&i| sheet.map.stitches[i].wale).collect();
            assert!(!wales.is_empty());
            assert!(wales.windows(2).all(|w| w[1] == w[0] + 1), "{wales:?}");
        }
        // Courses increase upwards along every wale.
        for j in 0..40 {
            let courses: Vec<u32> = sheet
                .map
                .stitches
                .iter()
                .filter(|s| s.wale == j)
                .map(|s| s.course)
                .collect();
            assert!(courses.windows(2).all(|w| w[0] < w[1]), "wale {j}");
        }
    }
}
