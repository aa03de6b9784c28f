//! The actor's errors.

use crate::tasks::push_grasp::EnvError;
use armada_bus::BusError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum RolloutError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("network: {0}")]
    Net(#[from] candle_core::Error),
    #[error("heightmap: {0}")]
    Observation(String),
    #[error("configuration: {0}")]
    Config(String),
}
