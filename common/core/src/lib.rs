//! What two or more Armada roles share: configuration, the wire protocol, metrics, and
//! the key space. It knows no role, and no transport: the Zenoh bus is `armada-bus`.

pub mod config;
pub mod denormals;
pub mod keys;
pub mod metrics;
pub mod sampling;
pub mod task;
pub mod wire;

pub use config::Config;
pub use metrics::Metrics;
pub use task::Task;
