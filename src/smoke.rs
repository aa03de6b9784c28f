//! `ARMADA_SMOKE_SECONDS=T`: a time bound every long-running command honours, so that a
//! test can run the README's commands as written (`tests/tests/readme_commands.rs`).
//!
//! With it set, `train`, `learner`, `actor` and `replay` stop after `T` seconds as on
//! Ctrl-C (checkpoint, log sync and report included); `eval` starts no new run or
//! episode after `T` seconds (at least one is done) and ends the current run there;
//! `sim dataset` writes no new scene after `T` seconds, `detector train` trains no new
//! batch and `detector eval` renders no new scene (at least one per appearance);
//! `bench` runs at 1% of its documented sizes. Without it nothing changes.

use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The environment variable.
pub const VAR: &str = "ARMADA_SMOKE_SECONDS";

static START: OnceLock<Instant> = OnceLock::new();

/// Notes the process start; `main` calls it first.
pub fn start() {
    let _ = START.set(Instant::now());
}

/// The bound, when set to a positive number of seconds.
pub fn seconds() -> Option<f64> {
    std::env::var(VAR)
        .ok()
        .and_then(|v| v.trim().parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s > 0.0)
}

/// Time left before the bound (None: no bound).
pub fn remaining() -> Option<Duration> {
    let s = seconds()?;
    let start = *START.get_or_init(Instant::now);
    Some(Duration::from_secs_f64(s).saturating_sub(start.elapsed()))
}

/// Whether the bound has passed.
pub fn expired() -> bool {
    remaining().is_some_and(|r| r.is_zero())
}

/// A benchmark's size scale under the bound.
pub fn bench_scale(scale: f64) -> f64 {
    if seconds().is_some() {
        scale.min(0.01)
    } else {
        scale
    }
}
