//! Why an evaluation stopped.

use crate::tasks::push_grasp::EnvError;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum EvalError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("network: {0}")]
    Net(#[from] candle_core::Error),
    #[error("heightmap: {0}")]
    Observation(String),
    #[error("{0}")]
    Policy(String),
}
