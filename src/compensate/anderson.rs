//! Anderson acceleration of a fixed-point iteration x ← G(x) (Walker & Ni 2011, type II), as
//! Peng et al. 2018 ("Anderson acceleration for geometry optimization and physics
//! simulation") apply it to local/global solvers.
//!
//! From the last `m` iterates it extrapolates x_{k+1} = G(x_k) − Σ γ_j ΔG_j with γ minimising
//! |f_k − Σ γ_j Δf_j| (f = G(x) − x, Δ between successive iterates). The caller checks each
//! proposal (the compensation compares energies) and calls [`Anderson::reset`] when it rejects
//! one. All sums run in index order, so the proposal is deterministic.

use nalgebra::{DMatrix, DVector};

/// The history and the small least-squares system of Anderson acceleration.
pub struct Anderson {
    window: usize,
    /// Δf and ΔG columns, a ring of `window` slots.
    df: Vec<Vec<f64>>,
    dg: Vec<Vec<f64>>,
    /// Δfᵢ·Δfⱼ for the slots in use.
    gram: DMatrix<f64>,
    /// Slots in use, and the slot the next column goes to.
    len: usize,
    next: usize,
    prev_f: Vec<f64>,
    prev_g: Vec<f64>,
    has_prev: bool,
    f: Vec<f64>,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    // Four partial sums: vectorisable, and still a fixed order.
    let mut s = [0.0f64; 4];
    let (ca, ra) = a.split_at(a.len() - a.len() % 4);
    let (cb, rb) = b.split_at(ca.len());
    for (x, y) in ca.chunks_exact(4).zip(cb.chunks_exact(4)) {
        for k in 0..4 {
            s[k] += x[k] * y[k];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}

impl Anderson {
    /// Acceleration over vectors of length `dim` with a history of `window` (≥ 1) steps.
    pub fn new(dim: usize, window: usize) -> Anderson {
        let window = window.max(1);
        Anderson {
            window,
            df: vec![vec![0.0; dim]; window],
            dg: vec![vec![0.0; dim]; window],
            gram: DMatrix::zeros(window, window),
            len: 0,
            next: 0,
            prev_f: vec![0.0; dim],
            prev_g: vec![0.0; dim],
            has_prev: false,
            f: vec![0.0; dim],
        }
    }

    /// Forgets the history (after a rejected proposal).
    pub fn reset(&mut self) {
        self.len = 0;
        self.next = 0;
        self.has_prev = false;
    }

    /// Given the iterate `x` and its image `g = G(x)`, writes the next iterate to `out`.
    pub fn propose(&mut self, x: &[f64], g: &[f64], out: &mut [f64]) {
        for ((f, gi), xi) in self.f.iter_mut().zip(g).zip(x) {
            *f = gi - xi;
        }
        if self.has_prev {
            let slot = self.next;
            for (((df, dg), (f, pf)), (gi, pg)) in self.df[slot]
                .iter_mut()
                .zip(self.dg[slot].iter_mut())
                .zip(self.f.iter().zip(&self.prev_f))
                .zip(g.iter().zip(&self.prev_g))
            {
                *df = f - pf;
                *dg = gi - pg;
            }
            self.next = (slot + 1) % self.window;
            self.len = (self.len + 1).min(self.window);
            for other in 0..self.len {
                let d = dot(&self.df[slot], &self.df[other]);
                self.gram[(slot, other)] = d;
                self.gram[(other, slot)] = d;
            }
        }
        self.prev_f.copy_from_slice(&self.f);
        self.prev_g.copy_from_slice(g);
        self.has_prev = true;
        out.copy_from_slice(g);
        if self.len == 0 {
            return;
        }
        let gram = self.gram.view((0, 0), (self.len, self.len)).into_owned();
        let rhs =
            DVector::from_iterator(self.len, (0..self.len).map(|j| dot(&self.df[j], &self.f)));
        // Singular values below 1e-10 of the largest carry only rounding: drop them.
        let svd = gram.svd(true, true);
        let cut = 1e-10 * svd.singular_values.max();
        let Ok(gamma) = svd.solve(&rhs, cut) else {
            return;
        };
        if gamma.iter().any(|v| !v.is_finite()) {
            return;
        }
        for (j, &gj) in gamma.iter().enumerate() {
            for (o, d) in out.iter_mut().zip(&self.dg[j]) {
                *o -= gj * d;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear contraction G(x) = A x + b with slow modes: plain iteration crawls, Anderson
    /// reaches the fixed point in about as many steps as there are distinct modes.
    #[test]
    fn accelerates_a_slow_linear_contraction() {
        let rates = [0.99, 0.95, 0.9, 0.5, 0.2];
        let fixed = [1.0, -2.0, 3.0, 0.5, 4.0];
        let g = |x: &[f64]| -> Vec<f64> {
            x.iter()
                .zip(rates.iter().zip(&fixed))
                .map(|(xi, (r, p))| p + r * (xi - p))
                .collect()
        };
        let error = |x: &[f64]| {
            x.iter()
                .zip(&fixed)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        let mut plain = vec![0.0; 5];
        for _ in 0..10 {
            plain = g(&plain);
        }
        let mut aa = Anderson::new(5, 5);
        let mut x = vec![0.0; 5];
        let mut next = vec![0.0; 5];
        for _ in 0..10 {
            let gx = g(&x);
            aa.propose(&x, &gx, &mut next);
            x.copy_from_slice(&next);
        }
        assert!(error(&plain) > 1.0, "plain iteration {}", error(&plain));
        assert!(error(&x) < 1e-8, "Anderson {}", error(&x));
    }

    #[test]
    fn without_history_it_proposes_the_plain_step() {
        let mut aa = Anderson::new(3, 2);
        let mut out = vec![0.0; 3];
        aa.propose(&[1.0, 2.0, 3.0], &[1.5, 2.5, 3.5], &mut out);
        assert_eq!(out, vec![1.5, 2.5, 3.5]);
        aa.reset();
        aa.propose(&[0.0; 3], &[1.0; 3], &mut out);
        assert_eq!(out, vec![1.0; 3]);
        assert_eq!(dot(&[1.0, 2.0, 3.0, 4.0, 5.0], &[1.0; 5]), 15.0);
    }
}
