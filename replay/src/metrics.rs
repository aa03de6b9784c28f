//! The replay's Prometheus families, labelled by table.

use armada_core::Metrics;
use prometheus::{Counter, Gauge, Histogram, IntCounter, IntGauge};

/// Metric handles of one table (label values resolved once).
#[derive(Clone)]
pub struct TableMetrics {
    pub items: IntGauge,
    pub bytes: IntGauge,
    pub inserts: IntCounter,
    pub samples: IntCounter,
    pub sample_requests_ok: IntCounter,
    pub sample_requests_retry: IntCounter,
    pub evictions: IntCounter,
    pub priority_updates: IntCounter,
    pub stale_priority_updates: IntCounter,
    pub duplicates: IntCounter,
    pub out_of_order: IntCounter,
    pub orphans: IntCounter,
    pub senders_forgotten: IntCounter,
    pub lost: IntCounter,
    pub wait_seconds: Counter,
    pub log_bytes: IntCounter,
    pub commit_seconds: Histogram,
    pub spi_actual: Gauge,
    pub spi_target: Gauge,
    pub recovered: IntCounter,
    pub damage_torn: IntCounter,
    pub damage_corrupt: IntCounter,
}

impl TableMetrics {
    pub fn new(m: &Metrics, table: &str) -> Self {
        let t = &[table][..];
        let gauge =
            |name: &str, help: &str| m.int_gauge_vec(name, help, &["table"]).with_label_values(t);
        let counter = |name: &str, help: &str| {
            m.int_counter_vec(name, help, &["table"])
                .with_label_values(t)
        };
        let requests = m.int_counter_vec(
            "armada_replay_sample_requests_total",
            "Sample requests answered, by outcome (ok, retry).",
            &["table", "outcome"],
        );
        let damage = m.int_counter_vec(
            "armada_replay_log_damage_total",
            "Damaged log records found at start-up, by kind (torn, corrupt).",
            &["table", "kind"],
        );
        let spi = |name: &str, help: &str| m.gauge_vec(name, help, &["table"]).with_label_values(t);
        Self {
            items: gauge("armada_replay_items", "Items held in the table."),
            bytes: gauge(
                "armada_replay_bytes",
                "Bytes of observations held (as stored, compressed).",
            ),
            inserts: counter("armada_replay_inserts_total", "Transitions stored."),
            samples: counter("armada_replay_samples_total", "Items sampled."),
            sample_requests_ok: requests.with_label_values(&[table, "ok"]),
            sample_requests_retry: requests.with_label_values(&[table, "retry"]),
            evictions: counter("armada_replay_evictions_total", "Items evicted (FIFO)."),
            priority_updates: counter(
                "armada_replay_priority_updates_total",
                "Priority updates applied.",
            ),
            stale_priority_updates: counter(
                "armada_replay_stale_priority_updates_total",
                "Priority updates ignored because their item was evicted.",
            ),
            duplicates: counter(
                "armada_replay_duplicates_total",
                "Resent transitions recognised by (sender, sequence) and dropped.",
            ),
            out_of_order: counter(
                "armada_replay_out_of_order_total",
                "Transitions dropped to wait for the resend of an earlier one.",
            ),
            orphans: counter(
                "armada_replay_orphans_total",
                "Transitions whose previous observation was unknown (not stored).",
            ),
            senders_forgotten: counter(
                "armada_replay_senders_forgotten_total",
                "Senders forgotten because the table remembered replay.max_senders of them.",
            ),
            lost: counter(
                "armada_replay_lost_sequences_total",
                "Sequence numbers a sender had acknowledged that the replay no longer holds.",
            ),
            wait_seconds: m
                .counter_vec(
                    "armada_replay_rate_limiter_wait_seconds_total",
                    "Seconds sample requests waited for the rate limiter or the minimum size.",
                    &["table"],
                )
                .with_label_values(t),
            log_bytes: counter(
                "armada_replay_log_bytes_total",
                "Bytes appended to the log.",
            ),
            commit_seconds: m
                .histogram_vec(
                    "armada_replay_commit_seconds",
                    "Time to write (and sync, per policy) one group of log records.",
                    &["table"],
                    prometheus::exponential_buckets(1e-5, 4.0, 10).expect("valid buckets"),
                )
                .with_label_values(t),
            spi_actual: spi(
                "armada_replay_samples_per_insert",
                "Sampled items per inserted item so far.",
            ),
            spi_target: spi(
                "armada_replay_samples_per_insert_target",
                "Configured sampled items per inserted item.",
            ),
            recovered: counter(
                "armada_replay_recovered_records_total",
                "Log records read back at start-up.",
            ),
            damage_torn: damage.with_label_values(&[table, "torn"]),
            damage_corrupt: damage.with_label_values(&[table, "corrupt"]),
        }
    }
}
