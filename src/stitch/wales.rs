//! Wale curves (paper §4.1): the isocurves of the field F at k·s_w, chained across the mesh,
//! oriented along n × ∇F and resampled into an even number of segments of length ≈ s_h.
//!
//! Level convention: a vertex is on level `floor(F / s_w)`; the isocurve of level k separates
//! vertices of level < k from vertices of level ≥ k. Using the integer level for both the curves
//! and the band components (below) keeps the two consistent even when F hits k·s_w exactly.

use nalgebra::Vector3;

use super::grid::FxHashMap;
use super::StitchError;
use crate::mesh::TriMesh;

const NONE: u32 = u32::MAX;

/// One wale curve: an open isocurve piece F = level·s_w, sampled.
#[derive(Debug, Clone, PartialEq)]
pub struct WaleCurve {
    /// k: the curve is the isocurve F = k·s_w.
    pub level: i64,
    /// 2n + 1 samples (an even number 2n of segments), oriented along n × ∇F.
    pub points: Vec<Vector3<f64>>,
    /// Unit tangent at each sample (central difference of the samples).
    pub tangents: Vec<Vector3<f64>>,
    /// Length of the isocurve polyline in mm.
    pub length_mm: f64,
    /// Connected component (a representative triangle) of the band between level−1 and level
    /// that this curve bounds from above. Curves bounding one component are meshed together.
    pub band_below: u32,
    /// Component of the band between level and level+1 that this curve bounds from below.
    pub band_above: u32,
    /// First mesh triangle the isocurve runs through (for error messages and ordering).
    pub first_triangle: u32,
}

impl WaleCurve {
    /// Number of segments (always even, ≥ 2).
    pub fn segments(&self) -> usize {
        self.points.len() - 1
    }
}

/// Curves shorter than this many s_h carry no stitch; closed loops this short are skipped
/// instead of being reported as an error (they come from numerical noise at a maximum).
const MIN_CURVE_STITCHES: f64 = 0.5;
const MIN_LOOP_STITCHES: f64 = 2.0;

/// Per-triangle neighbours: `nbr[3t + e]` is the triangle across edge e = (v_e, v_{e+1}).
fn triangle_neighbours(mesh: &TriMesh) -> Vec<u32> {
    let mut nbr = vec![NONE; mesh.triangles.len() * 3];
    let mut open: FxHashMap<(u32, u32), u32> = FxHashMap::default();
    open.reserve(mesh.triangles.len() * 2);
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for e in 0..3 {
            let (u, v) = (tri[e], tri[(e + 1) % 3]);
            let key = (u.min(v), u.max(v));
            let slot = (3 * t + e) as u32;
            match open.remove(&key) {
                Some(other) => {
                    nbr[slot as usize] = other / 3;
                    nbr[other as usize] = t as u32;
                }
                None => {
                    open.insert(key, slot);
                }
            }
        }
    }
    nbr
}

/// Validated inputs shared by the extraction steps.
struct Field<'a> {
    mesh: &'a TriMesh,
    f: &'a [f64],
    level: Vec<i64>,
    s_w: f64,
}

impl Field<'_> {
    fn above(&self, v: u32, k: i64) -> bool {
        self.level[v as usize] >= k
    }

    /// Where the isocurve of level k crosses edge (u, v); computed from the ordered pair so both
    /// triangles sharing the edge get the same bits.
    fn crossing(&self, u: u32, v: u32, k: i64) -> Vector3<f64> {
        let (lo, hi) = (u.min(v) as usize, u.max(v) as usize);
        let c = k as f64 * self.s_w;
        let (flo, fhi) = (self.f[lo], self.f[hi]);
        let t = if fhi == flo {
            0.5
        } else {
            ((c - flo) / (fhi - flo)).clamp(0.0, 1.0)
        };
        let (plo, phi) = (self.mesh.positions[lo], self.mesh.positions[hi]);
        plo + (phi - plo) * t
    }

    /// The two edges of triangle t crossed by level k.
    fn crossed_edges(&self, t: usize, k: i64) -> [usize; 2] {
        let tri = self.mesh.triangles[t];
        let mut out = [0usize; 2];
        let mut n = 0;
        for e in 0..3 {
            if self.above(tri[e], k) != self.above(tri[(e + 1) % 3], k) && n < 2 {
                out[n] = e;
                n += 1;
            }
        }
        out
    }

    /// n × ∇F in triangle t (up to a positive factor): the wale direction.
    fn wale_direction(&self, t: usize) -> Vector3<f64> {
        let [a, b, c] = self.mesh.triangles[t].map(|v| v as usize);
        let (pa, pb, pc) = (
            self.mesh.positions[a],
            self.mesh.positions[b],
            self.mesh.positions[c],
        );
        let n = (pb - pa).cross(&(pc - pa));
        // 2A·∇F = Σ f_i (n̂ × e_i) with e_i the edge opposite vertex i; the positive factor
        // |n| is irrelevant for orientation.
        let grad = n.cross(&(pc - pb)) * self.f[a]
            + n.cross(&(pa - pc)) * self.f[b]
            + n.cross(&(pb - pa)) * self.f[c];
        n.cross(&grad)
    }
}

fn validate(mesh: &TriMesh, distance: &[f64], s_w: f64, s_h: f64) -> Result<(), StitchError> {
    for (name, value) in [("stitch_width_mm", s_w), ("stitch_height_mm", s_h)] {
        if !(value.is_finite() && value > 0.0) {
            return Err(StitchError::InvalidParameter {
                name: name.to_string(),
                value,
            });
        }
    }
    if distance.len() != mesh.positions.len() {
        return Err(StitchError::DistanceLength {
            values: distance.len(),
            vertices: mesh.positions.len(),
        });
    }
    if let Some(v) = distance.iter().position(|d| !d.is_finite()) {
        return Err(StitchError::NonFiniteDistance { vertex: v });
    }
    let n = mesh.positions.len() as u32;
    for (t, tri) in mesh.triangles.iter().enumerate() {
        if let Some(&v) = tri.iter().find(|&&v| v >= n) {
            return Err(StitchError::BadTriangle {
                triangle: t,
                vertex: v,
            });
        }
    }
    Ok(())
}

/// Level of each vertex: floor(F / s_w), except that when the lowest value of F is itself a
/// multiple of s_w (the source, F = 0, or a boundary of a signed field) its vertices are put
/// one level lower. The isocurve of that level then runs along them, so the source curve is a
/// wale curve too and the band between the source and the first isocurve gets stitches (the
/// highest value is already covered: a vertex at F = k·s_w is on level k).
///
/// F / s_w within [`ON_LEVEL`] of an integer counts as that integer: an exact field computed
/// through unfoldings puts a vertex that lies on a level (a boundary at F = 60 mm with
/// s_w = 3 mm) a rounding hair to either side of it, and floor() must not split such vertices
/// between two levels.
fn vertex_levels(distance: &[f64], s_w: f64) -> Vec<i64> {
    let quotient = |f: f64| {
        let q = f / s_w;
        let r = q.round();
        if (q - r).abs() <= ON_LEVEL * r.abs().max(1.0) {
            r
        } else {
            q
        }
    };
    let qmin = distance
        .iter()
        .map(|&f| quotient(f))
        .fold(f64::INFINITY, f64::min);
    let source_on_level = qmin.is_finite() && qmin.floor() == qmin;
    distance
        .iter()
        .map(|&f| {
            let q = quotient(f);
            let k = q.floor() as i64;
            if source_on_level && q == qmin {
                k - 1
            } else {
                k
            }
        })
        .collect()
}

/// Relative distance of F / s_w from an integer below which a vertex counts as on that level
/// (rounding of the field, many orders of magnitude below any stitch).
pub const ON_LEVEL: f64 = 1e-9;

/// Extracts, orients and samples the wale curves of `distance` (one value per mesh vertex, in
/// mm, possibly signed) at every multiple of `s_w`, sampled at ≈ `s_h`. Curves come sorted by
/// level, then by their first triangle.
pub fn wale_curves(
    mesh: &TriMesh,
    distance: &[f64],
    s_w: f64,
    s_h: f64,
) -> Result<Vec<WaleCurve>, StitchError> {
    validate(mesh, distance, s_w, s_h)?;
    let level = vertex_levels(distance, s_w);
    let (Some(&kmin), Some(&kmax)) = (level.iter().min(), level.iter().max()) else {
        return Err(StitchError::NoWaleCurves { span_mm: 0.0, s_w });
    };
    if kmax == kmin {
        let lo = distance.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = distance.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        return Err(StitchError::NoWaleCurves {
            span_mm: hi - lo,
            s_w,
        });
    }
    let levels = (kmax - kmin) as usize;
    if levels > 1_000_000 {
        return Err(StitchError::InvalidParameter {
            name: "stitch_width_mm".into(),
            value: s_w,
        });
    }
    let field = Field {
        mesh,
        f: distance,
        level,
        s_w,
    };
    let nbr = triangle_neighbours(mesh);

    // Triangle level ranges [lo, hi] and buckets of triangles crossed by each level k ∈ (lo, hi].
    let ranges: Vec<(i64, i64)> = mesh
        .triangles
        .iter()
        .map(|tri| {
            let ls = tri.map(|v| field.level[v as usize]);
            (
                *ls.iter().min().unwrap_or(&0),
                *ls.iter().max().unwrap_or(&0),
            )
        })
        .collect();
    let mut crossed: Vec<Vec<u32>> = vec![Vec::new(); levels + 1];
    for (t, &(lo, hi)) in ranges.iter().enumerate() {
        for k in lo + 1..=hi {
            crossed[(k - kmin) as usize].push(t as u32);
        }
    }

    let mut raw: Vec<RawCurve> = Vec::new();
    let mut visited = vec![i64::MIN; mesh.triangles.len()];
    for k in kmin + 1..=kmax {
        let tris = &crossed[(k - kmin) as usize];
        // Open curves start in a triangle whose crossed edge lies on the boundary.
        for &t in tris {
            if visited[t as usize] == k {
                continue;
            }
            let edges = field.crossed_edges(t as usize, k);
            let Some(&entry) = edges.iter().find(|&&e| nbr[3 * t as usize + e] == NONE) else {
                continue;
            };
            raw.push(trace(&field, &nbr, &mut visited, t, entry, k));
        }
        // Whatever is left is on closed loops.
        for &t in tris {
            if visited[t as usize] == k {
                continue;
            }
            let entry = field.crossed_edges(t as usize, k)[0];
            let lp = trace(&field, &nbr, &mut visited, t, entry, k);
            let length = polyline_length(&lp.points);
            if length >= MIN_LOOP_STITCHES * s_h && !encloses_pit(&field, &nbr, t as usize, k) {
                return Err(StitchError::ClosedWaleCurve {
                    level: k,
                    value_mm: k as f64 * s_w,
                    length_mm: length,
                    triangle: t as usize,
                });
            }
        }
    }

    let bands = BandComponents::new(&field, &nbr, &ranges, kmin, kmax);
    let mut curves: Vec<WaleCurve> = raw
        .into_iter()
        .filter_map(|rc| {
            let length = polyline_length(&rc.points);
            if length < MIN_CURVE_STITCHES * s_h {
                return None;
            }
            let points = resample_even(&rc.points, length, s_h);
            let tangents = tangents(&points);
            Some(WaleCurve {
                level: rc.level,
                band_below: bands.component(rc.level - 1, rc.first_triangle),
                band_above: bands.component(rc.level, rc.first_triangle),
                points,
                tangents,
                length_mm: length,
                first_triangle: rc.first_triangle,
            })
        })
        .collect();
    curves.sort_by_key(|c| (c.level, c.first_triangle));
    Ok(curves)
}

struct RawCurve {
    level: i64,
    first_triangle: u32,
    points: Vec<Vector3<f64>>,
}

/// Walks level k from triangle `start` entering through edge `entry` until the boundary (or
/// back to the start, for a closed loop), marking triangles visited. Orients the result along
/// n × ∇F.
fn trace(
    field: &Field,
    nbr: &[u32],
    visited: &mut [i64],
    start: u32,
    entry: usize,
    k: i64,
) -> RawCurve {
    let tris = &field.mesh.triangles;
    let mut points = Vec::new();
    let mut score = 0.0;
    let mut t = start as usize;
    let mut e_in = entry;
    let first = tris[t];
    points.push(field.crossing(first[e_in], first[(e_in + 1) % 3], k));
    loop {
        visited[t] = k;
        let tri = tris[t];
        let edges = field.crossed_edges(t, k);
        let e_out = if edges[0] == e_in { edges[1] } else { edges[0] };
        let (u, v) = (tri[e_out], tri[(e_out + 1) % 3]);
        let p = field.crossing(u, v, k);
        if let Some(last) = points.last() {
            score += (p - last).dot(&field.wale_direction(t));
        }
        points.push(p);
        let next = nbr[3 * t + e_out];
        if next == NONE || visited[next as usize] == k {
            break;
        }
        // Find the edge of `next` shared with t: the same unordered vertex pair.
        let ntri = tris[next as usize];
        let Some(ne) = (0..3).find(|&e| {
            let (a, b) = (ntri[e], ntri[(e + 1) % 3]);
            (a == u && b == v) || (a == v && b == u)
        }) else {
            break; // invariant: neighbours share the edge; stop rather than loop forever
        };
        t = next as usize;
        e_in = ne;
    }
    if score < 0.0 {
        points.reverse();
    }
    RawCurve {
        level: k,
        first_triangle: start,
        points,
    }
}

/// Whether the closed isocurve of level k through triangle t encloses a pit of |F|: its side
/// towards F = 0 (below for k > 0, above for k < 0) is cut off from the boundary. A geodesic
/// distance has no interior minima, but its piecewise-linear interpolation can (a steep vertex
/// reached through the middle of an opposite edge, e.g. at a sharp peak); the loop around such
/// a pit is an artefact of sampling, not a closed wale, and carries no stitches: the strips
/// over it are built from the curves around it. Loops around maxima of |F| still need a cut.
fn encloses_pit(field: &Field, nbr: &[u32], t: usize, k: i64) -> bool {
    if k == 0 {
        return false;
    }
    let toward_zero = |v: u32| (field.level[v as usize] < k) == (k > 0);
    let tris = &field.mesh.triangles;
    // Vertex adjacency and boundary flags, built only for this (rare) check.
    let n = field.mesh.positions.len();
    let mut boundary = vec![false; n];
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (ti, tri) in tris.iter().enumerate() {
        for e in 0..3 {
            let (u, v) = (tri[e], tri[(e + 1) % 3]);
            neighbours[u as usize].push(v);
            if nbr[3 * ti + e] == NONE {
                boundary[u as usize] = true;
                boundary[v as usize] = true;
            }
        }
    }
    let Some(&start) = tris[t].iter().find(|&&v| toward_zero(v)) else {
        return false;
    };
    let mut seen = vec![false; n];
    let mut stack = vec![start];
    seen[start as usize] = true;
    while let Some(v) = stack.pop() {
        if boundary[v as usize] {
            return false;
        }
        for &u in &neighbours[v as usize] {
            if !seen[u as usize] && toward_zero(u) {
                seen[u as usize] = true;
                stack.push(u);
            }
        }
    }
    true
}

fn polyline_length(points: &[Vector3<f64>]) -> f64 {
    points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Resamples a polyline of total length `length` into 2n equal-length segments with
/// 2n = 2·max(1, round(L / 2s_h)): an even count with segment length ≈ s_h (this is the
/// "extend when odd" rule of §4.1 done by spreading the correction over the curve, which keeps
/// every sample on the surface).
pub fn resample_even(points: &[Vector3<f64>], length: f64, s_h: f64) -> Vec<Vector3<f64>> {
    let n = 2 * ((length / (2.0 * s_h)).round() as usize).max(1);
    let step = length / n as f64;
    let mut out = Vec::with_capacity(n + 1);
    out.push(points[0]);
    let mut seg = 0usize;
    let mut seg_start = 0.0;
    for i in 1..n {
        let target = step * i as f64;
        while seg + 1 < points.len() - 1 {
            let l = (points[seg + 1] - points[seg]).norm();
            if seg_start + l >= target {
                break;
            }
            seg_start += l;
            seg += 1;
        }
        let (a, b) = (points[seg], points[seg + 1]);
        let l = (b - a).norm();
        let t = if l > 0.0 {
            ((target - seg_start) / l).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(a + (b - a) * t);
    }
    out.push(points[points.len() - 1]);
    out
}

fn tangents(points: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let n = points.len();
    (0..n)
        .map(|i| {
            let a = points[i.saturating_sub(1)];
            let b = points[(i + 1).min(n - 1)];
            let d = b - a;
            let len = d.norm();
            if len > 0.0 {
                d / len
            } else {
                Vector3::zeros()
            }
        })
        .collect()
}

/// Connected components of each band {k·s_w ≤ F ≤ (k+1)·s_w}: triangle t is in band k when its
/// level range contains k; two triangles connect in band k through a shared edge whose level
/// range contains k. (A triangle's part of a band is convex, so this is exact for the
/// piecewise-linear field.)
struct BandComponents {
    kmin: i64,
    /// For band k, the triangles in it and their component representative (smallest index).
    per_band: Vec<FxHashMap<u32, u32>>,
}

impl BandComponents {
    fn new(field: &Field, nbr: &[u32], ranges: &[(i64, i64)], kmin: i64, kmax: i64) -> Self {
        let bands = (kmax - kmin + 1) as usize;
        let mut members: Vec<Vec<u32>> = vec![Vec::new(); bands];
        for (t, &(lo, hi)) in ranges.iter().enumerate() {
            for k in lo..=hi {
                members[(k - kmin) as usize].push(t as u32);
            }
        }
        let tris = &field.mesh.triangles;
        let mut parent = vec![0u32; tris.len()];
        let mut stamp = vec![i64::MIN; tris.len()];
        let mut per_band = Vec::with_capacity(bands);
        for (b, list) in members.iter().enumerate() {
            let k = kmin + b as i64;
            for &t in list {
                parent[t as usize] = t;
                stamp[t as usize] = k;
            }
            for &t in list {
                let tri = tris[t as usize];
                for e in 0..3 {
                    let o = nbr[3 * t as usize + e];
                    if o == NONE || o < t || stamp[o as usize] != k {
                        continue;
                    }
                    let (lu, lv) = (
                        field.level[tri[e] as usize],
                        field.level[tri[(e + 1) % 3] as usize],
                    );
                    if lu.min(lv) <= k && k <= lu.max(lv) {
                        union(&mut parent, t, o);
                    }
                }
            }
            let map: FxHashMap<u32, u32> =
                list.iter().map(|&t| (t, find(&mut parent, t))).collect();
            per_band.push(map);
        }
        BandComponents { kmin, per_band }
    }

    fn component(&self, k: i64, t: u32) -> u32 {
        let idx = k - self.kmin;
        if idx < 0 {
            return NONE;
        }
        self.per_band
            .get(idx as usize)
            .and_then(|m| m.get(&t).copied())
            .unwrap_or(NONE)
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

/// Union by smallest index, so representatives do not depend on traversal details.
fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        let (lo, hi) = (ra.min(rb), ra.max(rb));
        parent[hi as usize] = lo;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stitch::testmesh;

    #[test]
    fn flat_sheet_curves_are_straight_even_and_oriented() {
        let mesh = testmesh::sheet(60.0, 40.0, 30, 20);
        let f: Vec<f64> = mesh.positions.iter().map(|p| p.x).collect();
        let curves = wale_curves(&mesh, &f, 3.0, 2.0).unwrap();
        // Levels 0..=20 (x = 0, 3, …, 60): the source edge x = 0 and the far edge x = 60 are
        // wale curves too.
        assert_eq!(curves.len(), 21);
        for (i, c) in curves.iter().enumerate() {
            assert_eq!(c.level, i as i64);
            assert_eq!(c.segments() % 2, 0);
            assert_eq!(c.segments(), 20);
            assert!((c.length_mm - 40.0).abs() < 1e-9);
            for p in &c.points {
                assert!((p.x - 3.0 * c.level as f64).abs() < 1e-9);
            }
            // n = +z, ∇F = +x, n × ∇F = +y.
            assert!(c.points.last().unwrap().y > c.points[0].y);
        }
        // All bands of a sheet are connected.
        for w in curves.windows(2) {
            assert_eq!(w[0].band_above, w[1].band_below);
        }
    }

    #[test]
    fn rejects_mismatched_and_non_finite_fields() {
        let mesh = testmesh::sheet(10.0, 10.0, 2, 2);
        assert!(matches!(
            wale_curves(&mesh, &[0.0; 3], 1.0, 1.0),
            Err(StitchError::DistanceLength { .. })
        ));
        let mut f: Vec<f64> = mesh.positions.iter().map(|p| p.x).collect();
        f[4] = f64::NAN;
        assert!(matches!(
            wale_curves(&mesh, &f, 1.0, 1.0),
            Err(StitchError::NonFiniteDistance { vertex: 4 })
        ));
        let f: Vec<f64> = mesh.positions.iter().map(|p| p.x).collect();
        assert!(matches!(
            wale_curves(&mesh, &f, 0.0, 1.0),
            Err(StitchError::InvalidParameter { .. })
        ));
    }

    #[test]
    fn closed_isocurves_are_reported() {
        // Distance from the sheet's centre: circles.
        let mesh = testmesh::sheet(40.0, 40.0, 20, 20);
        let f: Vec<f64> = mesh
            .positions
            .iter()
            .map(|p| 20.0 - ((p.x - 20.0).powi(2) + (p.y - 20.0).powi(2)).sqrt())
            .collect();
        let err = wale_curves(&mesh, &f, 3.0, 2.0).unwrap_err();
        assert!(
            matches!(err, StitchError::ClosedWaleCurve { .. }),
            "{err:?}"
        );
    }

    #[test]
    fn loops_around_pits_of_the_field_are_not_wales() {
        // F = x with a dip at one interior vertex below the next level: a closed loop around it.
        let mesh = testmesh::sheet(40.0, 40.0, 10, 10);
        let mut f: Vec<f64> = mesh.positions.iter().map(|p| p.x).collect();
        let centre = 5 * 11 + 5; // (20, 20)
        assert_eq!(mesh.positions[centre].x, 20.0);
        f[centre] = 11.0; // neighbours at x = 16..24, levels of s_w = 2: 8..12; 11 → level 5
        let curves = wale_curves(&mesh, &f, 2.0, 0.5).unwrap();
        assert!(curves.iter().all(|c| c.points.len() > 2));
        // A bump above its neighbours is a real closed wale and still an error.
        f[centre] = 29.0;
        assert!(matches!(
            wale_curves(&mesh, &f, 2.0, 0.5),
            Err(StitchError::ClosedWaleCurve { .. })
        ));
    }

    #[test]
    fn resampling_gives_even_equal_segments() {
        let pts = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(3.0, 0.0, 0.0),
            Vector3::new(3.0, 4.4, 0.0),
        ];
        let out = resample_even(&pts, 7.4, 1.0);
        assert_eq!(out.len() - 1, 8);
        for w in out.windows(2) {
            let l = (w[1] - w[0]).norm();
            assert!(l <= 7.4 / 8.0 + 1e-9);
        }
        assert_eq!(out[8], pts[2]);
    }
}
