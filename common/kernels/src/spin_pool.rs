//! Persistent worker threads that pick up a fused op's parts within microseconds.
//!
//! A DenseNet-121 train step splits some 700 steps of its dense blocks over two
//! threads. Waking a sleeping rayon worker cost 67.5 µs a time on this project's VM,
//! and with it (or a fresh scoped thread per step) two threads were no faster than one.
//! These workers spin for a while after each job (about a millisecond) before they
//! park, so that the next step of the same op finds them awake (a hand-off then costs
//! about 1.3 µs); idle for longer, they use no CPU.
//!
//! Jobs borrow from the caller's stack: [`run`] erases their lifetime, and is sound
//! because it returns (or unwinds) only after every worker has finished its job.

use std::any::Any;
use std::panic::{self, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use std::thread::{self, Thread};
use std::time::{Duration, Instant};

const IDLE: u8 = 0;
const POSTED: u8 = 1;
const DONE: u8 = 2;

/// How long a worker stays awake after a job.
const SPIN: Duration = Duration::from_millis(1);

type Job = *const (dyn Fn() + Sync + 'static);

/// A job pointer that may cross to the worker thread (it is only dereferenced while
/// [`run`] waits for it).
struct SendJob(Job);

// SAFETY: the pointee is `Sync`, and `run` keeps it alive until the worker is done.
unsafe impl Send for SendJob {}

type Panic = Box<dyn Any + Send>;

#[derive(Default)]
struct Shared {
    state: AtomicU8,
    sleeping: AtomicBool,
    job: Mutex<Option<SendJob>>,
    panic: Mutex<Option<Panic>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

struct Worker {
    shared: Arc<Shared>,
    thread: Thread,
}

impl Worker {
    fn start(index: usize) -> Option<Self> {
        let shared = Arc::new(Shared::default());
        let s = shared.clone();
        let handle = thread::Builder::new()
            .name(format!("armada-op-{index}"))
            .spawn(move || work(&s))
            .ok()?;
        Some(Self {
            thread: handle.thread().clone(),
            shared,
        })
    }
}

fn work(s: &Shared) {
    loop {
        let awake = Instant::now();
        let mut spins = 0u32;
        while s.state.load(Ordering::Acquire) != POSTED {
            spins = spins.wrapping_add(1);
            if !spins.is_multiple_of(256) || awake.elapsed() < SPIN {
                std::hint::spin_loop();
                continue;
            }
            s.sleeping.store(true, Ordering::SeqCst);
            if s.state.load(Ordering::SeqCst) != POSTED {
                thread::park_timeout(Duration::from_millis(50));
            }
            s.sleeping.store(false, Ordering::SeqCst);
        }
        if let Some(SendJob(job)) = lock(&s.job).take() {
            // SAFETY: `run` posted this pointer and waits for DONE before the job's
            // borrows end.
            let result = panic::catch_unwind(AssertUnwindSafe(|| unsafe { (*job)() }));
            if let Err(p) = result {
                *lock(&s.panic) = Some(p);
            }
        }
        s.state.store(DONE, Ordering::Release);
    }
}

fn pool() -> &'static Mutex<Vec<Worker>> {
    static POOL: OnceLock<Mutex<Vec<Worker>>> = OnceLock::new();
    POOL.get_or_init(Default::default)
}

/// Runs `others[i]` on worker `i` and `first` on this thread, and returns `first`'s
/// result once all are done; a panic in any of them resumes here. `None`, with
/// nothing run, when another thread is using the workers or one cannot be started.
pub(crate) fn run<R>(others: &[&(dyn Fn() + Sync)], first: impl FnOnce() -> R) -> Option<R> {
    let mut workers = pool().try_lock().ok()?;
    while workers.len() < others.len() {
        let w = Worker::start(workers.len())?;
        workers.push(w);
    }
    for (w, job) in workers.iter().zip(others) {
        let job: *const (dyn Fn() + Sync + '_) = *job;
        // SAFETY: only the lifetime changes; this function waits for the job below.
        let job: Job = unsafe { std::mem::transmute(job) };
        *lock(&w.shared.job) = Some(SendJob(job));
        w.shared.state.store(POSTED, Ordering::SeqCst);
        if w.shared.sleeping.load(Ordering::SeqCst) {
            w.thread.unpark();
        }
    }
    let mine = panic::catch_unwind(AssertUnwindSafe(first));
    let mut theirs: Option<Panic> = None;
    for w in workers.iter().take(others.len()) {
        let mut spins = 0u32;
        while w.shared.state.load(Ordering::Acquire) != DONE {
            spins = spins.saturating_add(1);
            if spins < 1 << 16 {
                std::hint::spin_loop();
            } else {
                thread::yield_now();
            }
        }
        w.shared.state.store(IDLE, Ordering::Relaxed);
        if let Some(p) = lock(&w.shared.panic).take() {
            theirs = Some(p);
        }
    }
    drop(workers);
    match (mine, theirs) {
        (Err(p), _) | (Ok(_), Some(p)) => panic::resume_unwind(p),
        (Ok(r), None) => Some(r),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn every_job_runs_once_and_borrows_stay_valid() {
        let counts: Vec<AtomicUsize> = (0..3).map(|_| AtomicUsize::new(0)).collect();
        for _ in 0..200 {
            let jobs: Vec<Box<dyn Fn() + Sync>> = (1..3)
                .map(|i| {
                    let c = &counts[i];
                    Box::new(move || {
                        c.fetch_add(1, Ordering::Relaxed);
                    }) as Box<dyn Fn() + Sync>
                })
                .collect();
            let refs: Vec<&(dyn Fn() + Sync)> = jobs.iter().map(|b| b.as_ref()).collect();
            // Another test may hold the workers: then nothing runs, and we run it all here.
            let ran = run(&refs, || counts[0].fetch_add(1, Ordering::Relaxed));
            if ran.is_none() {
                counts[0].fetch_add(1, Ordering::Relaxed);
                refs.iter().for_each(|j| j());
            }
        }
        assert!(counts.iter().all(|c| c.load(Ordering::Relaxed) == 200));
    }

    #[test]
    fn a_panicking_job_panics_the_caller_after_the_others_finish() {
        let done = AtomicUsize::new(0);
        let ok = || {
            thread::sleep(Duration::from_millis(5));
            done.fetch_add(1, Ordering::Relaxed);
        };
        let bad = || panic!("job fails");
        let jobs: [&(dyn Fn() + Sync); 2] = [&ok, &bad];
        let r = panic::catch_unwind(AssertUnwindSafe(|| run(&jobs, || 1)));
        // Either the workers were busy (nothing ran) or the panic came back here.
        match r {
            Ok(None) => {}
            Ok(Some(_)) => panic!("the job's panic was lost"),
            Err(_) => assert_eq!(done.load(Ordering::Relaxed), 1),
        }
    }
}
