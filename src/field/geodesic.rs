//! Geodesic distance on a triangle mesh by window propagation: the exact method the paper uses
//! (§4.1: MMP, Surazhsky et al. 2005 "Fast exact and approximate geodesics on meshes", with the
//! vertex filtering of Xin & Wang 2009 "Improving Chen and Han's algorithm on the discrete
//! geodesic problem"), plus window merging that keeps it fast and never gives a distance
//! shorter than a real path on the surface.
//!
//! A *window* is an interval of an edge together with the wave that reaches it straight through
//! a strip of faces unfolded into one plane ([`Wave`]: from a point at a known distance, or the
//! parallel wave leaving the inside of a source segment). Windows are taken from a priority queue
//! in order of their smallest distance and carried across the face beyond their edge: the rays
//! through the window's ends cut the face's two far edges into the child windows, and when the
//! face's third corner R lies between those rays it gets the straight distance D(R). The
//! unfoldings only continue through faces the path really crosses.
//!
//! Shortest paths can also bend, but only round vertices where the surface does not let them
//! pass straight: saddle vertices (angle sum > 2π) and boundary vertices (angle sum > π). Such a
//! vertex becomes a *pseudo-source*: when its distance is final, it emits point waves into the
//! directions that no straight path through it reaches (its "shadow", more than π away from the
//! direction the path came from on both sides).
//!
//! Windows that cannot give any point a shorter path are dropped; each test proves that every
//! point of the window has a shorter real path:
//! - through an end vertex U of the window's edge: D(far end) > d(U) + |U far end| (D changes by
//!   at most 1 per unit along the edge, the path through U by exactly 1);
//! - through the corner opposite the edge in either adjacent face: min over the window of
//!   D(X) − d(W) − |X W| > 0 (evaluated exactly: at the ends and the one critical point);
//! - "one angle, one split" (Chen & Han 1990): of the windows entering a face through the same
//!   edge and covering its third corner, only the one with the shortest path to the corner keeps
//!   both children; the others keep the child on their side of that path;
//! - a pseudo-source's waves are dropped once the vertex has been reached by a shorter path (it
//!   then emits new ones).
//!
//! Without more, this is exact (it reproduces PyPI `gdist` to 1e-9 on the test meshes) but the
//! number of windows grows like n^1.5 (2.8 million on a 31k-triangle hemisphere). So two queued
//! windows on the same edge are merged into one ([`super::wave::merge`]) when that costs at most
//! [`MERGE_TOLERANCE`] of the edge's length: the kept wave is raised until it is at least both
//! windows' real distances on the edge, so every distance it gives beyond is at least the
//! length of a real path (to the edge point, then straight on), and its rays must reach all that
//! the replaced window's rays reached. Hence: **no vertex ever gets a distance below the length
//! of a real surface path**, so never below the straight line either; the error is one-sided
//! and measured against `gdist` in the tests (docs/field.md).
//!
//! Finally every vertex is checked against its edge neighbours (d(v) ≤ d(u) + |uv|); where a
//! path along edges is shorter (merges can leave small excesses), a Dijkstra pass over the edges
//! takes it ([`Propagation::repaired`]). That too only ever uses real paths.
//!
//! Sources enter exactly: source vertices are point sources; source edges, points inside edges
//! and plane crossings inside faces are segments, whose distance on each edge of their face is
//! split into the parts closest to either end (point waves) and the part closest to the inside
//! (a line wave).

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;
use std::f64::consts::PI;

use nalgebra::Vector3;

use super::fan::Fans;
use super::layout::{EdgeLayout, Layouts};
use super::source::ResolvedSource;
use super::wave::{merge, Wave};
use crate::mesh::{Adjacency, TriMesh, NO_FACE};
use crate::progress::Progress;

/// At most this many windows per face (plus a constant) are created before the propagation
/// gives up and finishes with paths along edges (a bound on time for pathological meshes; real
/// garments need a few dozen per face).
pub const WINDOWS_PER_FACE_LIMIT: u64 = 2_000;

/// The result of one propagation.
#[derive(Debug, Clone, PartialEq)]
pub struct Propagation {
    /// Distance per vertex (∞ where unreachable).
    pub distance: Vec<f64>,
    /// Windows created.
    pub windows: u64,
    /// Pseudo-source vertices that emitted waves (source vertices included).
    pub pseudo_sources: u64,
    /// Vertices whose distance the final edge check shortened (see the module docs).
    pub repaired: usize,
    /// Windows merged into a queued one.
    pub merges: u64,
    /// The largest shortening the final edge check made (mm).
    pub repair_max_mm: f64,
    /// Whether the window limit was reached (the field is then only an upper bound).
    pub limit_reached: bool,
}

/// A distance ordered by `total_cmp`, for the heap.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Key(f64);
impl Eq for Key {}
impl PartialOrd for Key {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Key {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// Two queued windows on one face edge are merged into one when that lengthens no distance by
/// more than this fraction of the edge's length (see [`merge`]). Each merge keeps every distance
/// at or above a real path's length; the excesses of the merges along a path add up to at most
/// this fraction of the lengths of the edges the path crosses (about twice its length), and in
/// practice to far less (see docs/field.md for measured errors).
pub const MERGE_TOLERANCE: f64 = 1e-3;

/// A pseudo-source reached through a merged wave knows the direction its path arrives from
/// only approximately: its shadow is widened by this angle (radians) on both sides, so that no
/// thin wedge between the shadow and the straight paths beside it is left unreached. (Measured:
/// 0.002 left wedges on the saddle test, 0.005 none; wider only costs windows.)
pub const APPROXIMATE_DIRECTION_MARGIN: f64 = 0.005;

/// Queue entries taken between two progress reports (each report counts over all vertices, a
/// small cost next to the windows those entries propagate).
const PROGRESS_EVERY_POPS: u64 = 1 << 15;

/// Heap ids with this bit set are pseudo-source vertices, the others windows.
const VERTEX: u32 = 1 << 31;
/// No pseudo-source vertex (a window from the true source).
const NONE: u32 = u32::MAX;

/// A window on edge `edge` of face `face`, in that edge's layout frame (see [`super::layout`]).
#[derive(Debug, Clone, Copy)]
struct Window {
    face: u32,
    edge: u8,
    /// The pseudo-source vertex the wave comes from, and its distance when it emitted it.
    origin: u32,
    origin_dist: f64,
    b0: f64,
    b1: f64,
    wave: Wave,
    /// The queue entry that is current (entries with another stamp are stale).
    stamp: u32,
    /// Whether the wave is a real unfolding (no merge in its history): only such a wave's ray
    /// to a face's third corner is a real path that "one angle, one split" may rely on.
    exact: bool,
    /// The next queued window on the same face edge, or `NONE`.
    next: u32,
}

/// Local index of vertex `v` in triangle `tri` (the caller guarantees it is there).
fn local(tri: &[u32; 3], v: u32) -> usize {
    tri.iter().position(|&x| x == v).unwrap_or(0)
}

/// `a > b`, false when either is NaN: `!exceeds(…)` rejects NaN lengths too.
fn exceeds(a: f64, b: f64) -> bool {
    a > b
}

/// Whether `d` is a real improvement on `current` (rounding noise is not).
fn improves(d: f64, current: f64) -> bool {
    d < current - 1e-12 * d.max(1.0)
}

/// Unsigned geodesic distance from `source` to every vertex.
pub fn propagate(
    mesh: &TriMesh,
    adjacency: &Adjacency,
    fans: &Fans,
    layouts: &Layouts,
    source: &ResolvedSource,
    progress: &dyn Progress,
) -> Propagation {
    let n = mesh.vertex_count();
    let pseudo = fans
        .vertices
        .iter()
        .map(|f| {
            if f.boundary {
                f.total > PI + 1e-9
            } else {
                f.total > 2.0 * PI + 1e-9
            }
        })
        .collect();
    let mut s = Solver {
        mesh,
        progress,
        adjacency,
        fans,
        layouts,
        pseudo,
        dist: vec![f64::INFINITY; n],
        phi: vec![f64::NAN; n],
        approx: vec![false; n],
        split_dist: vec![f64::INFINITY; 3 * mesh.triangle_count()],
        split_x: vec![0.0; 3 * mesh.triangle_count()],
        windows: Vec::new(),
        free: Vec::new(),
        slot_head: vec![NONE; 3 * mesh.triangle_count()],
        heap: BinaryHeap::new(),
        stamp: 0,
        created: 0,
        merges: 0,
        pseudo_sources: 0,
    };
    s.seed(source);
    // Also keeps the 32-bit queue stamps from wrapping round.
    let limit = (WINDOWS_PER_FACE_LIMIT * mesh.triangle_count() as u64 + 1_000_000)
        .min(u64::from(u32::MAX / 2));
    let limit_reached = s.run(limit);
    if limit_reached {
        tracing::warn!(
            windows = s.created,
            "geodesic window limit reached: the rest of the field follows mesh edges"
        );
    }
    let before = s.dist.clone();
    let repaired = s.repair();
    let repair_max_mm = before
        .iter()
        .zip(&s.dist)
        .filter(|(b, a)| b.is_finite() && a.is_finite())
        .fold(0.0f64, |m, (b, a)| m.max(b - a));
    Propagation {
        distance: s.dist,
        windows: s.created,
        pseudo_sources: s.pseudo_sources,
        repaired,
        merges: s.merges,
        repair_max_mm,
        limit_reached,
    }
}

struct Solver<'a> {
    mesh: &'a TriMesh,
    /// Told how many vertices have their final distance, now and then.
    progress: &'a dyn Progress,
    adjacency: &'a Adjacency,
    fans: &'a Fans,
    layouts: &'a Layouts,
    /// Saddle and boundary vertices, where shortest paths may bend.
    pseudo: Vec<bool>,
    dist: Vec<f64>,
    /// Fan angle (see [`super::fan`]) of the direction the vertex's path came from; NaN when it
    /// came from inside a source face (the vertex then emits into every direction).
    phi: Vec<f64>,
    /// Whether that direction comes from a merged (approximate) wave.
    approx: Vec<bool>,
    /// Per face edge: the shortest path to the face's third corner through that edge so far, and
    /// where it crosses the edge ("one angle, one split").
    split_dist: Vec<f64>,
    split_x: Vec<f64>,
    /// Windows in the queue (slots are reused through `free`).
    windows: Vec<Window>,
    free: Vec<u32>,
    /// Per face edge, the first of its queued windows (linked through `Window::next`).
    slot_head: Vec<u32>,
    /// Queue entries: (distance, id, stamp); a window's id with its current stamp, or a
    /// pseudo-source vertex's id with `VERTEX` set.
    heap: BinaryHeap<Reverse<(Key, u32, u32)>>,
    stamp: u32,
    created: u64,
    merges: u64,
    pseudo_sources: u64,
}

impl Solver<'_> {
    /// Takes windows and pseudo-sources from the queue until it is empty; true if `limit`
    /// windows were created first.
    fn run(&mut self, limit: u64) -> bool {
        let mut pops = 0u64;
        while let Some(Reverse((Key(d), id, stamp))) = self.heap.pop() {
            pops += 1;
            if pops % PROGRESS_EVERY_POPS == 0 {
                // Queue keys never decrease, so every vertex at or below `d` is final: the
                // count is the real work done, and it only grows.
                let settled = self.dist.iter().filter(|&&x| x <= d).count();
                self.progress.advance(settled as u64);
            }
            if id & VERTEX != 0 {
                let v = id & !VERTEX;
                if d == self.dist[v as usize] {
                    self.emit_fan(v, d, self.phi[v as usize]);
                }
                continue;
            }
            let w = self.windows[id as usize];
            if w.stamp != stamp {
                continue; // merged since: a newer entry is queued
            }
            self.unlink(id);
            self.free.push(id);
            if w.origin != NONE && self.dist[w.origin as usize] < w.origin_dist {
                continue; // the pseudo-source was reached by a shorter path: it emitted anew
            }
            if self.dominated(w.face as usize, w.edge as usize, w.b0, w.b1, &w.wave, None) {
                continue;
            }
            self.propagate_window(&w);
            if self.created + self.merges > limit {
                self.heap.clear();
                return true;
            }
        }
        false
    }

    /// Gives `v` the distance `d` if it is shorter; a pseudo-source is then queued, with the
    /// direction `phi` its path arrives from (only computed for pseudo-sources).
    fn relax(&mut self, v: u32, d: f64, phi: impl FnOnce(&Self) -> f64) {
        let i = v as usize;
        if !improves(d, self.dist[i]) {
            return;
        }
        self.dist[i] = d;
        if self.pseudo[i] {
            self.phi[i] = phi(self);
            self.heap.push(Reverse((Key(d), v | VERTEX, 0)));
        }
    }

    /// Takes a popped window off its face edge's list of queued windows.
    fn unlink(&mut self, id: u32) {
        let w = self.windows[id as usize];
        let slot = 3 * w.face as usize + w.edge as usize;
        if self.slot_head[slot] == id {
            self.slot_head[slot] = w.next;
            return;
        }
        let mut at = self.slot_head[slot];
        while at != NONE {
            let next = self.windows[at as usize].next;
            if next == id {
                self.windows[at as usize].next = w.next;
                return;
            }
            at = next;
        }
    }

    /// Queues window `w` under a fresh stamp.
    fn queue(&mut self, id: u32) {
        self.stamp = self.stamp.wrapping_add(1);
        let w = &mut self.windows[id as usize];
        w.stamp = self.stamp;
        let key = w.wave.min_on_edge(w.b0, w.b1);
        self.heap.push(Reverse((Key(key), id, self.stamp)));
    }

    /// Merges the new window into a queued one on the same face edge if that costs little
    /// (see [`MERGE_TOLERANCE`]); true if it did.
    fn merge_into_queued(&mut self, slot: usize, lo: f64, hi: f64, wave: &Wave, len: f64) -> bool {
        let tolerance = MERGE_TOLERANCE * len;
        let touch = 1e-9 * len;
        let mut at = self.slot_head[slot];
        while at != NONE {
            let u = self.windows[at as usize];
            if u.b0 <= hi + touch && lo <= u.b1 + touch {
                if let Some((b0, b1, merged, _)) =
                    merge((u.b0, u.b1, &u.wave), (lo, hi, wave), tolerance)
                {
                    let w = &mut self.windows[at as usize];
                    w.b0 = b0;
                    w.b1 = b1;
                    w.wave = merged;
                    // The merged wave stands for two sources: it is no pseudo-source's any more,
                    // and no real unfolding.
                    w.origin = NONE;
                    w.exact = false;
                    self.queue(at);
                    self.merges += 1;
                    return true;
                }
            }
            at = u.next;
        }
        false
    }

    /// Queues a window given in the frame of edge `j` of face `g` *seen from the face across
    /// it*: origin at the edge's end corner `j + 1`, x-axis towards corner `j`, y-axis away from
    /// `g`. `third` is `g`'s corner off the edge, with its position in that frame.
    #[allow(clippy::too_many_arguments)] // one window's parts, assembled by the two callers
    fn emit(
        &mut self,
        g: usize,
        j: usize,
        lo: f64,
        hi: f64,
        wave: Wave,
        third: Option<(u32, f64, f64)>,
        origin: u32,
        origin_dist: f64,
        exact: bool,
    ) {
        let Some(across) = self.layouts.across(g, j) else {
            return; // a boundary edge: nothing beyond
        };
        let (h, e) = (across.face as usize, across.edge);
        let len = self.layouts.edges[h][e].len;
        let (mut lo, mut hi) = (lo.min(hi).max(0.0), hi.max(lo).min(len));
        let (mut wave, mut third) = (wave, third);
        if across.same_direction {
            (lo, hi) = (len - hi, len - lo);
            wave = wave.mirrored(len);
            third = third.map(|(v, x, y)| (v, len - x, y));
        }
        if !exceeds(hi - lo, 1e-12 * len) {
            return;
        }
        if self.dominated(h, e, lo, hi, &wave, third) {
            return;
        }
        let slot = 3 * h + e;
        if self.merge_into_queued(slot, lo, hi, &wave, len) {
            return;
        }
        let window = Window {
            face: h as u32,
            edge: e as u8,
            origin,
            origin_dist,
            b0: lo,
            b1: hi,
            wave,
            stamp: 0,
            exact,
            next: self.slot_head[slot],
        };
        let id = match self.free.pop() {
            Some(id) => {
                self.windows[id as usize] = window;
                id
            }
            None => {
                self.windows.push(window);
                (self.windows.len() - 1) as u32
            }
        };
        self.slot_head[slot] = id;
        self.created += 1;
        self.queue(id);
    }

    /// Whether every point of the window `[lo, hi]` on edge `e` of face `h` has a shorter path
    /// through a vertex with a known distance (see the module docs).
    fn dominated(
        &self,
        h: usize,
        e: usize,
        lo: f64,
        hi: f64,
        wave: &Wave,
        third: Option<(u32, f64, f64)>,
    ) -> bool {
        let tri = self.mesh.triangles[h];
        let lay = self.layouts.edges[h][e];
        let d0 = self.dist[tri[e] as usize];
        if d0.is_finite() && wave.at(hi, 0.0) > (d0 + hi) * (1.0 + 1e-12) {
            return true;
        }
        let d1 = self.dist[tri[(e + 1) % 3] as usize];
        if d1.is_finite() && wave.at(lo, 0.0) > (d1 + lay.len - lo) * (1.0 + 1e-12) {
            return true;
        }
        let dw = self.dist[tri[(e + 2) % 3] as usize];
        if dw.is_finite() && wave.beaten_by_vertex(lo, hi, lay.rx, lay.ry, dw) {
            return true;
        }
        if let Some((t, tx, ty)) = third {
            let dt = self.dist[t as usize];
            if dt.is_finite() && wave.beaten_by_vertex(lo, hi, tx, ty, dt) {
                return true;
            }
        }
        false
    }

    /// Carries a window across the face beyond its edge.
    fn propagate_window(&mut self, w: &Window) {
        let (g, k) = (w.face as usize, w.edge as usize);
        let EdgeLayout { len, rx, ry } = self.layouts.edges[g][k];
        if !exceeds(ry, 0.0) {
            return; // a degenerate face lets no path through
        }
        let tri = self.mesh.triangles[g];
        let (p, q, r) = (tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]);
        let Some(xr) = w.wave.crossing(rx, ry) else {
            return;
        };
        let tol = 1e-10 * len;
        let split = xr >= w.b0 - tol && xr <= w.b1 + tol;
        let (mut left, mut right) = (split || xr > w.b1, split || xr < w.b0);
        if split {
            let d_r = w.wave.at(rx, ry);
            let slot = 3 * g + k;
            if d_r > self.split_dist[slot] * (1.0 + 1e-12) {
                // A shorter path to R crosses this edge already: this window's rays on the far
                // side of it are beaten by that path.
                if xr < self.split_x[slot] {
                    right = false;
                } else {
                    left = false;
                }
            } else if w.exact {
                self.split_dist[slot] = d_r;
                self.split_x[slot] = xr;
            }
            let kr = (k + 2) % 3;
            if improves(d_r, self.dist[r as usize]) {
                self.approx[r as usize] = !w.exact;
            }
            self.relax(r, d_r, |s| {
                let (dx, dy) = w.wave.towards_source(rx, ry);
                let (px, py) = (-rx, -ry);
                let beta = (px * dy - py * dx).abs().atan2(px * dx + py * dy);
                let corner = s.fans.corners[g][kr];
                corner.start + beta.clamp(0.0, corner.angle)
            });
        }
        if left {
            // Child on edge R → P (local k + 2), frame origin P, x towards R.
            let a = (rx * rx + ry * ry).sqrt();
            let (tx, ty) = (rx / a, ry / a);
            let mu0 = w.wave.ray_hit(w.b0, 0.0, 0.0, tx, ty);
            let mu1 = if split {
                a
            } else {
                w.wave.ray_hit(w.b1, 0.0, 0.0, tx, ty)
            };
            let wave = w.wave.in_frame(0.0, 0.0, tx, ty);
            let third = Some((q, len * tx, -len * ty));
            self.emit(
                g,
                (k + 2) % 3,
                mu0,
                mu1,
                wave,
                third,
                w.origin,
                w.origin_dist,
                w.exact,
            );
        }
        if right {
            // Child on edge Q → R (local k + 1), frame origin R, x towards Q.
            let (ex, ey) = (len - rx, -ry);
            let c = (ex * ex + ey * ey).sqrt();
            let (tx, ty) = (ex / c, ey / c);
            let mu0 = if split {
                0.0
            } else {
                w.wave.ray_hit(w.b0, rx, ry, tx, ty)
            };
            let mu1 = w.wave.ray_hit(w.b1, rx, ry, tx, ty);
            let wave = w.wave.in_frame(rx, ry, tx, ty);
            let (dx, dy) = (-rx, -ry);
            let third = Some((p, dx * tx + dy * ty, dy * tx - dx * ty));
            self.emit(
                g,
                (k + 1) % 3,
                mu0,
                mu1,
                wave,
                third,
                w.origin,
                w.origin_dist,
                w.exact,
            );
        }
    }

    /// A pseudo-source `v` at distance `d` emits point waves into its shadow: the fan
    /// directions more than π from `phi` on both sides (all of them when `phi` is NaN), and
    /// offers its neighbours the paths along its edges.
    fn emit_fan(&mut self, v: u32, d: f64, phi: f64) {
        self.pseudo_sources += 1;
        let fan = self.fans.vertices[v as usize];
        let margin = if self.approx[v as usize] {
            APPROXIMATE_DIRECTION_MARGIN
        } else {
            1e-9
        };
        let shadow = shadow(fan.total, fan.boundary, phi, margin);
        let pv = self.mesh.positions[v as usize];
        for &f in self.adjacency.vertex_faces(v) {
            let f = f as usize;
            let tri = self.mesh.triangles[f];
            let k = local(&tri, v);
            let corner = self.fans.corners[f][k];
            let j = (k + 1) % 3; // the edge opposite v, from corner k + 1 to corner k + 2
            let lay = self.layouts.edges[f][j];
            for &(lo, hi) in shadow.iter().flatten() {
                let b1 = lo.max(corner.start) - corner.start;
                let b2 = hi.min(corner.start + corner.angle) - corner.start;
                if !exceeds(b2, b1) || !exceeds(lay.ry, 0.0) {
                    continue;
                }
                let x1 = edge_point(&lay, b1, corner.angle);
                let x2 = edge_point(&lay, b2, corner.angle);
                let wave = Wave::Point {
                    x: lay.len - lay.rx,
                    y: -lay.ry,
                    sigma: d,
                };
                self.emit(f, j, lay.len - x2, lay.len - x1, wave, None, v, d, true);
            }
            for n in [tri[(k + 1) % 3], tri[(k + 2) % 3]] {
                let spoke = (self.mesh.positions[n as usize] - pv).norm();
                if improves(d + spoke, self.dist[n as usize]) {
                    self.approx[n as usize] = false;
                }
                self.relax(n, d + spoke, |s| spoke_angle(s.mesh, s.fans, f, n, v));
            }
        }
    }

    /// Queues the source: source vertices as pseudo-sources at distance 0 emitting everywhere,
    /// and every segment (source edges, points on edges, plane crossings) in each of its faces.
    fn seed(&mut self, source: &ResolvedSource) {
        for &v in &source.vertices {
            self.dist[v as usize] = 0.0;
            self.phi[v as usize] = f64::NAN;
            self.heap.push(Reverse((Key(0.0), v | VERTEX, 0)));
        }
        let corner = |tri: &[u32; 3], v: u32| {
            let mut b = [0.0; 3];
            b[local(tri, v)] = 1.0;
            b
        };
        let mut pieces: Vec<(usize, [f64; 3], [f64; 3])> = Vec::new();
        let edge_faces = |a: u32, b: u32| {
            self.adjacency
                .edge_index(a, b)
                .map(|e| self.adjacency.edge_faces[e as usize])
                .unwrap_or([NO_FACE, NO_FACE])
        };
        for &[a, b] in &source.edges {
            for f in edge_faces(a, b).into_iter().filter(|&f| f != NO_FACE) {
                let tri = &self.mesh.triangles[f as usize];
                pieces.push((f as usize, corner(tri, a), corner(tri, b)));
            }
        }
        for &([a, b], t) in &source.edge_points {
            for f in edge_faces(a, b).into_iter().filter(|&f| f != NO_FACE) {
                let tri = &self.mesh.triangles[f as usize];
                let (ba, bb) = (corner(tri, a), corner(tri, b));
                let at: [f64; 3] = std::array::from_fn(|i| ba[i] * (1.0 - t) + bb[i] * t);
                pieces.push((f as usize, at, at));
            }
        }
        for &(f, [b0, b1]) in &source.face_segments {
            if (f as usize) < self.mesh.triangle_count() {
                pieces.push((f as usize, b0, b1));
            }
        }
        for (f, b0, b1) in pieces {
            self.seed_segment(f, b0, b1);
        }
    }

    /// The segment between barycentric points `b0` and `b1` of face `f` as a source: its
    /// corners get their in-face distance, each edge with a face beyond the windows of the
    /// segment's distance on it.
    fn seed_segment(&mut self, f: usize, b0: [f64; 3], b1: [f64; 3]) {
        let tri = self.mesh.triangles[f];
        let at = |b: [f64; 3]| -> Vector3<f64> {
            (0..3).fold(Vector3::zeros(), |acc, i| {
                acc + self.mesh.positions[tri[i] as usize] * b[i]
            })
        };
        let (q0, q1) = (at(b0), at(b1));
        for &c in &tri {
            let d = segment_distance(&self.mesh.positions[c as usize], &q0, &q1);
            self.relax(c, d, |_| f64::NAN);
        }
        for k in 0..3 {
            let lay = self.layouts.edges[f][k];
            if !exceeds(lay.len, 0.0) {
                continue;
            }
            // Corner k + m of the face in the layout of edge k, then in the frame seen from the
            // face across the edge (origin at corner k + 1, x towards corner k, y away).
            let flat = |b: [f64; 3]| {
                let pts = [(0.0, 0.0), (lay.len, 0.0), (lay.rx, lay.ry)];
                let (x, y) = (0..3).fold((0.0, 0.0), |(x, y), m| {
                    let w = b[(k + m) % 3];
                    (x + w * pts[m].0, y + w * pts[m].1)
                });
                (lay.len - x, -y)
            };
            let third = Some((tri[(k + 2) % 3], lay.len - lay.rx, -lay.ry));
            for (lo, hi, wave) in segment_waves(flat(b0), flat(b1), lay.len) {
                self.emit(f, k, lo, hi, wave, third, NONE, 0.0, true);
            }
        }
    }

    /// Checks d(v) ≤ d(u) + |uv| on every edge; where a path along edges is shorter (or a
    /// vertex was never reached), runs Dijkstra over the edges from the current distances.
    /// Returns how many vertices it changed.
    fn repair(&mut self) -> usize {
        let length = |a: u32, b: u32| {
            (self.mesh.positions[a as usize] - self.mesh.positions[b as usize]).norm()
        };
        let violated = self.adjacency.edges.iter().any(|&[a, b]| {
            let (da, db) = (self.dist[a as usize], self.dist[b as usize]);
            let l = length(a, b);
            improves(da + l, db) || improves(db + l, da)
        });
        if !violated {
            return 0;
        }
        let mut heap: BinaryHeap<Reverse<(Key, u32)>> = self
            .dist
            .iter()
            .enumerate()
            .filter(|(_, d)| d.is_finite())
            .map(|(v, &d)| Reverse((Key(d), v as u32)))
            .collect();
        let mut done = vec![false; self.dist.len()];
        let mut changed = vec![false; self.dist.len()];
        while let Some(Reverse((Key(d), v))) = heap.pop() {
            if done[v as usize] || d > self.dist[v as usize] {
                continue;
            }
            done[v as usize] = true;
            for &(u, _) in self.adjacency.vertex_edges(v) {
                let du = d + length(u, v);
                if !done[u as usize] && improves(du, self.dist[u as usize]) {
                    self.dist[u as usize] = du;
                    changed[u as usize] = true;
                    heap.push(Reverse((Key(du), u)));
                }
            }
        }
        changed.iter().filter(|&&c| c).count()
    }
}

/// The shadow of a pseudo-source whose path arrives from fan angle `phi`: up to two fan-angle
/// ranges (everything when `phi` is NaN), widened by `margin` on both sides so that the error
/// in `phi` leaves no gap between the shadow and the straight paths beside it.
fn shadow(total: f64, boundary: bool, phi: f64, margin: f64) -> [Option<(f64, f64)>; 2] {
    if phi.is_nan() {
        return [Some((0.0, total)), None];
    }
    if boundary {
        let below = phi - PI + margin;
        let above = phi + PI - margin;
        return [
            (below > 0.0).then_some((0.0, below.min(total))),
            (above < total).then_some((above.max(0.0), total)),
        ];
    }
    let width = total - 2.0 * PI + 2.0 * margin;
    if width >= total {
        return [Some((0.0, total)), None];
    }
    let start = (phi + PI - margin).rem_euclid(total);
    if start + width <= total {
        [Some((start, start + width)), None]
    } else {
        [Some((start, total)), Some((0.0, start + width - total))]
    }
}

/// Where the ray from the corner at `(rx, ry)`, turned by `beta` from its spoke to the origin
/// towards its spoke to `(len, 0)` (the corner angle is `alpha`), meets the edge y = 0.
fn edge_point(lay: &EdgeLayout, beta: f64, alpha: f64) -> f64 {
    if beta <= 0.0 {
        return 0.0;
    }
    if beta >= alpha {
        return lay.len;
    }
    let (s, c) = beta.sin_cos();
    let (dx, dy) = (-lay.rx, -lay.ry);
    let (ex, ey) = (c * dx - s * dy, s * dx + c * dy);
    if ey >= 0.0 {
        return lay.len;
    }
    (lay.rx - lay.ry * ex / ey).clamp(0.0, lay.len)
}

/// Fan angle at `n`'s corner in face `f` of its spoke towards `towards`.
fn spoke_angle(mesh: &TriMesh, fans: &Fans, f: usize, n: u32, towards: u32) -> f64 {
    let tri = mesh.triangles[f];
    let k = local(&tri, n);
    let corner = fans.corners[f][k];
    if tri[(k + 1) % 3] == towards {
        corner.start
    } else {
        corner.start + corner.angle
    }
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

/// The distance from the segment `q0`–`q1` (at y ≤ 0) on the edge from (0, 0) to (`len`, 0),
/// as up to three windows: the parts closest to either end (point waves) and the part closest
/// to the inside (a line wave). Parts whose wave would run along the edge are left out.
fn segment_waves(q0: (f64, f64), q1: (f64, f64), len: f64) -> Vec<(f64, f64, Wave)> {
    let tiny = 1e-12 * len;
    let point = |(x, y): (f64, f64)| (y < -tiny).then_some(Wave::Point { x, y, sigma: 0.0 });
    let (dx, dy) = (q1.0 - q0.0, q1.1 - q0.1);
    let len2 = dx * dx + dy * dy;
    let mut out = Vec::with_capacity(3);
    let mut push = |lo: f64, hi: f64, wave: Option<Wave>| {
        let (lo, hi) = (lo.max(0.0), hi.min(len));
        if let Some(wave) = wave {
            if hi - lo > tiny {
                out.push((lo, hi, wave));
            }
        }
    };
    if len2.sqrt() <= tiny {
        push(0.0, len, point(q0));
        return out;
    }
    // The parameter of the closest point on the segment's line, u(x) = ((x, 0) − q0)·d / |d|²,
    // is linear in x: the edge splits where it is 0 and 1.
    let line = |lo: f64, hi: f64| {
        let mid = 0.5 * (lo.max(0.0) + hi.min(len));
        let norm = len2.sqrt();
        let (mut nx, mut ny) = (-dy / norm, dx / norm);
        if nx * (mid - q0.0) + ny * (0.0 - q0.1) < 0.0 {
            (nx, ny) = (-nx, -ny);
        }
        (ny > 1e-12).then_some(Wave::Line {
            nx,
            ny,
            k: -(nx * q0.0 + ny * q0.1),
        })
    };
    if dx.abs() <= tiny {
        let u = (-q0.0 * dx - q0.1 * dy) / len2;
        let wave = if u <= 0.0 {
            point(q0)
        } else if u >= 1.0 {
            point(q1)
        } else {
            line(0.0, len)
        };
        push(0.0, len, wave);
        return out;
    }
    let x_at0 = q0.0 + q0.1 * dy / dx;
    let x_at1 = x_at0 + len2 / dx;
    let (first, last) = if dx > 0.0 { (q0, q1) } else { (q1, q0) };
    let (a, b) = (x_at0.min(x_at1), x_at0.max(x_at1));
    push(f64::NEG_INFINITY, a, point(first));
    push(a, b, line(a, b));
    push(b, f64::INFINITY, point(last));
    out
}
#[cfg(test)]
mod tests {
    use super::super::FieldError;
    use super::super::{compute_distance, FieldSource};
    use crate::mesh::shapes::{Hemisphere, Sheet, Sleeve};
    use crate::mesh::TriMesh;
    use nalgebra::Vector3;

    /// (mean, max) of |computed − exact| relative to the largest exact value.
    fn errors(
        mesh: &TriMesh,
        computed: &[f64],
        exact: impl Fn(&Vector3<f64>) -> f64,
    ) -> (f64, f64) {
        let exact: Vec<f64> = mesh.positions.iter().map(exact).collect();
        let scale = exact.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        let errs: Vec<f64> = computed
            .iter()
            .zip(&exact)
            .map(|(c, e)| (c - e).abs() / scale)
            .collect();
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        (mean, errs.iter().fold(0.0, |m: f64, e| m.max(*e)))
    }

    fn fine_hemisphere() -> TriMesh {
        let mesh = Hemisphere {
            radius_mm: 100.0,
            edge_mm: 2.5,
        }
        .build()
        .expect("valid");
        assert!(mesh.triangle_count() >= 20_000, "{}", mesh.triangle_count());
        mesh
    }

    #[test]
    fn hemisphere_from_a_boundary_point_is_accurate() {
        let mesh = fine_hemisphere();
        let p = Vector3::new(100.0, 0.0, 0.0);
        let field = compute_distance(&mesh, &FieldSource::Point(p)).expect("field");
        let (mean, max) = errors(&mesh, &field.distance, |x| {
            100.0 * (x.normalize().dot(&p.normalize())).clamp(-1.0, 1.0).acos()
        });
        eprintln!(
            "boundary point, {} triangles: mean {:.4} %, max {:.4} %",
            mesh.triangle_count(),
            mean * 100.0,
            max * 100.0
        );
        assert!(mean < 0.005 && max < 0.015, "mean {mean}, max {max}");
    }

    #[test]
    fn hemisphere_from_its_boundary_is_accurate() {
        let mesh = fine_hemisphere();
        let field = compute_distance(&mesh, &FieldSource::Boundary).expect("field");
        let (mean, max) = errors(&mesh, &field.distance, |x| {
            100.0 * (x.z / 100.0).clamp(-1.0, 1.0).asin()
        });
        eprintln!(
            "whole boundary, {} triangles: mean {:.4} %, max {:.4} %",
            mesh.triangle_count(),
            mean * 100.0,
            max * 100.0
        );
        assert!(mean < 0.005 && max < 0.015, "mean {mean}, max {max}");
    }

    #[test]
    fn exact_on_a_flat_sheet() {
        let mesh = Sheet {
            width_mm: 100.0,
            height_mm: 60.0,
            edge_mm: 3.0,
        }
        .build()
        .expect("valid");
        let p = Vector3::new(37.3, 0.0, 0.0);
        let field = compute_distance(&mesh, &FieldSource::Point(p)).expect("field");
        let (_, max) = errors(&mesh, &field.distance, |x| (x - p).norm());
        assert!(max < 1e-9, "max {max}");
    }

    #[test]
    fn plane_source_is_signed() {
        let mesh = Sheet {
            width_mm: 100.0,
            height_mm: 60.0,
            edge_mm: 3.0,
        }
        .build()
        .expect("valid");
        let source = FieldSource::Plane {
            point: Vector3::new(41.0, 0.0, 0.0),
            normal: Vector3::new(2.0, 0.0, 0.0),
        };
        let field = compute_distance(&mesh, &source).expect("field");
        assert!(field.signed);
        let (_, max) = errors(&mesh, &field.distance, |x| x.x - 41.0);
        assert!(max < 1e-9, "max {max}");
    }

    #[test]
    fn exact_on_an_unrolled_cylinder() {
        let mesh = Sleeve {
            length_mm: 120.0,
            radius_start_mm: 50.0,
            radius_end_mm: 50.0,
            edge_mm: 4.0,
        }
        .build()
        .expect("valid");
        // The boundary point at angle π on the z = 0 rim; the seam (angle 0 = 2π) is cut, so
        // the surface unrolls to a rectangle and distances are straight lines in it.
        let field = compute_distance(&mesh, &FieldSource::Point(Vector3::new(-50.0, 0.0, 0.0)))
            .expect("field");
        let nu = mesh.positions.iter().take_while(|p| p.z == 0.0).count() - 1;
        // Unroll the ring polygon: column c sits (c − nu/2) chords from the source.
        let chord = 2.0 * 50.0 * (std::f64::consts::PI / nu as f64).sin();
        for (v, p) in mesh.positions.iter().enumerate() {
            let u = ((v % (nu + 1)) as f64 - 0.5 * nu as f64) * chord;
            let exact = (u * u + p.z * p.z).sqrt();
            assert!(
                (field.distance[v] - exact).abs() < 1e-7,
                "vertex {v}: {} vs {exact}",
                field.distance[v]
            );
        }
    }

    #[test]
    fn vertex_chain_on_the_boundary() {
        let mesh = Sheet {
            width_mm: 30.0,
            height_mm: 20.0,
            edge_mm: 2.0,
        }
        .build()
        .expect("valid");
        // The bottom edge y = 0: vertices 0..=15.
        let chain: Vec<u32> = (0..=15).collect();
        let field = compute_distance(&mesh, &FieldSource::Vertices(chain)).expect("field");
        let (_, max) = errors(&mesh, &field.distance, |x| x.y);
        assert!(max < 1e-9, "max {max}");
        assert!(matches!(
            compute_distance(&mesh, &FieldSource::Vertices(vec![0, 2])),
            Err(FieldError::SourceChainBroken { a: 0, b: 2, .. })
        ));
        assert!(matches!(
            compute_distance(&mesh, &FieldSource::Vertices(vec![0, 9999])),
            Err(FieldError::SourceVertexOutOfRange {
                index: 9999,
                position: 1,
                ..
            })
        ));
    }

    #[test]
    fn unreachable_parts_and_missing_sources_are_errors() {
        let sheet = Sheet {
            width_mm: 10.0,
            height_mm: 10.0,
            edge_mm: 5.0,
        }
        .build()
        .expect("valid");
        let mut two = sheet.clone();
        let offset = two.vertex_count() as u32;
        two.positions.extend(
            sheet
                .positions
                .iter()
                .map(|p| p + Vector3::new(100.0, 0.0, 0.0)),
        );
        two.triangles
            .extend(sheet.triangles.iter().map(|t| t.map(|v| v + offset)));
        assert!(matches!(
            compute_distance(&two, &FieldSource::Vertices(vec![0])),
            Err(FieldError::Unreachable { count: 9, first: 9 })
        ));
        let away = FieldSource::Plane {
            point: Vector3::new(0.0, 0.0, 5.0),
            normal: Vector3::z(),
        };
        assert!(matches!(
            compute_distance(&sheet, &away),
            Err(FieldError::SourceNotOnSurface { .. })
        ));
    }

    #[test]
    fn plane_crossing_follows_a_deformed_copy() {
        let mesh = Sheet {
            width_mm: 100.0,
            height_mm: 60.0,
            edge_mm: 3.0,
        }
        .build()
        .expect("valid");
        let source = FieldSource::Plane {
            point: Vector3::new(41.0, 0.0, 0.0),
            normal: Vector3::x(),
        };
        let resolved = compute_distance(&mesh, &source).expect("field").source;
        // Stretch x by 2: the source curve is carried along (x = 82), not re-cut at x = 41.
        let mut stretched = mesh.clone();
        for p in &mut stretched.positions {
            p.x *= 2.0;
        }
        let adjacency = crate::mesh::Adjacency::new(&stretched).expect("manifold");
        let field = super::super::distance_from(
            &stretched,
            &adjacency,
            resolved,
            false,
            &crate::progress::NoProgress,
        )
        .expect("field");
        let (_, max) = errors(&stretched, &field.distance, |x| (x.x - 82.0).abs());
        assert!(max < 1e-9, "max {max}");
    }
}
