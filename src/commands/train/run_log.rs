//! What the `armada train` driver needs of a task's record log.

/// The learner's figures a progress line shows.
pub struct LearnerProgress {
    pub updates: u64,
    pub updates_per_s: f64,
    pub loss: f64,
    /// Seconds left of the time budget (`train.max_minutes`), if there is one.
    pub budget_left_s: Option<f64>,
}

/// A task's record log during `armada train`.
pub trait RunLog {
    type Record;
    /// Appends one actor record; true when the run has reached its target.
    fn record(&mut self, r: Self::Record) -> anyhow::Result<bool>;
    /// Whether the run had reached its target before this session started.
    fn already_done(&self) -> Option<String>;
    /// The progress line due after the last record, if one is.
    fn progress(&self, learner: &LearnerProgress) -> Option<String>;
    /// Draws the run's curves; returns the closing line.
    fn finish(&self, session_records: u64, minutes: f64) -> String;
}
