//! The greedy loop of the inverse design (paper §3.1), independent of how a distribution is
//! evaluated: the caller passes the simulation as a function from levels to metrics.
//!
//! 1. Evaluate all-firm and all-soft (the references of Fig. 13 (a) and (b)).
//! 2. Start from all firm (level 0): iteration 0, whose evaluation is all-firm's.
//! 3. Repeat: the free triangles whose stress is above 90 % of the current largest stress of
//!    the free triangles become soft (level 2); five iterations of Laplacian smoothing of the
//!    levels as real numbers; rounding to {0, 1, 2}; evaluate.
//! 4. Stop when d_max > d̄ and keep the last distribution that met it.
//!
//! Guards (docs/elastic.md): at most `max_iterations` evaluations after the references; a
//! distribution equal to the previous one stops the loop (nothing would change any more); so
//! does a distribution where every free triangle is soft; when all-firm already slides more
//! than d̄ no distribution meets the limit and all-firm is kept (the stiffest: it slides least in
//! the usual case), which the report says.

use serde::Serialize;

/// The share of the current largest stress above which a triangle becomes soft.
pub const SOFTEN_ABOVE: f64 = 0.9;
/// Laplacian smoothing iterations per greedy step.
pub const SMOOTHING_ITERATIONS: usize = 5;
/// Weight of the neighbours' mean in one smoothing iteration: x ← (1 − λ)·x + λ·mean(neighbours).
pub const SMOOTHING_WEIGHT: f64 = 0.5;

/// Firm and soft levels.
pub const FIRM: u8 = 0;
pub const SOFT: u8 = 2;

/// What one evaluation of a distribution measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation<R> {
    pub sigma_max_kpa: f64,
    pub sigma_p99_kpa: f64,
    pub d_max_mm: f64,
    /// Per triangle: its largest stress over the motion (kPa).
    pub triangle_sigma_kpa: Vec<f64>,
    /// Seconds the evaluation took (from the injected clock).
    pub seconds: f64,
    /// Whatever else the evaluation produced (the simulation result).
    pub detail: R,
}

/// Why the loop stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stop {
    /// The last evaluation slid more than d̄: the one before it is kept (the paper's rule).
    SlidingLimit,
    /// All-firm already slides more than d̄: no distribution meets the limit; all-firm is kept.
    AllFirmExceedsLimit,
    /// Rounding gave the same distribution as before: nothing would change any more.
    NoChange,
    /// Every free triangle is soft: the design cannot soften further.
    AllSoft,
    /// `max_iterations` evaluations were made.
    IterationCap,
    /// Every triangle is fixed by `[material]` regions: nothing to choose.
    NothingToChoose,
}

/// One step of the loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Step<R> {
    pub levels: Vec<u8>,
    pub evaluation: Evaluation<R>,
}

/// Everything the loop did.
#[derive(Debug, Clone, PartialEq)]
pub struct GreedyRun<R> {
    pub all_firm: Evaluation<R>,
    pub all_soft: Evaluation<R>,
    /// Iteration 0 is the all-firm start (its evaluation is `all_firm`'s, not repeated).
    pub iterations: Vec<Step<R>>,
    /// Index into `iterations` of the distribution kept.
    pub chosen: usize,
    pub stop: Stop,
}

impl<R> GreedyRun<R> {
    /// Whether the kept distribution meets the sliding limit.
    pub fn met_limit(&self, max_sliding_mm: f64) -> bool {
        self.iterations[self.chosen].evaluation.d_max_mm <= max_sliding_mm
    }
}

/// The greedy problem: the triangle adjacency, the fixed triangles, the limit.
#[derive(Debug, Clone)]
pub struct Greedy<'a> {
    /// Per triangle, the triangles sharing an edge with it (across seams too: the garment as
    /// worn).
    pub neighbours: &'a [Vec<u32>],
    /// Per triangle: the level fixed by a `[material]` region, or `None` (chosen here).
    pub fixed: &'a [Option<u8>],
    pub max_sliding_mm: f64,
    pub max_iterations: u32,
}

impl Greedy<'_> {
    /// Every free triangle at `level`, fixed ones at theirs.
    pub fn uniform(&self, level: u8) -> Vec<u8> {
        self.fixed.iter().map(|f| f.unwrap_or(level)).collect()
    }

    /// Runs the loop. `evaluate(levels, label)` simulates one distribution (`label` says which,
    /// for progress); `Err` stops the loop with that error.
    pub fn run<R, E>(
        &self,
        mut evaluate: impl FnMut(&[u8], Label) -> Result<Evaluation<R>, E>,
    ) -> Result<GreedyRun<R>, E>
    where
        R: Clone,
    {
        let firm = self.uniform(FIRM);
        let all_firm = evaluate(&firm, Label::AllFirm)?;
        let all_soft = evaluate(&self.uniform(SOFT), Label::AllSoft)?;
        let mut iterations = vec![Step {
            levels: firm,
            evaluation: all_firm.clone(),
        }];
        let mut chosen = 0;
        let stop = 'greedy: {
            if all_firm.d_max_mm > self.max_sliding_mm {
                break 'greedy Stop::AllFirmExceedsLimit;
            }
            if self.fixed.iter().all(Option::is_some) {
                break 'greedy Stop::NothingToChoose;
            }
            for i in 1..=self.max_iterations {
                let current = &iterations[chosen];
                let next = self.soften(&current.levels, &current.evaluation.triangle_sigma_kpa);
                if next == current.levels {
                    break 'greedy Stop::NoChange;
                }
                let evaluation = evaluate(
                    &next,
                    Label::Iteration {
                        index: i,
                        cap: self.max_iterations,
                    },
                )?;
                let exceeds = evaluation.d_max_mm > self.max_sliding_mm;
                let all_soft = next
                    .iter()
                    .zip(self.fixed)
                    .all(|(&l, f)| f.is_some() || l == SOFT);
                iterations.push(Step {
                    levels: next,
                    evaluation,
                });
                if exceeds {
                    break 'greedy Stop::SlidingLimit;
                }
                chosen = iterations.len() - 1;
                if all_soft {
                    break 'greedy Stop::AllSoft;
                }
            }
            Stop::IterationCap
        };
        Ok(GreedyRun {
            all_firm,
            all_soft,
            iterations,
            chosen,
            stop,
        })
    }

    /// One greedy step on `levels` with the per-triangle stresses `sigma`: soften the free
    /// triangles above 90 % of the free triangles' largest stress, smooth, round.
    pub fn soften(&self, levels: &[u8], sigma: &[f64]) -> Vec<u8> {
        let free = |t: usize| self.fixed[t].is_none();
        let top = (0..levels.len())
            .filter(|&t| free(t))
            .map(|t| sigma.get(t).copied().unwrap_or(0.0))
            .fold(0.0, f64::max);
        let mut real: Vec<f64> = levels.iter().map(|&l| l as f64).collect();
        if top > 0.0 {
            for (t, x) in real.iter_mut().enumerate() {
                if free(t) && sigma.get(t).copied().unwrap_or(0.0) > SOFTEN_ABOVE * top {
                    *x = SOFT as f64;
                }
            }
        }
        let mut next = real.clone();
        for _ in 0..SMOOTHING_ITERATIONS {
            for t in 0..real.len() {
                let around = &self.neighbours[t];
                if !free(t) || around.is_empty() {
                    next[t] = real[t];
                    continue;
                }
                let mean =
                    around.iter().map(|&n| real[n as usize]).sum::<f64>() / around.len() as f64;
                next[t] = (1.0 - SMOOTHING_WEIGHT) * real[t] + SMOOTHING_WEIGHT * mean;
            }
            std::mem::swap(&mut real, &mut next);
        }
        real.iter()
            .zip(self.fixed)
            .map(|(&x, f)| f.unwrap_or_else(|| x.round().clamp(FIRM as f64, SOFT as f64) as u8))
            .collect()
    }
}

/// Which distribution an evaluation is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Label {
    AllFirm,
    AllSoft,
    /// Greedy iteration `index` (from 1) of at most `cap`.
    Iteration {
        index: u32,
        cap: u32,
    },
}

impl std::fmt::Display for Label {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Label::AllFirm => write!(f, "all-firm"),
            Label::AllSoft => write!(f, "all-soft"),
            Label::Iteration { index, cap } => write!(f, "iteration {index} of at most {cap}"),
        }
    }
}

/// Triangles per level (0 firm, 1 medium, 2 soft).
pub fn triangles_per_level(levels: &[u8]) -> [usize; 3] {
    let mut count = [0; 3];
    for &l in levels {
        if let Some(c) = count.get_mut(l as usize) {
            *c += 1;
        }
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A strip of `n` triangles in a row (each touches the one before and after).
    fn strip(n: usize) -> Vec<Vec<u32>> {
        (0..n)
            .map(|t| {
                let mut around = Vec::new();
                if t > 0 {
                    around.push(t as u32 - 1);
                }
                if t + 1 < n {
                    around.push(t as u32 + 1);
                }
                around
            })
            .collect()
    }

    /// A stand-in evaluation with an obvious answer, to test the loop's control flow: the
    /// stress of a triangle falls with its level and peaks in the middle of the strip; the
    /// sliding grows with the number of soft triangles.
    fn toy(levels: &[u8], sliding_per_soft: f64) -> Evaluation<()> {
        let n = levels.len() as f64;
        let sigma: Vec<f64> = levels
            .iter()
            .enumerate()
            .map(|(t, &l)| {
                let peak = 1.0 + 4.0 * (1.0 - ((t as f64 + 0.5) / n - 0.5).abs() * 2.0);
                peak / (1.0 + l as f64)
            })
            .collect();
        let soft = levels.iter().filter(|&&l| l == SOFT).count() as f64;
        let medium = levels.iter().filter(|&&l| l == 1).count() as f64;
        Evaluation {
            sigma_max_kpa: sigma.iter().copied().fold(0.0, f64::max),
            sigma_p99_kpa: 0.0,
            d_max_mm: sliding_per_soft * (soft + 0.5 * medium),
            triangle_sigma_kpa: sigma,
            seconds: 0.0,
            detail: (),
        }
    }

    #[test]
    fn softens_the_peak_and_stops_at_the_sliding_limit() {
        let neighbours = strip(60);
        let fixed = vec![None; 60];
        let greedy = Greedy {
            neighbours: &neighbours,
            fixed: &fixed,
            max_sliding_mm: 20.0,
            max_iterations: 50,
        };
        let run = greedy
            .run(|levels, _| Ok::<_, ()>(toy(levels, 1.0)))
            .expect("no error");
        assert_eq!(run.stop, Stop::SlidingLimit);
        let last = run.iterations.last().expect("some");
        assert!(last.evaluation.d_max_mm > 20.0);
        let kept = &run.iterations[run.chosen];
        assert_eq!(run.chosen, run.iterations.len() - 2);
        assert!(kept.evaluation.d_max_mm <= 20.0);
        assert!(kept.evaluation.sigma_max_kpa < run.all_firm.sigma_max_kpa);
        assert!(run.met_limit(20.0));
        // The soft triangles sit where the stress peaked, in the middle of the strip.
        assert_eq!(kept.levels[30], SOFT);
        assert_eq!(kept.levels[0], FIRM);
        assert_eq!(run.iterations[0].levels, vec![FIRM; 60]);
    }

    #[test]
    fn all_firm_over_the_limit_keeps_all_firm() {
        let neighbours = strip(10);
        let fixed = vec![None; 10];
        let greedy = Greedy {
            neighbours: &neighbours,
            fixed: &fixed,
            max_sliding_mm: 1.0,
            max_iterations: 5,
        };
        let run = greedy
            .run(|levels, _| {
                let mut e = toy(levels, 1.0);
                e.d_max_mm += 5.0;
                Ok::<_, ()>(e)
            })
            .expect("no error");
        assert_eq!(run.stop, Stop::AllFirmExceedsLimit);
        assert_eq!((run.chosen, run.iterations.len()), (0, 1));
        assert!(!run.met_limit(1.0));
    }

    #[test]
    fn caps_and_fixed_triangles_are_respected() {
        let neighbours = strip(40);
        let mut fixed = vec![None; 40];
        fixed[20] = Some(FIRM);
        fixed[0] = Some(SOFT);
        let greedy = Greedy {
            neighbours: &neighbours,
            fixed: &fixed,
            max_sliding_mm: 1e9,
            max_iterations: 3,
        };
        let mut labels = Vec::new();
        let run = greedy
            .run(|levels, label| {
                labels.push(label);
                Ok::<_, ()>(toy(levels, 0.0))
            })
            .expect("no error");
        assert_eq!(run.iterations[0].levels[0], SOFT, "fixed from the start");
        for step in &run.iterations {
            assert_eq!(step.levels[20], FIRM);
            assert_eq!(step.levels[0], SOFT);
        }
        assert!(matches!(
            run.stop,
            Stop::IterationCap | Stop::NoChange | Stop::AllSoft
        ));
        assert!(run.iterations.len() <= 4);
        assert_eq!(labels[0], Label::AllFirm);
        assert_eq!(labels[1], Label::AllSoft);
        assert_eq!(labels[2].to_string(), "iteration 1 of at most 3");
        // Errors stop the loop.
        let err = greedy.run(|_, label| {
            if label == Label::AllSoft {
                Err("cancelled")
            } else {
                Ok(toy(&[0; 40], 0.0))
            }
        });
        assert_eq!(err.err(), Some("cancelled"));
    }

    #[test]
    fn smoothing_keeps_a_wide_soft_band_and_grades_its_edges() {
        let neighbours = strip(30);
        let fixed = vec![None; 30];
        let greedy = Greedy {
            neighbours: &neighbours,
            fixed: &fixed,
            max_sliding_mm: 1.0,
            max_iterations: 1,
        };
        // Stress above 90 % of the peak on triangles 10..20 only.
        let sigma: Vec<f64> = (0..30)
            .map(|t| if (10..20).contains(&t) { 1.0 } else { 0.1 })
            .collect();
        let next = greedy.soften(&[FIRM; 30], &sigma);
        assert_eq!(&next[12..18], &[SOFT; 6]);
        assert_eq!(next[0], FIRM);
        assert!(next.contains(&1), "a medium band between: {next:?}");
        let counts = triangles_per_level(&next);
        assert_eq!(counts.iter().sum::<usize>(), 30);
    }
}
