//! Evaluation as a library, for both tasks; `armada eval` parses flags, builds a policy
//! and writes the reports. One evaluator ([`evaluate`]) plays the seeded runs of either
//! task's test ([`TestRuns`]):
//!
//! - Push-grasp: the reference's test protocol ([`PushGraspTest`], docs/reference.md §11),
//!   its metrics with intervals ([`metrics`]), the per-run perturbation of preset
//!   arrangements ([`perturbed`]) and the test policies ([`TestPolicy`]: the learned
//!   network and the baselines without one).
//! - Pick-place ([`PickPlaceTest`]): seeded test episodes of the SAC actor, the scripted
//!   expert or random actions, and their summary ([`pick_place_metrics`]).

mod error;
mod evaluator;
mod metrics;
mod perturb;
pub mod pick_place;
pub mod pick_place_metrics;
mod policies;
mod protocol;

pub use error::EvalError;
pub use evaluator::{NoEvent, TestRuns, evaluate};
pub use metrics::{RunCounts, TestMetrics, metrics, wilson_95};
pub use perturb::{perturbed, test_sim};
pub use pick_place::PickPlaceTest;
pub use policies::{
    Decision, Executed, Greedy, HeuristicPolicy, MaskedGrasp, RandomAction, TestPolicy,
    greedy_decision, packed,
};
pub use protocol::{PushGraspTest, TestSpec, TestStep};
