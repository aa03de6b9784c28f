//! The threads that the fused CPU ops split their samples over (`run.op_threads`).
//!
//! candle's own parallelism (`run.compute_threads`, rayon inside every tensor op and
//! matmul) made every network unit slower on this project's 2-core machine: the ops
//! are small and each one synchronises its threads. The fused ops instead hand each
//! thread a contiguous range of samples for the whole op, with its own buffers and a
//! single-threaded matmul, so the threads meet once per op. The split depends only on
//! the batch size and the thread count, so a run stays deterministic; results at
//! different thread counts differ only in the summation order of weight gradients.

use candle_core::Result;
use std::ops::Range;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

static OP_THREADS: AtomicUsize = AtomicUsize::new(1);

/// Sets the number of threads (at least 1) for every fused op in this process.
pub fn set_op_threads(n: usize) {
    OP_THREADS.store(n.max(1), Ordering::Relaxed);
}

/// The number of threads the fused ops use.
pub fn op_threads() -> usize {
    OP_THREADS.load(Ordering::Relaxed)
}

/// `0..n` in at most `parts` contiguous, near-equal, non-empty ranges (one empty range
/// when `n` is 0).
pub fn split(n: usize, parts: usize) -> Vec<Range<usize>> {
    let parts = parts.clamp(1, n.max(1));
    (0..parts)
        .map(|i| n * i / parts..n * (i + 1) / parts)
        .collect()
}

/// `buf` cut at the boundaries of `ranges`, `unit` elements per index: the slice that
/// belongs to each range (all empty when `unit` is 0).
pub fn cut<'a>(mut buf: &'a mut [f32], ranges: &[Range<usize>], unit: usize) -> Vec<&'a mut [f32]> {
    let mut out = Vec::with_capacity(ranges.len());
    for r in ranges {
        let (head, tail) = buf.split_at_mut((r.len() * unit).min(buf.len()));
        out.push(head);
        buf = tail;
    }
    out
}

/// Runs `f(range, slice)` for each range of [`split`]`(n, threads)` with its slice of
/// `buf` ([`cut`] with `unit`), the first on the calling thread and the others on
/// scoped threads; returns the results in range order, or the first error.
pub fn for_each_part<T: Send>(
    threads: usize,
    n: usize,
    buf: &mut [f32],
    unit: usize,
    f: impl Fn(Range<usize>, &mut [f32]) -> Result<T> + Sync,
) -> Result<Vec<T>> {
    let ranges = split(n, threads);
    let mut slices = cut(buf, &ranges, unit);
    if ranges.len() == 1 {
        let slice = slices.pop().unwrap_or_default();
        return Ok(vec![f(ranges[0].clone(), slice)?]);
    }
    let f = &f;
    let Some(pool) = pool() else {
        return std::thread::scope(|s| {
            let mut parts = ranges.into_iter().zip(slices);
            let (first, first_slice) = parts.next().expect("split gives at least one range");
            let others: Vec<_> = parts
                .map(|(r, slice)| s.spawn(move || f(r, slice)))
                .collect();
            let mut out = vec![f(first, first_slice)?];
            for h in others {
                match h.join() {
                    Ok(r) => out.push(r?),
                    Err(panic) => std::panic::resume_unwind(panic),
                }
            }
            Ok(out)
        });
    };
    let mut results: Vec<Option<Result<T>>> = (0..ranges.len()).map(|_| None).collect();
    let (first_slot, other_slots) = results
        .split_first_mut()
        .expect("split gives at least one range");
    pool.in_place_scope(|s| {
        let mut parts = ranges.into_iter().zip(slices);
        let (first, first_slice) = parts.next().expect("split gives at least one range");
        for ((r, slice), slot) in parts.zip(other_slots.iter_mut()) {
            s.spawn(move |_| *slot = Some(f(r, slice)));
        }
        *first_slot = Some(f(first, first_slice));
    });
    results
        .into_iter()
        .map(|r| r.unwrap_or_else(|| Err(candle_core::Error::Msg("an op part never ran".into()))))
        .collect()
}

/// The workers that run every part but the first (which runs on the calling thread):
/// one per core but one, started once. Parts start within microseconds on them,
/// where a fresh thread per part cost about as much as a DenseNet layer's norms.
/// `None` (scoped threads instead) if the pool cannot be built.
fn pool() -> Option<&'static rayon::ThreadPool> {
    static POOL: OnceLock<Option<rayon::ThreadPool>> = OnceLock::new();
    POOL.get_or_init(|| {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        rayon::ThreadPoolBuilder::new()
            .num_threads(cores.saturating_sub(1).max(1))
            .thread_name(|i| format!("armada-op-{i}"))
            .build()
            .ok()
    })
    .as_ref()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_covers_everything_once() {
        for n in [0, 1, 2, 7, 256] {
            for parts in [1, 2, 3, 8] {
                let r = split(n, parts);
                assert_eq!(r.first().map(|r| r.start), Some(0));
                assert_eq!(r.last().map(|r| r.end), Some(n));
                assert!(r.windows(2).all(|w| w[0].end == w[1].start));
                assert!(r.len() <= parts.max(1));
                assert!(n == 0 || r.iter().all(|r| !r.is_empty()));
            }
        }
    }

    #[test]
    fn parts_see_their_own_slices_in_order() {
        let mut buf = vec![0f32; 10 * 3];
        for threads in [1, 2, 3] {
            let starts = for_each_part(threads, 10, &mut buf, 3, |r, s| {
                assert_eq!(s.len(), r.len() * 3);
                for (j, v) in s.iter_mut().enumerate() {
                    *v = (r.start * 3 + j) as f32;
                }
                Ok(r.start)
            })
            .unwrap();
            assert_eq!(starts.len(), threads);
            assert!(buf.iter().enumerate().all(|(i, v)| *v == i as f32));
            buf.fill(0.0);
        }
        let err = for_each_part(2, 4, &mut [], 0, |r, _| {
            if r.start == 0 {
                candle_core::bail!("part fails")
            }
            Ok(())
        });
        assert!(err.is_err());
    }
}
