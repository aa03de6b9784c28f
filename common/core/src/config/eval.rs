//! Settings of the test protocol (`armada eval`).

use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Evaluation settings, one table per task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    #[serde(rename = "push-grasp")]
    pub push_grasp: PushGraspEvalConfig,
}

/// The per-run perturbation of preset arrangements (`armada eval --scenario`; not in
/// docs/reference.md). The reference's simulator is noisy, so its 30 runs of one
/// arrangement sample the arrangement's neighbourhood; ours is deterministic, and
/// without this 30 runs would be one run 30 times. Each run draws, seeded by the
/// evaluation seed and the run: one rigid motion of the whole arrangement (a shift and a
/// turn about its centre), a small shift and turn of every object, and depth noise on
/// every camera capture. Every draw is Gaussian, cut at two standard deviations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PushGraspEvalConfig {
    /// Perturb preset arrangements (`--no-perturb` switches it off).
    pub perturb: bool,
    /// Shift of the whole arrangement, each horizontal axis, metres.
    pub arrangement_shift_std_m: f64,
    /// Turn of the whole arrangement about its centre, degrees.
    pub arrangement_turn_std_deg: f64,
    /// Shift of each object, each horizontal axis, metres.
    pub object_shift_std_m: f64,
    /// Turn of each object about the vertical, degrees.
    pub object_turn_std_deg: f64,
    /// Depth noise of every capture, metres (sets `sim.push-grasp.depth_noise_std`).
    pub depth_noise_std_m: f64,
}

impl Default for PushGraspEvalConfig {
    fn default() -> Self {
        Self {
            perturb: true,
            arrangement_shift_std_m: 0.005,
            arrangement_turn_std_deg: 3.0,
            object_shift_std_m: 0.001,
            object_turn_std_deg: 2.0,
            depth_noise_std_m: 0.001,
        }
    }
}

impl EvalConfig {
    pub(super) fn validate(&self) -> Result<(), ConfigError> {
        let p = &self.push_grasp;
        let checks = [
            ("arrangement_shift_std_m", p.arrangement_shift_std_m, 0.05),
            ("arrangement_turn_std_deg", p.arrangement_turn_std_deg, 45.0),
            ("object_shift_std_m", p.object_shift_std_m, 0.02),
            ("object_turn_std_deg", p.object_turn_std_deg, 45.0),
            ("depth_noise_std_m", p.depth_noise_std_m, 0.01),
        ];
        for (key, v, most) in checks {
            if !(v >= 0.0 && v <= most) {
                return Err(ConfigError::Invalid {
                    key: format!("eval.push-grasp.{key}"),
                    reason: format!("must be in [0, {most}]"),
                });
            }
        }
        Ok(())
    }
}
