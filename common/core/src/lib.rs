//! What two or more Armada roles share: configuration, the wire protocol, the Zenoh
//! bus, metrics, and the key space. It knows no role.

pub mod bus;
pub mod config;
pub mod denormals;
pub mod keys;
pub mod metrics;
pub mod sampling;
pub mod task;
pub mod weights;
pub mod wire;

pub use bus::{Bus, BusError, Reassembler, Responder, Subscription};
pub use config::Config;
pub use metrics::Metrics;
pub use task::Task;
