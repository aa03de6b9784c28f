//! The threads that the fused CPU ops split their work over (`run.op_threads`).
//!
//! candle's own parallelism (`run.compute_threads`, rayon inside every tensor op and
//! matmul) made every network unit slower on this project's 2-core machine: the ops
//! are small and each one synchronises its threads. The fused ops instead hand each
//! thread a contiguous range (of samples, channels, columns…) for a whole op or step,
//! with its own buffers and a single-threaded matmul, so the threads meet once per op
//! or step; the parts beyond the first run on [`super::spin_pool`]'s persistent
//! workers. The split depends only on the sizes and the thread count, so a run stays
//! deterministic; results at different thread counts differ only in the summation
//! order of weight gradients.

use super::spin_pool;
use candle_core::Result;
use std::ops::Range;
use std::sync::Mutex;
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
/// `buf` ([`cut`] with `unit`), the first on the calling thread and the others on the
/// spinning workers (on scoped threads while another thread uses the workers); returns
/// the results in range order, or the first error.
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
    // Parts but the first go to the spinning workers; each takes its input and leaves
    // its result in its own cell.
    type Cell<'a, T> = Mutex<(Option<(Range<usize>, &'a mut [f32])>, Option<Result<T>>)>;
    let mut parts = ranges.into_iter().zip(slices);
    let (first, first_slice) = parts.next().expect("split gives at least one range");
    let cells: Vec<Cell<T>> = parts.map(|p| Mutex::new((Some(p), None))).collect();
    let take = |c: &Cell<T>| {
        let mut g = c.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((r, slice)) = g.0.take() {
            g.1 = Some(f(r, slice));
        }
    };
    let jobs: Vec<Box<dyn Fn() + Sync + '_>> = cells
        .iter()
        .map(|c| Box::new(move || take(c)) as Box<dyn Fn() + Sync + '_>)
        .collect();
    let refs: Vec<&(dyn Fn() + Sync)> = jobs.iter().map(|j| j.as_ref()).collect();
    let mut first_input = Some((first, first_slice));
    let ran = spin_pool::run(&refs, || {
        let (r, slice) = first_input.take().expect("the first part runs once");
        f(r, slice)
    });
    let head = match ran {
        Some(r) => r,
        // Another thread holds the workers: scoped threads instead.
        None => {
            let (r, slice) = first_input.take().expect("the first part has not run");
            std::thread::scope(|s| {
                for c in &cells {
                    s.spawn(|| take(c));
                }
                f(r, slice)
            })
        }
    };
    drop(refs);
    drop(jobs);
    let mut out = vec![head?];
    for c in cells {
        let (_, result) = c.into_inner().unwrap_or_else(|e| e.into_inner());
        out.push(
            result
                .unwrap_or_else(|| Err(candle_core::Error::Msg("an op part never ran".into())))?,
        );
    }
    Ok(out)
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
