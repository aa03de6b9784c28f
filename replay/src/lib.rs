//! The prioritized replay service: tables with sum-tree sampling, importance weights,
//! FIFO eviction and samples-per-insert rate limiting; exactly-once inserts by
//! (sender, sequence); a CRC'd segment log with snapshots for crash recovery.
//!
//! Data flow: actors publish `transitions/<task>` → a table worker logs, stores and
//! acknowledges them on `acks/<sender>`; the learner queries `replay/<task>/sample` and
//! publishes `replay/<task>/priorities`.

#![forbid(unsafe_code)]

pub mod log;
pub mod metrics;
pub mod rate_limiter;
pub mod record;
mod reply_thread;
pub mod service;
pub mod snapshot;
pub mod sum_tree;
pub mod table;
mod worker;

pub use service::ReplayService;
pub use table::Table;

use std::path::PathBuf;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ReplayError {
    #[error(transparent)]
    Log(#[from] log::LogError),
    #[error(transparent)]
    Bus(#[from] armada_bus::BusError),
    #[error("cannot create the replay data folder {path}: {source}")]
    DataDir {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot start a replay thread: {0}")]
    Thread(std::io::Error),
}
