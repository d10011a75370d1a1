//! Courses: flooding, topological sort, yarn regions and boundary post-processing (paper §4.4,
//! Appendices A–B), giving the knitting map.
//!
//! 1. Flooding: two faces of neighbouring strips are in one course when they share a wale-curve
//!    segment; every face has at most one such neighbour on each side, so a course is a chain
//!    with one stitch per wale, over a contiguous wale run.
//! 2. Direction: the parity of the segment index (the same along a course by construction of
//!    the operators); even is left to right (`+`).
//! 3. Continuity: course c is followed on its yarn by d when d's first stitch is the next face
//!    along the strip after c's last stitch (between-course continuity, paper §4 rule 4). These
//!    links form disjoint chains: the yarn regions.
//! 4. Appendix A: support stitches close the gap when a boundary course ends short of the next
//!    course; apex pairs whose apex lies on the boundary become quads.
//! 5. Appendix B: the course DAG (d depends on c when a stitch of d sits on a stitch of c) is
//!    sorted topologically, continuing the current yarn whenever it can.

mod supports;

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use nalgebra::Vector3;
use serde::Serialize;

use crate::knitmap::{
    CourseRun, Direction, KnittingMap, Stitch, StitchKind, StitchMesh, KNITTING_MAP_FORMAT,
};
use crate::progress::Progress;
use crate::stitch::{
    ApexSpacing, BridgeStats, Face, FaceShape, LambdaEnlargement, StitchMeshBuild, StitchReport,
};

const NONE: u32 = u32::MAX;

/// Errors of the knitting-map stage.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum CourseError {
    #[error("the stitch mesh has no stitches")]
    #[diagnostic(help(
        "the wale curves were too short or too far apart to mesh; use smaller stitch sizes"
    ))]
    NoStitches,

    #[error("segment {segment} of wale curve {curve} carries two stitches on its {side} side (faces {first} and {second})")]
    #[diagnostic(help(
        "two strips overlap there (a saddle of the field); report the design, this is a bug in the stitch mesh stage"
    ))]
    OverlappingStrips {
        curve: u32,
        segment: u32,
        side: &'static str,
        first: u32,
        second: u32,
    },

    #[error("the course graph has a cycle through {remaining} courses (e.g. course {example})")]
    #[diagnostic(help(
        "no knitting order exists; the field's wale curves probably fold back; check the field's source"
    ))]
    CourseCycle { remaining: usize, example: u32 },
}

/// Options of the knitting-map stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CourseParams {
    /// Longest run of support stitches added to close a gap at the boundary (Appendix A);
    /// longer gaps split the yarn region instead.
    pub max_support_stitches: u32,
}

impl Default for CourseParams {
    fn default() -> Self {
        CourseParams {
            max_support_stitches: 16,
        }
    }
}

/// Statistics of the knitting-map stage (part of `report.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CourseReport {
    pub stitches: usize,
    pub quads: usize,
    pub apexes: usize,
    pub supports: usize,
    pub courses: u32,
    pub wales: u32,
    pub yarn_regions: u32,
    /// Apex pairs turned into quads because their apex lies on the boundary (Appendix A).
    pub boundary_apex_pairs_to_quads: usize,
    /// Gaps between a boundary course and the next closed with support stitches.
    pub support_runs: usize,
}

/// The figures of both stages as `report.json` lists them (stitch/quad/apex/support counts,
/// courses × wales, yarn regions, bridge lengths relative to s_w, apex nearest-neighbour
/// distances, λ enlargements).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MapStatistics {
    pub stitches: usize,
    pub quads: usize,
    pub apexes: usize,
    pub supports: usize,
    pub courses: u32,
    pub wales: u32,
    pub yarn_regions: u32,
    pub wale_curves: usize,
    /// Bridge length / s_w over all bridges of the stitch mesh.
    pub bridge_length_over_sw: BridgeStats,
    /// Distance from each apex vertex to its nearest other apex vertex.
    pub apex_nearest_neighbour: ApexSpacing,
    pub apex_diffusion: bool,
    pub lambda_enlargements: Vec<LambdaEnlargement>,
    pub boundary_apex_pairs_to_quads: usize,
    pub support_runs: usize,
    pub unmeshed_curve_pairs: usize,
}

impl MapStatistics {
    pub fn new(stitch: &StitchReport, map: &CourseReport) -> Self {
        MapStatistics {
            stitches: map.stitches,
            quads: map.quads,
            apexes: map.apexes,
            supports: map.supports,
            courses: map.courses,
            wales: map.wales,
            yarn_regions: map.yarn_regions,
            wale_curves: stitch.wale_curves,
            bridge_length_over_sw: stitch.bridges,
            apex_nearest_neighbour: stitch.apex_spacing,
            apex_diffusion: stitch.apex_diffusion,
            lambda_enlargements: stitch.lambda_enlargements.clone(),
            boundary_apex_pairs_to_quads: map.boundary_apex_pairs_to_quads,
            support_runs: map.support_runs,
            unmeshed_curve_pairs: stitch.unmeshed_curve_pairs,
        }
    }
}

/// Records `face` on one side of a curve segment; a second face there means two strips overlap.
fn claim(
    side_table: &mut [u32],
    slot: usize,
    face: u32,
    curve: u32,
    segment: u32,
    side: &'static str,
) -> Result<(), CourseError> {
    if side_table[slot] != NONE {
        return Err(CourseError::OverlappingStrips {
            curve,
            segment,
            side,
            first: side_table[slot],
            second: face,
        });
    }
    side_table[slot] = face;
    Ok(())
}

/// Per-curve segment tables: which face lies on each segment, above and below the curve.
pub(crate) struct SegmentTables {
    offsets: Vec<u32>,
    /// Face whose lower-curve segment is this one (the face lies above the curve).
    above: Vec<u32>,
    /// Face whose upper-curve segment is this one.
    below: Vec<u32>,
}

impl SegmentTables {
    fn new(build: &StitchMeshBuild) -> Result<Self, CourseError> {
        let mut offsets = Vec::with_capacity(build.curves.len() + 1);
        let mut total = 0u32;
        for c in &build.curves {
            offsets.push(total);
            total += c.segments() as u32;
        }
        offsets.push(total);
        let mut t = SegmentTables {
            offsets,
            above: vec![NONE; total as usize],
            below: vec![NONE; total as usize],
        };
        for (fi, f) in build.faces.iter().enumerate() {
            let strip = &build.strips[f.strip as usize];
            if let Some(s) = f.segment_on_a() {
                let slot = (t.offsets[strip.lower as usize] + s) as usize;
                claim(&mut t.above, slot, fi as u32, strip.lower, s, "upper")?;
            }
            if let Some(s) = f.segment_on_b() {
                let slot = (t.offsets[strip.upper as usize] + s) as usize;
                claim(&mut t.below, slot, fi as u32, strip.upper, s, "lower")?;
            }
        }
        Ok(t)
    }

    fn above(&self, curve: u32, seg: u32) -> u32 {
        self.above[(self.offsets[curve as usize] + seg) as usize]
    }

    fn below(&self, curve: u32, seg: u32) -> u32 {
        self.below[(self.offsets[curve as usize] + seg) as usize]
    }

    /// Both segments around sample `j` of `curve` carry a face on the given side.
    fn covered_around(&self, curve: u32, j: u32, above: bool, segments: u32) -> bool {
        if j == 0 || j >= segments {
            return false;
        }
        let get = |s| {
            if above {
                self.above(curve, s)
            } else {
                self.below(curve, s)
            }
        };
        get(j - 1) != NONE && get(j) != NONE
    }
}

/// A face of the output: a face of the build, or a support stitch added here.
#[derive(Debug, Clone)]
pub(crate) struct OutFace {
    wale: u32,
    kind: StitchKind,
    /// Corners as vertex keys (see [`VertexKey`]).
    corners: Corners,
}

/// Up to four corners without a heap allocation per face.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Corners {
    keys: [VertexKey; 4],
    len: u8,
}

impl Corners {
    pub(crate) fn new(keys: &[VertexKey]) -> Self {
        let mut c = Corners {
            keys: [VertexKey::Sample(0); 4],
            len: keys.len().min(4) as u8,
        };
        c.keys[..c.len as usize].copy_from_slice(&keys[..c.len as usize]);
        c
    }

    pub(crate) fn as_slice(&self) -> &[VertexKey] {
        &self.keys[..self.len as usize]
    }

    /// Inserts `k` before position `at` (a triangle becoming a quad).
    fn insert(&mut self, at: usize, k: VertexKey) {
        let n = self.len as usize;
        debug_assert!(n < 4 && at <= n);
        self.keys.copy_within(at..n, at + 1);
        self.keys[at] = k;
        self.len += 1;
    }
}

/// A stitch-mesh vertex: a curve sample (global id) or a vertex created here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub(crate) enum VertexKey {
    Sample(u32),
    Extra(u32),
}

/// Courses as chains of faces (indices into the output faces), ordered by wale.
pub(crate) struct Courses {
    pub faces: Vec<Vec<u32>>,
    pub direction: Vec<Direction>,
    pub course_of: Vec<u32>,
}

impl Courses {
    /// First knitted stitch of course c.
    fn start(&self, c: usize) -> u32 {
        match self.direction[c] {
            Direction::Right => self.faces[c][0],
            Direction::Left => *self.faces[c].last().unwrap_or(&NONE),
        }
    }

    /// Last knitted stitch of course c.
    fn end(&self, c: usize) -> u32 {
        match self.direction[c] {
            Direction::Right => *self.faces[c].last().unwrap_or(&NONE),
            Direction::Left => self.faces[c][0],
        }
    }
}

/// Traces courses, orders them and builds the knitting map and the stitch mesh.
pub fn knitting_map(
    build: &StitchMeshBuild,
    params: &CourseParams,
    progress: &dyn Progress,
) -> Result<(KnittingMap, StitchMesh, CourseReport), CourseError> {
    if build.faces.is_empty() {
        return Err(CourseError::NoStitches);
    }
    progress.stage("knitting-map", 4);
    let tables = SegmentTables::new(build)?;
    let mut extra: Vec<Vector3<f64>> = Vec::new();
    let (mut out, converted) = output_faces(build, &tables, &mut extra);
    let mut courses = flood(build, &tables);
    progress.advance(1);

    // Continuity links along strips: next[f] is the face after f in its strip.
    let mut next_in_strip = vec![NONE; build.faces.len()];
    for s in &build.strips {
        for f in s.faces.0..s.faces.1.saturating_sub(1) {
            next_in_strip[f as usize] = f + 1;
        }
    }
    let n = courses.faces.len();
    let mut succ = vec![NONE; n];
    let mut pred = vec![NONE; n];
    for c in 0..n {
        let g = next_in_strip[courses.end(c) as usize];
        if g == NONE {
            continue;
        }
        let d = courses.course_of[g as usize];
        if courses.start(d as usize) == g && courses.direction[d as usize] != courses.direction[c] {
            succ[c] = d;
            pred[d as usize] = c as u32;
        }
    }
    let support_runs = supports::add(
        build,
        &next_in_strip,
        &mut courses,
        &mut out,
        &mut extra,
        &mut succ,
        &mut pred,
        params.max_support_stitches,
    );
    progress.advance(2);

    // Dependencies: d after c when a face of d follows a face of c along a strip.
    let mut edges: Vec<(u32, u32)> = Vec::new();
    for (f, &g) in next_in_strip.iter().enumerate() {
        if g != NONE {
            edges.push((courses.course_of[f], courses.course_of[g as usize]));
        }
    }
    edges.sort_unstable();
    edges.dedup();
    let order = topological_order(n, &edges, &succ)?;
    progress.advance(3);

    let map = assemble(build, &courses, &order, &pred, &out, &extra);
    progress.advance(4);
    let (map, mesh) = map;
    let count = |k| map.stitches.iter().filter(|s| s.kind == k).count();
    let report = CourseReport {
        stitches: map.stitches.len(),
        quads: count(StitchKind::Quad),
        apexes: count(StitchKind::Apex),
        supports: count(StitchKind::Support),
        courses: map.courses,
        wales: map.wales,
        yarn_regions: map
            .course_order
            .iter()
            .map(|r| r.yarn_region + 1)
            .max()
            .unwrap_or(0),
        boundary_apex_pairs_to_quads: converted,
        support_runs,
    };
    Ok((map, mesh, report))
}

/// Output faces for the build's faces (same indices), with Appendix A's first operator
/// applied: an apex pair whose apex vertex is on the boundary becomes two quads sharing the
/// midpoint of their common bridge (regular stitches form there when knitted).
fn output_faces(
    build: &StitchMeshBuild,
    tables: &SegmentTables,
    extra: &mut Vec<Vector3<f64>>,
) -> (Vec<OutFace>, usize) {
    let mut out: Vec<OutFace> = build
        .faces
        .iter()
        .map(|f| OutFace {
            wale: build.strips[f.strip as usize].wale,
            kind: if f.shape == FaceShape::Quad {
                StitchKind::Quad
            } else {
                StitchKind::Apex
            },
            corners: {
                let (cs, n) = build.face_corner_array(f);
                let keys = cs.map(|(c, j)| VertexKey::Sample(build.vertex(c, j)));
                Corners::new(&keys[..n])
            },
        })
        .collect();
    let mut converted = 0;
    for s in &build.strips {
        let mut f = s.faces.0;
        while f + 1 < s.faces.1 {
            let (f1, f2) = (build.faces[f as usize], build.faces[f as usize + 1]);
            if f1.shape == FaceShape::Quad || f2.shape != f1.shape {
                f += 1;
                continue;
            }
            // f1, f2 are a pair (runs of triangles come whole operators, pairs aligned).
            if apex_on_boundary(build, tables, &f1) {
                let (ca, cb) = (s.lower, s.upper);
                let (pa, pb) = match f1.shape {
                    FaceShape::TriangleOnA => ((ca, f1.a + 1), (cb, f1.b)),
                    _ => ((ca, f1.a), (cb, f1.b + 1)),
                };
                let mid = (build.position(pa.0, pa.1) + build.position(pb.0, pb.1)) / 2.0;
                let m = VertexKey::Extra(extra.len() as u32);
                extra.push(mid);
                // f1's shared bridge is its last edge (TriangleOnB) or middle edge
                // (TriangleOnA); f2's is its first edge. Insert m into it.
                let c1 = &mut out[f as usize].corners;
                match f1.shape {
                    FaceShape::TriangleOnA => c1.insert(2, m),
                    _ => c1.insert(3, m),
                }
                out[f as usize + 1].corners.insert(1, m);
                out[f as usize].kind = StitchKind::Quad;
                out[f as usize + 1].kind = StitchKind::Quad;
                converted += 1;
            }
            f += 2;
        }
    }
    (out, converted)
}

/// The apex vertex of a triangle is inside the stitch mesh when the two curve segments around
/// it carry faces on its far side too.
fn apex_on_boundary(build: &StitchMeshBuild, tables: &SegmentTables, f: &Face) -> bool {
    let s = &build.strips[f.strip as usize];
    match f.shape {
        FaceShape::TriangleOnA => {
            let segs = build.curves[s.upper as usize].segments() as u32;
            !tables.covered_around(s.upper, f.b, true, segs)
        }
        _ => {
            let segs = build.curves[s.lower as usize].segments() as u32;
            !tables.covered_around(s.lower, f.a, false, segs)
        }
    }
}

/// Flooding: chains of faces linked through shared wale-curve segments.
fn flood(build: &StitchMeshBuild, tables: &SegmentTables) -> Courses {
    let nf = build.faces.len();
    let mut course_of = vec![NONE; nf];
    let mut faces: Vec<Vec<u32>> = Vec::new();
    let mut direction = Vec::new();
    let prev_wale = |f: &Face| -> u32 {
        let s = &build.strips[f.strip as usize];
        f.segment_on_a()
            .map(|seg| tables.below(s.lower, seg))
            .unwrap_or(NONE)
    };
    let next_wale = |f: &Face| -> u32 {
        let s = &build.strips[f.strip as usize];
        f.segment_on_b()
            .map(|seg| tables.above(s.upper, seg))
            .unwrap_or(NONE)
    };
    for (fi, f) in build.faces.iter().enumerate() {
        if prev_wale(f) != NONE {
            continue;
        }
        let id = faces.len() as u32;
        let mut chain = Vec::new();
        let mut g = fi as u32;
        while g != NONE && course_of[g as usize] == NONE {
            course_of[g as usize] = id;
            chain.push(g);
            g = next_wale(&build.faces[g as usize]);
        }
        direction.push(if f.parity() == 0 {
            Direction::Right
        } else {
            Direction::Left
        });
        faces.push(chain);
    }
    Courses {
        faces,
        direction,
        course_of,
    }
}

/// Kahn's algorithm over the course DAG; after each course its yarn successor is taken next
/// when it is ready, otherwise the lowest-numbered ready course.
fn topological_order(
    n: usize,
    edges: &[(u32, u32)],
    succ: &[u32],
) -> Result<Vec<u32>, CourseError> {
    let mut indeg = vec![0u32; n];
    let mut start = vec![0usize; n + 1];
    for &(_, d) in edges {
        indeg[d as usize] += 1;
    }
    for &(c, _) in edges {
        start[c as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    // edges are sorted by source, so the adjacency is the slice start[c]..start[c+1].
    let mut ready: BinaryHeap<Reverse<u32>> = (0..n as u32)
        .filter(|&c| indeg[c as usize] == 0)
        .map(Reverse)
        .collect();
    let mut done = vec![false; n];
    let mut order = Vec::with_capacity(n);
    let mut preferred = NONE;
    loop {
        let c = if preferred != NONE && indeg[preferred as usize] == 0 && !done[preferred as usize]
        {
            preferred
        } else {
            match ready.pop() {
                Some(Reverse(c)) if done[c as usize] => continue,
                Some(Reverse(c)) => c,
                None => break,
            }
        };
        done[c as usize] = true;
        order.push(c);
        for &(_, d) in &edges[start[c as usize]..start[c as usize + 1]] {
            indeg[d as usize] -= 1;
            if indeg[d as usize] == 0 {
                ready.push(Reverse(d));
            }
        }
        preferred = succ[c as usize];
    }
    if order.len() < n {
        let example = (0..n).find(|&c| !done[c]).unwrap_or(0) as u32;
        return Err(CourseError::CourseCycle {
            remaining: n - order.len(),
            example,
        });
    }
    Ok(order)
}

/// Renumbers courses in knitting order, assigns yarn regions and compacts the vertices.
fn assemble(
    build: &StitchMeshBuild,
    courses: &Courses,
    order: &[u32],
    pred: &[u32],
    out: &[OutFace],
    extra: &[Vector3<f64>],
) -> (KnittingMap, StitchMesh) {
    let n = order.len();
    let mut new_id = vec![0u32; n];
    for (k, &c) in order.iter().enumerate() {
        new_id[c as usize] = k as u32;
    }
    let mut region = vec![NONE; n];
    let mut regions = 0u32;
    let mut course_order = Vec::with_capacity(n);
    for &c in order {
        let c = c as usize;
        region[c] = match pred[c] {
            NONE => {
                regions += 1;
                regions - 1
            }
            p => region[p as usize],
        };
        let faces = &courses.faces[c];
        let first = out[faces[0] as usize].wale;
        let last = out[*faces.last().unwrap_or(&faces[0]) as usize].wale;
        course_order.push(CourseRun {
            course: new_id[c],
            direction: courses.direction[c],
            first_wale: first,
            last_wale: last,
            yarn_region: region[c],
        });
    }

    // Vertices: used curve samples in id order, then created vertices in creation order.
    let total_samples = *build.curve_offsets.last().unwrap_or(&0) as usize;
    let mut sample_id = vec![NONE; total_samples];
    let mut used_extra = vec![NONE; extra.len()];
    for f in out {
        for k in f.corners.as_slice() {
            match *k {
                VertexKey::Sample(s) => sample_id[s as usize] = 0,
                VertexKey::Extra(e) => used_extra[e as usize] = 0,
            }
        }
    }
    let mut vertices = Vec::new();
    for c in 0..build.curves.len() {
        for j in 0..build.curves[c].points.len() {
            let g = build.curve_offsets[c] as usize + j;
            if sample_id[g] != NONE {
                sample_id[g] = vertices.len() as u32;
                vertices.push(build.curves[c].points[j]);
            }
        }
    }
    for (e, p) in extra.iter().enumerate() {
        if used_extra[e] != NONE {
            used_extra[e] = vertices.len() as u32;
            vertices.push(*p);
        }
    }

    let mut stitches = Vec::with_capacity(out.len());
    let mut faces = Vec::with_capacity(out.len());
    for &c in order {
        for &f in &courses.faces[c as usize] {
            let of = &out[f as usize];
            let verts: Vec<u32> = of
                .corners
                .as_slice()
                .iter()
                .map(|k| match *k {
                    VertexKey::Sample(s) => sample_id[s as usize],
                    VertexKey::Extra(e) => used_extra[e as usize],
                })
                .collect();
            faces.push(verts.clone());
            stitches.push(Stitch {
                course: new_id[c as usize],
                wale: of.wale,
                kind: of.kind,
                vertices: verts,
                level: 0,
                pattern: None,
                pattern_coord: [0, 0],
                yarn: Default::default(),
            });
        }
    }
    let map = KnittingMap {
        format: KNITTING_MAP_FORMAT.to_string(),
        stitch_width_mm: build.params.stitch_width_mm,
        stitch_height_mm: build.params.stitch_height_mm,
        wales: build.wales,
        courses: n as u32,
        stitches,
        course_order,
    };
    (map, StitchMesh { vertices, faces })
}

#[cfg(test)]
mod tests;
