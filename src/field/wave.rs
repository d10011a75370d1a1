//! The wavefront a window carries, in the flat frame of one edge (Surazhsky et al. 2005, §3:
//! a window's distance function is that of an unfolded source).
//!
//! Frame of an edge: the edge runs along the x-axis from x = 0 to x = its length, y > 0 is the
//! face the window enters, and the wave comes from y ≤ 0. Two kinds of wave:
//! - [`Wave::Point`]: from a point source (the true source or a pseudo-source vertex) unfolded
//!   to `(x, y)`, with the length `sigma` of the path up to it: D(X) = σ + |X − s|;
//! - [`Wave::Line`]: from the inside of a source segment, whose shortest paths leave it at right
//!   angles, so in the unfolding they are parallel: D(X) = k + n·X with n a unit vector.

/// An unfolded wavefront (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wave {
    Point { x: f64, y: f64, sigma: f64 },
    Line { nx: f64, ny: f64, k: f64 },
}

fn cross(ax: f64, ay: f64, bx: f64, by: f64) -> f64 {
    ax * by - ay * bx
}

impl Wave {
    /// The distance D at `(x, y)`.
    pub fn at(&self, x: f64, y: f64) -> f64 {
        match *self {
            Wave::Point {
                x: sx,
                y: sy,
                sigma,
            } => sigma + ((x - sx) * (x - sx) + (y - sy) * (y - sy)).sqrt(),
            Wave::Line { nx, ny, k } => k + nx * x + ny * y,
        }
    }

    /// The smallest D on the edge interval `[b0, b1]` (y = 0).
    pub fn min_on_edge(&self, b0: f64, b1: f64) -> f64 {
        match *self {
            Wave::Point { x, y, sigma } => {
                sigma + {
                    let dx = x - x.clamp(b0, b1);
                    (dx * dx + y * y).sqrt()
                }
            }
            Wave::Line { nx, k, .. } => k + (nx * b0).min(nx * b1),
        }
    }

    /// Where the ray of this wave that reaches `(px, py)` (py > 0) crosses the edge line y = 0;
    /// `None` for a wave that does not come from below the edge.
    pub fn crossing(&self, px: f64, py: f64) -> Option<f64> {
        match *self {
            Wave::Point { x, y, .. } => (y < 0.0).then(|| x + (px - x) * (-y) / (py - y)),
            Wave::Line { nx, ny, .. } => (ny > 0.0).then(|| px - py * nx / ny),
        }
    }

    /// The ray of this wave through the edge point `(a, 0)` meets the line `o + μ·t` (t a unit
    /// vector) at this μ.
    pub fn ray_hit(&self, a: f64, ox: f64, oy: f64, tx: f64, ty: f64) -> f64 {
        let (qx, qy, dx, dy) = match *self {
            Wave::Point { x, y, .. } => (x, y, a - x, -y),
            Wave::Line { nx, ny, .. } => (a, 0.0, nx, ny),
        };
        cross(qx - ox, qy - oy, dx, dy) / cross(tx, ty, dx, dy)
    }

    /// The direction (not normalised) of this wave's ray through the edge point `(x, 0)`.
    pub fn ray_direction(&self, x: f64) -> (f64, f64) {
        match *self {
            Wave::Point { x: sx, y: sy, .. } => (x - sx, -sy),
            Wave::Line { nx, ny, .. } => (nx, ny),
        }
    }

    /// How far (sine of the angle, > 0 counter-clockwise) the ray of `other` through `(x1, 0)`
    /// turns left from this wave's ray through `(x0, 0)`.
    pub fn ray_turn(&self, x0: f64, other: &Wave, x1: f64) -> f64 {
        let (ax, ay) = self.ray_direction(x0);
        let (bx, by) = other.ray_direction(x1);
        cross(ax, ay, bx, by) / ((ax * ax + ay * ay) * (bx * bx + by * by)).sqrt()
    }

    /// The direction (not normalised) from `(px, py)` back towards the source.
    pub fn towards_source(&self, px: f64, py: f64) -> (f64, f64) {
        match *self {
            Wave::Point { x, y, .. } => (x - px, y - py),
            Wave::Line { nx, ny, .. } => (-nx, -ny),
        }
    }

    /// The same wave in the frame with origin `o`, x-axis along the unit vector `t` and y-axis
    /// along its left normal `(−t_y, t_x)`.
    pub fn in_frame(&self, ox: f64, oy: f64, tx: f64, ty: f64) -> Wave {
        match *self {
            Wave::Point { x, y, sigma } => {
                let (dx, dy) = (x - ox, y - oy);
                Wave::Point {
                    x: dx * tx + dy * ty,
                    y: dy * tx - dx * ty,
                    sigma,
                }
            }
            Wave::Line { nx, ny, k } => Wave::Line {
                nx: nx * tx + ny * ty,
                ny: ny * tx - nx * ty,
                k: k + nx * ox + ny * oy,
            },
        }
    }

    /// The same wave with the edge's direction reversed (x → `len` − x).
    pub fn mirrored(&self, len: f64) -> Wave {
        match *self {
            Wave::Point { x, y, sigma } => Wave::Point {
                x: len - x,
                y,
                sigma,
            },
            Wave::Line { nx, ny, k } => Wave::Line {
                nx: -nx,
                ny,
                k: k + nx * len,
            },
        }
    }

    /// Whether, everywhere on the edge interval `[b0, b1]`, this wave is longer than the path
    /// through a vertex at `(wx, wy)` with distance `dw` (plus the straight segment in a face
    /// from it): min over X of D(X) − dw − |X − w| > margin.
    pub fn beaten_by_vertex(&self, b0: f64, b1: f64, wx: f64, wy: f64, dw: f64) -> bool {
        let gap = |x: f64| self.at(x, 0.0) - dw - ((x - wx) * (x - wx) + wy * wy).sqrt();
        let margin = 1e-12 * (dw + self.min_on_edge(b0, b1)).max(1e-9);
        if gap(b0) <= margin || gap(b1) <= margin {
            return false;
        }
        match *self {
            // D is linear and −|X − w| concave along the edge: the minimum is at an end.
            Wave::Line { .. } => true,
            // |X − s| − |X − w| has one critical point on the line, where X, s and w (mirrored
            // to s's side) are collinear.
            Wave::Point { x, y, .. } => {
                let wy = if wy > 0.0 { -wy } else { wy };
                if (wy - y).abs() <= f64::EPSILON * (wy.abs() + y.abs()) {
                    return true;
                }
                let xs = x + (wx - x) * (-y) / (wy - y);
                !(xs > b0 && xs < b1) || gap(xs) > margin
            }
        }
    }
}

/// The smallest and largest value of D_a − D_b on the edge interval `[lo, hi]`.
pub fn difference_range(a: &Wave, b: &Wave, lo: f64, hi: f64) -> (f64, f64) {
    let diff = |x: f64| a.at(x, 0.0) - b.at(x, 0.0);
    let (mut min, mut max) = (diff(lo).min(diff(hi)), diff(lo).max(diff(hi)));
    match (a, b) {
        // Linear: the ends are the extremes.
        (Wave::Line { .. }, Wave::Line { .. }) => {}
        // |X − s_a| − |X − s_b| has one critical point on the edge line, where X, s_a and s_b
        // are collinear (both sources lie below the edge).
        (Wave::Point { x: ax, y: ay, .. }, Wave::Point { x: bx, y: by, .. }) => {
            if (ay - by).abs() > f64::EPSILON * (ay.abs() + by.abs()) {
                let xs = ax + (bx - ax) * (-ay) / (by - ay);
                if xs > lo && xs < hi {
                    min = min.min(diff(xs));
                    max = max.max(diff(xs));
                }
            }
        }
        // |X − s| − n·X is convex along the edge line: its one critical point, where the
        // slope of |X − s| equals n_x, is the other extreme.
        (Wave::Point { x: sx, y: sy, .. }, Wave::Line { nx, .. })
        | (Wave::Line { nx, .. }, Wave::Point { x: sx, y: sy, .. }) => {
            let rest = 1.0 - nx * nx;
            if rest > 1e-12 {
                let xs = sx + nx * sy.abs() / rest.sqrt();
                if xs > lo && xs < hi {
                    min = min.min(diff(xs));
                    max = max.max(diff(xs));
                }
            }
        }
    }
    (min, max)
}

/// One wave for two windows `[lo_a, hi_a]` of `a` and `[lo_b, hi_b]` of `b` that overlap or
/// touch on an edge, if it costs at most `tolerance`: the wave of one of them with its length
/// raised by `shift` so that on both intervals it is at least the real distance of either
/// window (so every distance it gives beyond the edge is at least a real path's length: a
/// path to the edge point, then straight on). Its excess over the better of the two is at most
/// `tolerance` on the edge, and — because along the rays of the replaced wave the difference of
/// two waves never grows — everywhere beyond. Returns `(lo, hi, wave, excess)`.
pub fn merge(
    (lo_a, hi_a, a): (f64, f64, &Wave),
    (lo_b, hi_b, b): (f64, f64, &Wave),
    tolerance: f64,
) -> Option<(f64, f64, Wave, f64)> {
    let (lo, hi) = (lo_a.min(lo_b), hi_a.max(hi_b));
    // Keeping `keep` in place of `other` (on `[o_lo, o_hi]`): the shift that keeps it above
    // `other` and the resulting excess, if the kept wave's rays over `[lo, hi]` still reach
    // everything `other`'s rays reached — its boundary rays lean outwards of `other`'s (rays
    // leaning inwards would cross `other`'s beyond the edge and leave a strip unreached).
    let cost = |keep: &Wave, other: &Wave, o_lo: f64, o_hi: f64| {
        let hair = 1e-9;
        if keep.ray_turn(lo, other, o_lo) > hair || other.ray_turn(o_hi, keep, hi) > hair {
            return None;
        }
        let (min, max) = difference_range(other, keep, o_lo, o_hi);
        let shift = max.max(0.0);
        Some((shift, shift - min.min(0.0)))
    };
    let raised = |w: &Wave, shift: f64| match *w {
        Wave::Point { x, y, sigma } => Wave::Point {
            x,
            y,
            sigma: sigma + shift,
        },
        Wave::Line { nx, ny, k } => Wave::Line {
            nx,
            ny,
            k: k + shift,
        },
    };
    let keep_a = cost(a, b, lo_b, hi_b).map(|(s, e)| (a, s, e));
    let keep_b = cost(b, a, lo_a, hi_a).map(|(s, e)| (b, s, e));
    let (wave, shift, excess) = match (keep_a, keep_b) {
        (Some(ka), Some(kb)) => {
            if ka.2 <= kb.2 {
                ka
            } else {
                kb
            }
        }
        (Some(k), None) | (None, Some(k)) => k,
        (None, None) => return None,
    };
    (excess <= tolerance).then(|| (lo, hi, raised(wave, shift), excess))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_preserve_distances() {
        let waves = [
            Wave::Point {
                x: 1.5,
                y: -2.0,
                sigma: 0.25,
            },
            Wave::Line {
                nx: 0.6,
                ny: 0.8,
                k: 3.0,
            },
        ];
        let (ox, oy) = (0.7, 0.2);
        let angle: f64 = 0.9;
        let (tx, ty) = (angle.cos(), angle.sin());
        for w in waves {
            let moved = w.in_frame(ox, oy, tx, ty);
            let mirrored = moved.mirrored(4.0);
            for (px, py) in [(0.0, 1.0), (2.0, 3.0), (-1.0, 0.5)] {
                // The same point in the new frame.
                let (dx, dy) = (px - ox, py - oy);
                let (qx, qy) = (dx * tx + dy * ty, dy * tx - dx * ty);
                assert!((w.at(px, py) - moved.at(qx, qy)).abs() < 1e-12);
                assert!((moved.at(qx, qy) - mirrored.at(4.0 - qx, qy)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn rays_cross_where_expected() {
        let w = Wave::Point {
            x: 1.0,
            y: -1.0,
            sigma: 0.0,
        };
        // The ray to (3, 1) crosses y = 0 halfway, at x = 2.
        assert!((w.crossing(3.0, 1.0).expect("from below") - 2.0).abs() < 1e-12);
        // The ray through (2, 0) meets the vertical line x = 3 at height 1.
        assert!((w.ray_hit(2.0, 3.0, 0.0, 0.0, 1.0) - 1.0).abs() < 1e-12);
        let line = Wave::Line {
            nx: 0.0,
            ny: 1.0,
            k: 0.0,
        };
        assert_eq!(line.crossing(0.5, 2.0), Some(0.5));
    }

    #[test]
    fn merged_waves_never_undercut_either_window() {
        let a = Wave::Point {
            x: 1.0,
            y: -30.0,
            sigma: 2.0,
        };
        let b = Wave::Point {
            x: 1.3,
            y: -30.05,
            sigma: 1.99,
        };
        let (lo, hi, m, excess) = merge((0.0, 2.0, &a), (1.5, 4.0, &b), 0.1).expect("close");
        assert_eq!((lo, hi), (0.0, 4.0));
        for i in 0..=100 {
            let x = 4.0 * i as f64 / 100.0;
            let real = match (x <= 2.0, x >= 1.5) {
                (true, true) => a.at(x, 0.0).min(b.at(x, 0.0)),
                (true, false) => a.at(x, 0.0),
                _ => b.at(x, 0.0),
            };
            assert!(m.at(x, 0.0) >= real - 1e-12, "x {x}");
            assert!(m.at(x, 0.0) - real <= excess + 1e-12, "x {x}");
            // Beyond the edge, along the rays of the window reaching x, the excess does not grow.
            let windows = [(&a, 0.0, 2.0), (&b, 1.5, 4.0)];
            for (w, _, _) in windows.into_iter().filter(|&(_, l, h)| x >= l && x <= h) {
                let Wave::Point { x: sx, y: sy, .. } = *w else {
                    unreachable!()
                };
                let (dx, dy) = (x - sx, -sy);
                let n = (dx * dx + dy * dy).sqrt();
                for t in [1.0, 10.0, 100.0] {
                    let (px, py) = (x + t * dx / n, t * dy / n);
                    assert!(m.at(px, py) - w.at(px, py) <= excess + 1e-9);
                }
            }
        }
        // A point wave and a line wave (from a source segment's end and inside) merge too: the
        // point wave is kept, its fan of rays (source below the union of the two windows)
        // reaching all the parallel rays of the line wave reached.
        let line = Wave::Line {
            nx: 0.0,
            ny: 1.0,
            k: 30.0,
        };
        let point = Wave::Point {
            x: 0.5,
            y: -30.0,
            sigma: 0.0,
        };
        let (_, _, m, excess) = merge((0.0, 1.0, &line), (0.8, 2.0, &point), 0.1).expect("close");
        assert!(
            matches!(m, Wave::Point { .. }),
            "the point wave is kept: {m:?}"
        );
        // A fan cannot stand for parallel rays it does not enclose (a source off to the side).
        let aside = Wave::Point {
            x: -0.5,
            y: -30.0,
            sigma: 0.0,
        };
        assert!(merge((0.0, 1.0, &line), (0.8, 2.0, &aside), 0.1).is_none());
        for i in 0..=20 {
            let x = 2.0 * i as f64 / 20.0;
            let real = match (x <= 1.0, x >= 0.8) {
                (true, true) => line.at(x, 0.0).min(point.at(x, 0.0)),
                (true, false) => line.at(x, 0.0),
                _ => point.at(x, 0.0),
            };
            assert!(m.at(x, 0.0) >= real - 1e-12 && m.at(x, 0.0) - real <= excess + 1e-12);
        }
        // Far apart sources are not merged at a small tolerance.
        let c = Wave::Point {
            x: 10.0,
            y: -5.0,
            sigma: 0.0,
        };
        assert!(merge((0.0, 2.0, &a), (1.5, 4.0, &c), 0.01).is_none());
    }

    #[test]
    fn vertex_domination_checks_the_interior_minimum() {
        // Source at (0, −1), vertex at (2, −1) with distance 0: paths through the vertex win on
        // the far part of the edge, not near x = 0, so the window is not beaten as a whole.
        let w = Wave::Point {
            x: 0.0,
            y: -1.0,
            sigma: 0.0,
        };
        assert!(!w.beaten_by_vertex(0.0, 4.0, 2.0, -1.0, 0.0));
        // A vertex far behind with a large distance beats nothing.
        assert!(!w.beaten_by_vertex(0.0, 4.0, 2.0, -1.0, 10.0));
        // A window from a source with a long history is beaten by a vertex with distance 0.
        let late = Wave::Point {
            x: 0.0,
            y: -1.0,
            sigma: 5.0,
        };
        assert!(late.beaten_by_vertex(0.0, 4.0, 2.0, -1.0, 0.0));
    }
}
