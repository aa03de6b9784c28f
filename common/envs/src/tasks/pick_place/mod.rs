//! Pick-place (seed 001): the Panda scene with two trays, the 26-d state, staged
//! rewards, the hybrid controller, the scripted expert and stereo perception.

pub mod calibration;
pub mod env;
pub mod expert;
pub mod labels;
pub mod layout;
pub mod perception;
pub mod state;

pub use env::{PickPlaceEnv, PpObservation, PpStep, StepInfo};
pub use perception::{Detector, ObjectEstimate, StereoRig};
pub use state::{ACTION_DIM, STATE_DIM};
