//! Fixed-chunk parallel loops for the compensation's per-triangle and per-vertex work.
//!
//! The work is cut into chunks of a fixed size, independent of the number of threads, and
//! every per-chunk result is combined in chunk order: the output has the same bits on one core
//! as on sixteen (a plan must be byte-identical on every rerun).

use std::num::NonZeroUsize;

/// Items per chunk: large enough that a chunk outweighs the bookkeeping, small enough that two
/// threads share a garment's few hundred thousand triangles evenly.
pub const CHUNK: usize = 4096;

/// More threads than this buy nothing on meshes of garment size (the loops are memory-bound).
const MAX_THREADS: usize = 8;

/// The threads the compensation uses: the machine's cores, at most [`MAX_THREADS`].
pub fn threads() -> usize {
    std::thread::available_parallelism()
        .map_or(1, NonZeroUsize::get)
        .min(MAX_THREADS)
}

/// Calls `work(first_index, chunk)` on every [`CHUNK`]-sized piece of `out` (the last one may be
/// shorter), spread over `threads` threads, and returns the results in chunk order.
pub fn for_each_chunk<O, R, F>(out: &mut [O], threads: usize, work: F) -> Vec<R>
where
    O: Send,
    R: Send,
    F: Fn(usize, &mut [O]) -> R + Sync,
{
    let chunks: Vec<(usize, &mut [O])> = out
        .chunks_mut(CHUNK)
        .enumerate()
        .map(|(i, c)| (i * CHUNK, c))
        .collect();
    let count = chunks.len();
    let threads = threads.clamp(1, count.max(1));
    if threads == 1 {
        return chunks.into_iter().map(|(i, c)| work(i, c)).collect();
    }
    // Round-robin: thread k takes chunks k, k + threads, …
    let mut per_thread: Vec<Vec<(usize, usize, &mut [O])>> =
        (0..threads).map(|_| Vec::new()).collect();
    for (k, (first, chunk)) in chunks.into_iter().enumerate() {
        per_thread[k % threads].push((k, first, chunk));
    }
    let work = &work;
    let mut results: Vec<(usize, R)> = std::thread::scope(|scope| {
        let handles: Vec<_> = per_thread
            .into_iter()
            .map(|mine| {
                scope.spawn(move || {
                    mine.into_iter()
                        .map(|(k, first, chunk)| (k, work(first, chunk)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| match h.join() {
                Ok(r) => r,
                // A panic in the work is a bug; carry it to the caller's thread.
                Err(payload) => std::panic::resume_unwind(payload),
            })
            .collect()
    });
    results.sort_by_key(|(k, _)| *k);
    results.into_iter().map(|(_, r)| r).collect()
}

/// Runs the jobs on up to `threads` threads (job k on thread k mod threads), in any order.
pub fn run_jobs<J: Send, F: Fn(J) + Sync>(jobs: Vec<J>, threads: usize, work: F) {
    let threads = threads.clamp(1, jobs.len().max(1));
    if threads == 1 {
        jobs.into_iter().for_each(work);
        return;
    }
    let mut per_thread: Vec<Vec<J>> = (0..threads).map(|_| Vec::new()).collect();
    for (k, job) in jobs.into_iter().enumerate() {
        per_thread[k % threads].push(job);
    }
    let work = &work;
    std::thread::scope(|scope| {
        let handles: Vec<_> = per_thread
            .into_iter()
            .map(|mine| scope.spawn(move || mine.into_iter().for_each(work)))
            .collect();
        for h in handles {
            if let Err(payload) = h.join() {
                std::panic::resume_unwind(payload);
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunk_results_come_back_in_order_whatever_the_thread_count() {
        let n = 5 * CHUNK + 17;
        let sums = |threads: usize| {
            let mut out = vec![0.0f64; n];
            let partial = for_each_chunk(&mut out, threads, |first, chunk| {
                let mut s = 0.0;
                for (i, o) in chunk.iter_mut().enumerate() {
                    *o = ((first + i) as f64).sqrt();
                    s += *o;
                }
                s
            });
            (out, partial)
        };
        let one = sums(1);
        assert_eq!(one.1.len(), 6);
        for threads in [2, 3, 8] {
            let many = sums(threads);
            assert_eq!(many.0, one.0);
            assert_eq!(
                many.1.iter().map(|s| s.to_bits()).collect::<Vec<_>>(),
                one.1.iter().map(|s| s.to_bits()).collect::<Vec<_>>()
            );
        }
        let mut empty: Vec<f64> = Vec::new();
        assert!(for_each_chunk(&mut empty, 4, |_, _| 1).is_empty());
    }

    #[test]
    fn every_job_runs_once() {
        let hits: Vec<std::sync::atomic::AtomicUsize> = (0..7)
            .map(|_| std::sync::atomic::AtomicUsize::new(0))
            .collect();
        run_jobs((0..7).collect(), 3, |j: usize| {
            hits[j].fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        });
        assert!(hits
            .iter()
            .all(|h| h.load(std::sync::atomic::Ordering::Relaxed) == 1));
    }
}
