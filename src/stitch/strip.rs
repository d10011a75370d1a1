//! The stitch mesh between neighbouring wale curves (paper §4.2–4.3).
//!
//! For each band component between levels k and k+1, the lower curves A and upper curves B are
//! paired through bijective pairs (mutually nearest even samples). For each pair (A, B) the
//! first and last bijective pair are the source and target anchors, and the shortest path
//! through the graph Γ of anchor bridges is found. Every operator of Γ advances A by exactly
//! two samples, so Γ is layered by the A index and the shortest path is found by relaxing the
//! layers in order — Dijkstra's algorithm specialised to this DAG. `PathSolver::Petgraph` runs
//! petgraph's Dijkstra on the same graph instead (same costs; `knitd bench pipeline
//! --petgraph` measures both).

use std::collections::BTreeMap;

use nalgebra::Vector3;

use super::diffusion::ApexIndex;
use super::grid::PointGrid;
use super::stats::{ApexSpacing, BridgeStats};
use super::{
    Face, FaceShape, LambdaEnlargement, PathSolver, StitchError, StitchMeshBuild, StitchParams,
    StitchReport, Strip, WaleCurve,
};
use crate::progress::Progress;

const NONE: u32 = u32::MAX;

/// λ grows by 10 % at most this many times (×2.59) before a strip is truncated.
const MAX_ENLARGEMENTS: u32 = 10;

/// An operator of Γ (paper Fig. 8b) as the bridge steps (ΔA, ΔB) it inserts from an anchor.
pub(crate) struct Operator {
    pub steps: &'static [(u32, u32)],
    /// Apex pairs created (each costs one diffusion term).
    pub apex_pairs: u32,
}

pub(crate) const OPERATORS: [Operator; 4] = [
    // Two quads.
    Operator {
        steps: &[(1, 1), (1, 1)],
        apex_pairs: 0,
    },
    // A right-end pair: two triangles on A with apex b_2j.
    Operator {
        steps: &[(1, 0), (1, 0)],
        apex_pairs: 1,
    },
    // Quad, a left-end pair on B with apex a_2i+1, quad.
    Operator {
        steps: &[(1, 1), (0, 1), (0, 1), (1, 1)],
        apex_pairs: 1,
    },
    // Quad, two left-end pairs on B sharing apex a_2i+1, quad.
    Operator {
        steps: &[(1, 1), (0, 1), (0, 1), (0, 1), (0, 1), (1, 1)],
        apex_pairs: 2,
    },
];

fn check_params(p: &StitchParams) -> Result<(), StitchError> {
    let mut checks = vec![
        ("stitch_width_mm", p.stitch_width_mm),
        ("stitch_height_mm", p.stitch_height_mm),
    ];
    if p.apex_diffusion {
        checks.push(("diffusion_length_mm", p.diffusion_length_mm));
    }
    for (name, value) in checks {
        if !(value.is_finite() && value > 0.0) {
            return Err(StitchError::InvalidParameter {
                name: name.to_string(),
                value,
            });
        }
    }
    Ok(())
}

/// Mutable state while strips are built in level order.
struct Builder<'a> {
    curves: &'a [WaleCurve],
    params: StitchParams,
    base_level: i64,
    /// Sample ranges of each curve already covered by a strip above / below it.
    used_above: Vec<Vec<(u32, u32)>>,
    used_below: Vec<Vec<(u32, u32)>>,
    strips: Vec<Strip>,
    faces: Vec<Face>,
    bridge_ratios: Vec<f64>,
    apexes: Vec<(u32, u32)>,
    apex_pairs: usize,
    apex_index: ApexIndex,
    enlargements: Vec<LambdaEnlargement>,
    unmeshed: usize,
}

pub(crate) fn build(
    curves: &[WaleCurve],
    params: &StitchParams,
    progress: &dyn Progress,
) -> Result<StitchMeshBuild, StitchError> {
    check_params(params)?;
    let mut curve_offsets = Vec::with_capacity(curves.len() + 1);
    let mut total = 0u32;
    for c in curves {
        curve_offsets.push(total);
        total += c.points.len() as u32;
    }
    curve_offsets.push(total);
    let base_level = curves.iter().map(|c| c.level).min().unwrap_or(0);
    let top_level = curves.iter().map(|c| c.level).max().unwrap_or(0);
    let mut by_level: BTreeMap<i64, Vec<u32>> = BTreeMap::new();
    for (i, c) in curves.iter().enumerate() {
        by_level.entry(c.level).or_default().push(i as u32);
    }

    let mut b = Builder {
        curves,
        params: *params,
        base_level,
        used_above: vec![Vec::new(); curves.len()],
        used_below: vec![Vec::new(); curves.len()],
        strips: Vec::new(),
        faces: Vec::new(),
        bridge_ratios: Vec::new(),
        apexes: Vec::new(),
        apex_pairs: 0,
        apex_index: ApexIndex::new(params.diffusion_length_mm, params.diffusion_weight()),
        enlargements: Vec::new(),
        unmeshed: 0,
    };
    let bands = (top_level - base_level).max(0) as u64;
    progress.stage("stitch-mesh", bands);
    for (done, k) in (base_level..top_level).enumerate() {
        if let (Some(lower), Some(upper)) = (by_level.get(&k), by_level.get(&(k + 1))) {
            let mut comps: BTreeMap<u32, (Vec<u32>, Vec<u32>)> = BTreeMap::new();
            for &c in lower {
                comps
                    .entry(curves[c as usize].band_above)
                    .or_default()
                    .0
                    .push(c);
            }
            for &c in upper {
                comps
                    .entry(curves[c as usize].band_below)
                    .or_default()
                    .1
                    .push(c);
            }
            for (comp, (lo, up)) in comps {
                if comp == NONE || lo.is_empty() || up.is_empty() {
                    continue;
                }
                let pairs = bijective_pairs(curves, &lo, &up, params.lambda_mm());
                for &a in &lo {
                    for &u in &up {
                        match pairs.get(&(a, u)) {
                            Some(list) => b.mesh_pair(a, u, list),
                            None if lo.len() == 1 && up.len() == 1 => b.unmeshed += 1,
                            None => {}
                        }
                    }
                }
            }
        }
        progress.advance(done as u64 + 1);
    }

    let s_w = params.stitch_width_mm;
    let quads = b
        .faces
        .iter()
        .filter(|f| f.shape == FaceShape::Quad)
        .count();
    let mut apex_vertices = b.apexes.clone();
    apex_vertices.sort_unstable();
    apex_vertices.dedup();
    let apex_points: Vec<Vector3<f64>> = apex_vertices
        .iter()
        .map(|&(c, j)| curves[c as usize].points[j as usize])
        .collect();
    let report = StitchReport {
        wale_curves: curves.len(),
        strips: b.strips.len(),
        faces: b.faces.len(),
        quads,
        triangles: b.faces.len() - quads,
        apex_pairs: b.apex_pairs,
        bridges: BridgeStats::from_ratios(&mut b.bridge_ratios),
        apex_spacing: ApexSpacing::measure(&apex_points, s_w),
        lambda_enlargements: b.enlargements,
        unmeshed_curve_pairs: b.unmeshed,
        apex_diffusion: params.apex_diffusion,
    };
    Ok(StitchMeshBuild {
        params: *params,
        curves: curves.to_vec(),
        curve_offsets,
        strips: b.strips,
        faces: b.faces,
        wales: (top_level - base_level).max(0) as u32,
        base_level,
        report,
    })
}

/// Even samples `(curve, j)` of `list`.
fn even_samples(curves: &[WaleCurve], list: &[u32]) -> Vec<(u32, u32)> {
    list.iter()
        .flat_map(|&c| {
            (0..curves[c as usize].points.len() as u32)
                .step_by(2)
                .map(move |j| (c, j))
        })
        .collect()
}

/// For each sample of `from`, the index of the nearest sample of `to` closer than `lambda`
/// whose wale tangent agrees (positive dot product), or NONE.
fn nearest(curves: &[WaleCurve], from: &[(u32, u32)], to: &[(u32, u32)], lambda: f64) -> Vec<u32> {
    let pos = |&(c, j): &(u32, u32)| curves[c as usize].points[j as usize];
    let tan = |&(c, j): &(u32, u32)| curves[c as usize].tangents[j as usize];
    let mut grid = PointGrid::new(2.0 * lambda);
    for (i, s) in to.iter().enumerate() {
        grid.insert(i as u32, &pos(s));
    }
    from.iter()
        .map(|s| {
            let (p, t) = (pos(s), tan(s));
            let mut best = (lambda * lambda, NONE);
            grid.for_each_within(&p, lambda, |id| {
                let o = &to[id as usize];
                let d2 = (pos(o) - p).norm_squared();
                if d2 < best.0 && tan(o).dot(&t) > 0.0 {
                    best = (d2, id);
                }
            });
            best.1
        })
        .collect()
}

/// Bijective pairs (paper §4.2): even samples a of a lower curve and b of an upper curve such
/// that b is a's nearest upper sample and a is b's nearest lower sample. Grouped by curve
/// pair, each list sorted by the lower sample index.
pub(crate) fn bijective_pairs(
    curves: &[WaleCurve],
    lower: &[u32],
    upper: &[u32],
    lambda: f64,
) -> BTreeMap<(u32, u32), Vec<(u32, u32)>> {
    let lo = even_samples(curves, lower);
    let up = even_samples(curves, upper);
    let lo_to_up = nearest(curves, &lo, &up, lambda);
    let up_to_lo = nearest(curves, &up, &lo, lambda);
    let mut out: BTreeMap<(u32, u32), Vec<(u32, u32)>> = BTreeMap::new();
    for (li, &ui) in lo_to_up.iter().enumerate() {
        if ui != NONE && up_to_lo[ui as usize] == li as u32 {
            let (a, i) = lo[li];
            let (b, j) = up[ui as usize];
            out.entry((a, b)).or_default().push((i, j));
        }
    }
    out
}

/// Longest chain of pairs increasing in both indices (pairs come sorted by the first index),
/// which drops stray pairs such as those across a cut where a curve's two ends meet.
pub(crate) fn longest_monotone_chain(pairs: &[(u32, u32)]) -> Vec<(u32, u32)> {
    // Patience sorting on the second index, with predecessor links.
    let mut tails: Vec<usize> = Vec::new();
    let mut prev = vec![usize::MAX; pairs.len()];
    for (k, &(_, j)) in pairs.iter().enumerate() {
        let pos = tails.partition_point(|&t| pairs[t].1 < j);
        if pos > 0 {
            prev[k] = tails[pos - 1];
        }
        if pos == tails.len() {
            tails.push(k);
        } else {
            tails[pos] = k;
        }
    }
    let mut chain = Vec::new();
    let mut k = tails.last().copied().unwrap_or(usize::MAX);
    while k != usize::MAX {
        chain.push(pairs[k]);
        k = prev[k];
    }
    chain.reverse();
    chain
}

fn in_ranges(ranges: &[(u32, u32)], x: u32) -> bool {
    ranges.iter().any(|&(lo, hi)| lo <= x && x <= hi)
}

fn overlaps(ranges: &[(u32, u32)], a: u32, b: u32) -> bool {
    ranges.iter().any(|&(lo, hi)| lo <= b && a <= hi)
}

/// One DP node: anchor bridge (i, j) with its best cost from the source.
#[derive(Clone, Copy)]
struct Node {
    j: u32,
    cost: f64,
    prev: u32,
    op: u8,
}

/// The layered graph Γ of one strip for one λ.
struct Gamma {
    i0: u32,
    /// `layer_start[l]..layer_start[l+1]` are the nodes with i = i0 + 2l, sorted by j.
    layer_start: Vec<usize>,
    nodes: Vec<Node>,
}

impl Gamma {
    fn find(&self, i: u32, j: u32) -> Option<usize> {
        let l = ((i - self.i0) / 2) as usize;
        let (s, e) = (*self.layer_start.get(l)?, *self.layer_start.get(l + 1)?);
        self.nodes[s..e]
            .binary_search_by_key(&j, |n| n.j)
            .ok()
            .map(|k| s + k)
    }
}

impl Builder<'_> {
    fn mesh_pair(&mut self, ca: u32, cb: u32, pairs: &[(u32, u32)]) {
        let chain = longest_monotone_chain(pairs);
        let run = self.free_run(ca, cb, &chain);
        if run.len() < 2 {
            self.unmeshed += 1;
            return;
        }
        let (src, tgt) = (run[0], run[run.len() - 1]);
        let curves = self.curves;
        let (a, b) = (&curves[ca as usize], &curves[cb as usize]);

        // Diffusion penalties of the possible apexes: odd samples of A (B-/BB-advance) and
        // even samples of B (A-advance), against apexes of earlier strips.
        let (pen_a, pen_b) = if self.params.apex_diffusion {
            let pa: Vec<f64> = (src.0..=tgt.0)
                .map(|i| {
                    if i % 2 == 1 {
                        self.apex_index.penalty(&a.points[i as usize])
                    } else {
                        0.0
                    }
                })
                .collect();
            let pb: Vec<f64> = (src.1..=tgt.1)
                .map(|j| {
                    if j % 2 == 0 {
                        self.apex_index.penalty(&b.points[j as usize])
                    } else {
                        0.0
                    }
                })
                .collect();
            (pa, pb)
        } else {
            (Vec::new(), Vec::new())
        };
        let penalty = |v: &[f64], x: u32, base: u32| v.get((x - base) as usize).copied();

        let mut lambda = self.params.lambda_mm();
        let mut enlargements = 0;
        let (gamma, end, truncated) = loop {
            let g = shortest_paths(a, b, src, tgt, lambda, self.params.solver, |op, i, j| {
                if OPERATORS[op].apex_pairs == 0 {
                    return 0.0;
                }
                let p = if op == 1 {
                    penalty(&pen_b, j, src.1)
                } else {
                    penalty(&pen_a, i + 1, src.0)
                };
                p.unwrap_or(0.0) * OPERATORS[op].apex_pairs as f64
            });
            let reached = |&(i, j): &(u32, u32)| {
                g.find(i, j)
                    .filter(|&n| g.nodes[n].cost.is_finite())
                    .is_some()
            };
            if reached(&tgt) {
                break (g, tgt, false);
            }
            if enlargements == MAX_ENLARGEMENTS {
                // Stop at the farthest bijective pair that can be reached.
                match run[1..].iter().rev().find(|p| reached(p)) {
                    Some(&p) => break (g, p, true),
                    None => {
                        self.unmeshed += 1;
                        return;
                    }
                }
            }
            enlargements += 1;
            lambda *= 1.1;
        };

        // Walk back from the end anchor.
        let mut path: Vec<(u32, u32, u8)> = Vec::new();
        let mut n = gamma.find(end.0, end.1).unwrap_or(0);
        let mut i = end.0;
        while gamma.nodes[n].prev != NONE {
            let node = gamma.nodes[n];
            let prev = gamma.nodes[node.prev as usize];
            i -= 2;
            path.push((i, prev.j, node.op));
            n = node.prev as usize;
        }
        path.reverse();

        let strip_id = self.strips.len() as u32;
        let first_face = self.faces.len() as u32;
        let s_w = self.params.stitch_width_mm;
        self.bridge_ratios
            .push((a.points[src.0 as usize] - b.points[src.1 as usize]).norm() / s_w);
        let mut new_apexes = Vec::new();
        for &(i0, j0, op) in &path {
            let operator = &OPERATORS[op as usize];
            let (mut i, mut j) = (i0, j0);
            for &(di, dj) in operator.steps {
                let shape = match (di, dj) {
                    (1, 1) => FaceShape::Quad,
                    (1, 0) => FaceShape::TriangleOnA,
                    _ => FaceShape::TriangleOnB,
                };
                self.faces.push(Face {
                    strip: strip_id,
                    shape,
                    a: i,
                    b: j,
                });
                i += di;
                j += dj;
                self.bridge_ratios
                    .push((a.points[i as usize] - b.points[j as usize]).norm() / s_w);
            }
            match operator.apex_pairs {
                0 => {}
                _ if op == 1 => new_apexes.push((cb, j0)),
                _ => new_apexes.push((ca, i0 + 1)),
            }
            self.apex_pairs += operator.apex_pairs as usize;
        }
        if self.params.apex_diffusion {
            for &(c, s) in &new_apexes {
                self.apex_index
                    .insert(curves[c as usize].points[s as usize]);
            }
        }
        self.apexes.extend_from_slice(&new_apexes);
        self.used_above[ca as usize].push((src.0, end.0));
        self.used_below[cb as usize].push((src.1, end.1));
        let wale = (a.level - self.base_level) as u32;
        if enlargements > 0 || truncated {
            self.enlargements.push(LambdaEnlargement {
                wale,
                lower_curve: ca,
                upper_curve: cb,
                lambda_mm: lambda,
                enlargements,
                truncated,
            });
        }
        self.strips.push(Strip {
            wale,
            lower: ca,
            upper: cb,
            faces: (first_face, self.faces.len() as u32),
            lambda_mm: lambda,
            enlargements,
            truncated,
        });
    }

    /// The longest part of `chain` that does not run into sample ranges another strip already
    /// covers on the same side of A or B (where one curve faces two others, at a saddle).
    fn free_run(&self, ca: u32, cb: u32, chain: &[(u32, u32)]) -> Vec<(u32, u32)> {
        let (ua, ub) = (&self.used_above[ca as usize], &self.used_below[cb as usize]);
        if ua.is_empty() && ub.is_empty() {
            return chain.to_vec();
        }
        let mut best: Vec<(u32, u32)> = Vec::new();
        let mut cur: Vec<(u32, u32)> = Vec::new();
        for &p in chain {
            if in_ranges(ua, p.0) || in_ranges(ub, p.1) {
                if cur.len() > best.len() {
                    best = std::mem::take(&mut cur);
                }
                cur.clear();
                continue;
            }
            if let Some(&q) = cur.last() {
                if overlaps(ua, q.0, p.0) || overlaps(ub, q.1, p.1) {
                    if cur.len() > best.len() {
                        best = std::mem::take(&mut cur);
                    }
                    cur.clear();
                }
            }
            cur.push(p);
        }
        if cur.len() > best.len() {
            best = cur;
        }
        best
    }
}

/// Calls `edge(from, to, weight, op)` for every edge of Γ: operator `op` applied at node
/// `from` (weight = new bridge length + diffusion term) ends at node `to`.
fn for_each_edge(
    g: &Gamma,
    a: &WaleCurve,
    b: &WaleCurve,
    lambda: f64,
    layer: usize,
    penalty: &impl Fn(usize, u32, u32) -> f64,
    mut edge: impl FnMut(usize, usize, f64, u8),
) {
    let i = g.i0 + 2 * layer as u32;
    for n in g.layer_start[layer]..g.layer_start[layer + 1] {
        let j = g.nodes[n].j;
        for (op, operator) in OPERATORS.iter().enumerate() {
            let Some(weight) = operator_weight(a, b, i, j, operator, lambda) else {
                continue;
            };
            let dj: u32 = operator.steps.iter().map(|s| s.1).sum();
            if let Some(t) = g.find(i + 2, j + dj) {
                edge(n, t, weight + penalty(op, i, j), op as u8);
            }
        }
    }
}

/// Builds Γ for one strip and λ and finds the shortest paths from `src` with `solver`.
/// `penalty(op, i, j)` is the diffusion term of operator `op` applied at anchor (i, j).
fn shortest_paths(
    a: &WaleCurve,
    b: &WaleCurve,
    src: (u32, u32),
    tgt: (u32, u32),
    lambda: f64,
    solver: PathSolver,
    penalty: impl Fn(usize, u32, u32) -> f64,
) -> Gamma {
    let mut g = anchors(a, b, src, tgt, lambda);
    let Some(s) = g.find(src.0, src.1) else {
        return g;
    };
    let layers = g.layer_start.len() - 1;
    match solver {
        PathSolver::Layered => {
            // Every edge goes from layer l to l+1: relaxing layers in order is Dijkstra's
            // algorithm on this DAG without a heap.
            g.nodes[s].cost = 0.0;
            let mut relax: Vec<(usize, usize, f64, u8)> = Vec::new();
            for l in 0..layers.saturating_sub(1) {
                relax.clear();
                for_each_edge(&g, a, b, lambda, l, &penalty, |n, t, w, op| {
                    relax.push((n, t, w, op))
                });
                for &(n, t, w, op) in &relax {
                    let from = g.nodes[n].cost;
                    if from.is_finite() && from + w < g.nodes[t].cost {
                        g.nodes[t].cost = from + w;
                        g.nodes[t].prev = n as u32;
                        g.nodes[t].op = op;
                    }
                }
            }
        }
        PathSolver::Petgraph => {
            use petgraph::graph::{DiGraph, NodeIndex};
            use petgraph::visit::EdgeRef;
            let mut pg: DiGraph<(), (f64, u8)> =
                DiGraph::with_capacity(g.nodes.len(), 4 * g.nodes.len());
            for _ in 0..g.nodes.len() {
                pg.add_node(());
            }
            for l in 0..layers.saturating_sub(1) {
                for_each_edge(&g, a, b, lambda, l, &penalty, |n, t, w, op| {
                    pg.add_edge(NodeIndex::new(n), NodeIndex::new(t), (w, op));
                });
            }
            let cost = petgraph::algo::dijkstra(&pg, NodeIndex::new(s), None, |e| e.weight().0);
            for (node, c) in &cost {
                g.nodes[node.index()].cost = *c;
            }
            // Dijkstra gives costs only; the predecessor is the first incoming edge that
            // realises a node's cost (the same sum, so exact equality holds).
            for n in 0..g.nodes.len() {
                if n == s || !g.nodes[n].cost.is_finite() {
                    continue;
                }
                let here = g.nodes[n].cost;
                for e in pg.edges_directed(NodeIndex::new(n), petgraph::Direction::Incoming) {
                    let p = e.source().index();
                    if g.nodes[p].cost + e.weight().0 == here {
                        g.nodes[n].prev = p as u32;
                        g.nodes[n].op = e.weight().1;
                        break;
                    }
                }
            }
        }
    }
    g
}

/// Total length of the bridges an operator adds from anchor (i, j), or None when one of them
/// is not shorter than λ or runs past the curve's end.
pub(crate) fn operator_weight(
    a: &WaleCurve,
    b: &WaleCurve,
    i: u32,
    j: u32,
    op: &Operator,
    lambda: f64,
) -> Option<f64> {
    let (mut i, mut j) = (i as usize, j as usize);
    let mut total = 0.0;
    for &(di, dj) in op.steps {
        i += di as usize;
        j += dj as usize;
        let (pa, pb) = (a.points.get(i)?, b.points.get(j)?);
        let len = (pa - pb).norm();
        if len >= lambda {
            return None;
        }
        total += len;
    }
    Some(total)
}

/// Candidate anchor bridges between even samples of A in [src.0, tgt.0] and of B in
/// [src.1, tgt.1], shorter than λ, with agreeing tangents.
fn anchors(a: &WaleCurve, b: &WaleCurve, src: (u32, u32), tgt: (u32, u32), lambda: f64) -> Gamma {
    let mut grid = PointGrid::new(2.0 * lambda);
    for j in (src.1..=tgt.1).step_by(2) {
        grid.insert(j, &b.points[j as usize]);
    }
    let mut layer_start = vec![0usize];
    let mut nodes: Vec<Node> = Vec::new();
    let mut layer: Vec<u32> = Vec::new();
    for i in (src.0..=tgt.0).step_by(2) {
        let (p, t) = (a.points[i as usize], a.tangents[i as usize]);
        layer.clear();
        grid.for_each_within(&p, lambda, |j| {
            let q = b.points[j as usize];
            if (q - p).norm() < lambda && b.tangents[j as usize].dot(&t) > 0.0 {
                layer.push(j);
            }
        });
        layer.sort_unstable();
        nodes.extend(layer.iter().map(|&j| Node {
            j,
            cost: f64::INFINITY,
            prev: NONE,
            op: 0,
        }));
        layer_start.push(nodes.len());
    }
    Gamma {
        i0: src.0,
        layer_start,
        nodes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::NoProgress;
    use crate::stitch::{testmesh, wale_curves};
    use petgraph::graph::{DiGraph, NodeIndex};

    fn curve(level: i64, pts: Vec<Vector3<f64>>) -> WaleCurve {
        let n = pts.len();
        WaleCurve {
            level,
            tangents: vec![Vector3::new(0.0, 1.0, 0.0); n],
            length_mm: 0.0,
            points: pts,
            band_below: 0,
            band_above: 0,
            first_triangle: 0,
        }
    }

    fn line(x: f64, n: usize, step: f64) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|k| Vector3::new(x, k as f64 * step, 0.0))
            .collect()
    }

    #[test]
    fn parallel_equal_curves_give_only_quads() {
        let curves = vec![curve(1, line(0.0, 21, 2.0)), curve(2, line(3.0, 21, 2.0))];
        let params = StitchParams::new(3.0, 2.0);
        let build = build(&curves, &params, &NoProgress).unwrap();
        assert_eq!(build.faces.len(), 20);
        assert!(build.faces.iter().all(|f| f.shape == FaceShape::Quad));
        assert_eq!(build.report.apex_pairs, 0);
        assert!((build.report.bridges.max - 1.0).abs() < 1e-12);
    }

    #[test]
    fn shorter_upper_curve_uses_right_end_pairs() {
        // B has 12 segments against A's 20: four A-advances are needed.
        let curves = vec![
            curve(1, line(0.0, 21, 2.0)),
            curve(2, line(3.0, 13, 40.0 / 12.0)),
        ];
        let params = StitchParams::new(3.0, 2.0);
        let build = build(&curves, &params, &NoProgress).unwrap();
        let tris = build
            .faces
            .iter()
            .filter(|f| f.shape == FaceShape::TriangleOnA)
            .count();
        assert_eq!(tris, 8);
        assert_eq!(build.report.apex_pairs, 4);
        // The faces cover A and B completely and in order.
        let last = build.faces.last().unwrap();
        assert_eq!(last.a + 1, 20);
        assert_eq!(build.bridges().count(), build.faces.len() + 1);
    }

    #[test]
    fn longer_upper_curve_uses_left_end_pairs() {
        let curves = vec![
            curve(1, line(0.0, 13, 40.0 / 12.0)),
            curve(2, line(3.0, 21, 2.0)),
        ];
        let params = StitchParams::new(3.0, 2.0);
        let build = build(&curves, &params, &NoProgress).unwrap();
        let tris = build
            .faces
            .iter()
            .filter(|f| f.shape == FaceShape::TriangleOnB)
            .count();
        assert_eq!(tris, 8);
        // Parity alternates along the strip: every face's direction differs from the next.
        for w in build.faces.windows(2) {
            assert_ne!(w[0].parity(), w[1].parity());
        }
    }

    #[test]
    fn monotone_chain_drops_strays() {
        let pairs = vec![(0, 40), (2, 2), (4, 4), (6, 6), (8, 0), (10, 10)];
        assert_eq!(
            longest_monotone_chain(&pairs),
            vec![(2, 2), (4, 4), (6, 6), (10, 10)]
        );
    }

    /// The layered relaxation finds the same cost as petgraph's Dijkstra (A*) on Γ.
    #[test]
    fn layered_relaxation_matches_petgraph_dijkstra() {
        let mesh = testmesh::hemisphere(40.0, 24, 64);
        let f = testmesh::sphere_distance(&mesh, Vector3::new(40.0, 0.0, 0.0), 40.0);
        let curves = wale_curves(&mesh, &f, 3.0, 2.0).unwrap();
        let lambda = 3.0 + 4.0;
        let mut checked = 0;
        for w in curves.windows(2) {
            let (a, b) = (&w[0], &w[1]);
            let local = vec![a.clone(), b.clone()];
            let pairs = bijective_pairs(&local, &[0], &[1], lambda);
            let Some(list) = pairs.get(&(0, 1)) else {
                continue;
            };
            let chain = longest_monotone_chain(list);
            if chain.len() < 2 {
                continue;
            }
            let (src, tgt) = (chain[0], chain[chain.len() - 1]);
            let g = shortest_paths(a, b, src, tgt, lambda, PathSolver::Layered, |_, _, _| 0.0);
            let mine = g.find(tgt.0, tgt.1).map(|n| g.nodes[n].cost);

            let mut pg: DiGraph<(u32, u32), f64> = DiGraph::new();
            let mut ids: BTreeMap<(u32, u32), NodeIndex> = BTreeMap::new();
            for (l, win) in g.layer_start.windows(2).enumerate() {
                for n in &g.nodes[win[0]..win[1]] {
                    let key = (g.i0 + 2 * l as u32, n.j);
                    ids.insert(key, pg.add_node(key));
                }
            }
            for (&(i, j), &from) in &ids {
                for op in &OPERATORS {
                    let dj: u32 = op.steps.iter().map(|s| s.1).sum();
                    if let (Some(w), Some(&to)) = (
                        operator_weight(a, b, i, j, op, lambda),
                        ids.get(&(i + 2, j + dj)),
                    ) {
                        pg.add_edge(from, to, w);
                    }
                }
            }
            let theirs =
                petgraph::algo::astar(&pg, ids[&src], |n| n == ids[&tgt], |e| *e.weight(), |_| 0.0)
                    .map(|(c, _)| c);
            match (mine, theirs) {
                (Some(m), Some(t)) if m.is_finite() => {
                    assert!((m - t).abs() < 1e-9, "{m} vs {t}");
                    checked += 1;
                }
                (Some(m), None) => assert!(m.is_infinite()),
                (m, t) => panic!("disagree: {m:?} vs {t:?}"),
            }
        }
        assert!(checked > 5);
    }
}
