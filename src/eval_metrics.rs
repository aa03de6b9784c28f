//! The reference's test metrics (docs/reference.md §12, `evaluate.py`), exactly: per run t,
//! G_t grasps, S_t successful grasps, A_t actions, N objects; completed_t = S_t ≥ N.
//! Completion = 100·#completed/T; grasp success = 100·mean over completed runs of
//! S_t/G_t; action efficiency = 100·mean over completed runs of N/A_t; grasp-to-push
//! ratio = 100·mean over completed runs of G_t/A_t.

use serde::Serialize;

/// What one test run did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RunCounts {
    pub objects: usize,
    pub actions: usize,
    pub grasps: usize,
    pub successes: usize,
    /// The simulator went unstable during the run's last action and was restarted
    /// (docs/reference.md §10); the run ended there and counts as it stood.
    pub sim_restarted: bool,
}

impl RunCounts {
    pub fn completed(&self) -> bool {
        self.successes >= self.objects
    }
}

/// The four figures, in percent; None where no run completed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TestMetrics {
    pub runs: usize,
    pub completion: f64,
    pub grasp_success: Option<f64>,
    pub action_efficiency: Option<f64>,
    pub grasp_to_push_ratio: Option<f64>,
    /// Runs that ended in a simulator restart (included in the figures above).
    pub sim_restarts: usize,
}

pub fn metrics(runs: &[RunCounts]) -> TestMetrics {
    let done: Vec<&RunCounts> = runs.iter().filter(|r| r.completed()).collect();
    let mean = |f: &dyn Fn(&RunCounts) -> f64| -> Option<f64> {
        (!done.is_empty())
            .then(|| 100.0 * done.iter().map(|r| f(r)).sum::<f64>() / done.len() as f64)
    };
    TestMetrics {
        runs: runs.len(),
        completion: if runs.is_empty() {
            0.0
        } else {
            100.0 * done.len() as f64 / runs.len() as f64
        },
        grasp_success: mean(&|r| r.successes as f64 / r.grasps.max(1) as f64),
        action_efficiency: mean(&|r| r.objects as f64 / r.actions.max(1) as f64),
        grasp_to_push_ratio: mean(&|r| r.grasps as f64 / r.actions.max(1) as f64),
        sim_restarts: runs.iter().filter(|r| r.sim_restarted).count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two completed runs and one failed one, by hand.
    #[test]
    fn formulas_of_evaluate_py() {
        let runs = [
            RunCounts {
                objects: 4,
                actions: 5,
                grasps: 5,
                successes: 4,
                ..Default::default()
            },
            RunCounts {
                objects: 4,
                actions: 8,
                grasps: 6,
                successes: 4,
                ..Default::default()
            },
            RunCounts {
                objects: 4,
                actions: 11,
                grasps: 11,
                successes: 1,
                ..Default::default()
            },
        ];
        let m = metrics(&runs);
        assert!((m.completion - 200.0 / 3.0).abs() < 1e-9);
        assert!((m.grasp_success.unwrap() - 100.0 * (0.8 + 4.0 / 6.0) / 2.0).abs() < 1e-9);
        assert!((m.action_efficiency.unwrap() - 100.0 * (0.8 + 0.5) / 2.0).abs() < 1e-9);
        assert!((m.grasp_to_push_ratio.unwrap() - 100.0 * (1.0 + 0.75) / 2.0).abs() < 1e-9);
        assert_eq!(metrics(&runs[2..]).grasp_success, None);
    }
}
