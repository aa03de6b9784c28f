//! The learner's Prometheus families, labelled by task.

use armada_core::Metrics;
use prometheus::{Gauge, Histogram, IntCounter, IntGauge};

#[derive(Clone)]
pub struct LearnerMetrics {
    pub updates: IntCounter,
    pub update_seconds: Histogram,
    pub loss: Gauge,
    pub mean_q: Gauge,
    pub version: IntGauge,
    pub policy_lag: Histogram,
    pub skipped: IntCounter,
    pub checkpoints: IntCounter,
}

impl LearnerMetrics {
    pub fn new(m: &Metrics, task: &str) -> Self {
        let t = &[task][..];
        Self {
            updates: m
                .int_counter_vec(
                    "armada_learner_updates_total",
                    "Learner updates done.",
                    &["task"],
                )
                .with_label_values(t),
            update_seconds: m
                .histogram_vec(
                    "armada_learner_update_seconds",
                    "Wall time of one learner update (targets, forward, backward, step).",
                    &["task"],
                    prometheus::exponential_buckets(0.005, 2.0, 14).expect("buckets"),
                )
                .with_label_values(t),
            loss: m
                .gauge_vec(
                    "armada_learner_loss",
                    "Loss of the latest update.",
                    &["task"],
                )
                .with_label_values(t),
            mean_q: m
                .gauge_vec(
                    "armada_learner_q_mean",
                    "Mean Q(s, a) of the latest batch.",
                    &["task"],
                )
                .with_label_values(t),
            version: m
                .int_gauge_vec(
                    "armada_learner_weights_version",
                    "Latest weights version broadcast.",
                    &["task"],
                )
                .with_label_values(t),
            policy_lag: m
                .histogram_vec(
                    "armada_learner_policy_lag",
                    "Learner weights version minus the behaviour version of sampled items.",
                    &["task"],
                    vec![
                        0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0,
                    ],
                )
                .with_label_values(t),
            skipped: m
                .int_counter_vec(
                    "armada_learner_skipped_items_total",
                    "Sampled items the learner could not use (bad shape or content).",
                    &["task"],
                )
                .with_label_values(t),
            checkpoints: m
                .int_counter_vec(
                    "armada_learner_checkpoints_total",
                    "Checkpoints written.",
                    &["task"],
                )
                .with_label_values(t),
        }
    }
}
