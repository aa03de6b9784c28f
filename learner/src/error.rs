//! The learner's errors: of an update (DQN's) and of the driver around it.

use armada_bus::BusError;
use armada_nets::checkpoint::CheckpointError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum DqnError {
    #[error("network: {0}")]
    Candle(#[from] candle_core::Error),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
}

#[derive(Debug, Error)]
pub enum LearnerError {
    #[error(transparent)]
    Dqn(#[from] DqnError),
    #[error("network: {0}")]
    Net(#[from] candle_core::Error),
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("checkpoint {path} is for {found}, this learner runs {expected}")]
    WrongCheckpoint {
        path: String,
        found: String,
        expected: String,
    },
    #[error("{0}")]
    Io(String),
}
