//! Samples-per-insert rate limiting, as Reverb's `SampleToInsertRatio`.
//!
//! With target ratio `spi`, minimum size `m` and error buffer `e`, the limiter tracks
//! `diff = inserts·spi − samples` and keeps it within
//! `[spi·m − e, spi·m + e]`: a sampler that runs ahead waits for inserts.
//! Armada never blocks actors on the replay side (Ape-X style); `inserts_ahead` reports
//! how far the learner lags instead.

/// Counters and bounds of one table's rate limiter.
#[derive(Debug, Clone, PartialEq)]
pub struct RateLimiter {
    samples_per_insert: f64,
    min_size: usize,
    min_diff: f64,
    max_diff: f64,
    inserts: u64,
    samples: u64,
}

impl RateLimiter {
    pub fn new(samples_per_insert: f64, min_size: usize, error_buffer: f64) -> Self {
        let offset = samples_per_insert * min_size as f64;
        Self {
            samples_per_insert,
            min_size,
            min_diff: offset - error_buffer,
            max_diff: offset + error_buffer,
            inserts: 0,
            samples: 0,
        }
    }

    fn diff(&self) -> f64 {
        self.inserts as f64 * self.samples_per_insert - self.samples as f64
    }

    /// May `n` items be sampled from a table of `size` items now?
    pub fn can_sample(&self, n: u64, size: usize) -> bool {
        size >= self.min_size && self.diff() - n as f64 >= self.min_diff
    }

    /// Would an insert now exceed the upper bound (the learner lags)?
    pub fn inserts_ahead(&self) -> bool {
        self.diff() + self.samples_per_insert > self.max_diff
    }

    pub fn record_insert(&mut self) {
        self.inserts += 1;
    }

    pub fn record_samples(&mut self, n: u64) {
        self.samples += n;
    }

    pub fn inserts(&self) -> u64 {
        self.inserts
    }

    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Restores counters from a snapshot.
    pub fn restore(&mut self, inserts: u64, samples: u64) {
        self.inserts = inserts;
        self.samples = samples;
    }

    /// Sampled items per inserted item so far.
    pub fn actual_ratio(&self) -> f64 {
        if self.inserts == 0 {
            0.0
        } else {
            self.samples as f64 / self.inserts as f64
        }
    }

    pub fn target_ratio(&self) -> f64 {
        self.samples_per_insert
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_below_min_size_then_follows_the_ratio() {
        // Two samples per insert, sample only from 4 items, slack of 3 samples.
        let mut r = RateLimiter::new(2.0, 4, 3.0);
        for _ in 0..3 {
            r.record_insert();
        }
        assert!(!r.can_sample(1, 3), "below min size");
        r.record_insert();
        // diff = 8, min_diff = 5: three single samples may go, the fourth waits.
        for _ in 0..3 {
            assert!(r.can_sample(1, 4));
            r.record_samples(1);
        }
        assert!(!r.can_sample(1, 4), "sampler ran ahead: must wait");
        r.record_insert();
        // One insert releases two samples.
        assert!(r.can_sample(2, 5));
        assert!(!r.can_sample(3, 5));
    }

    #[test]
    fn reports_when_the_learner_lags() {
        let mut r = RateLimiter::new(1.0, 1, 2.0);
        r.record_insert();
        r.record_insert();
        assert!(!r.inserts_ahead());
        r.record_insert();
        assert!(r.inserts_ahead());
        r.record_samples(3);
        assert!(!r.inserts_ahead());
        assert!((r.actual_ratio() - 1.0).abs() < 1e-12);
    }
}
