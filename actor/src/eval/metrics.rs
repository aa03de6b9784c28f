//! The reference's test metrics (docs/reference.md §12, `evaluate.py`), exactly: per run t,
//! G_t grasps, S_t successful grasps, A_t actions, N objects; completed_t = S_t ≥ N.
//! Completion = 100·#completed/T; grasp success = 100·mean over completed runs of
//! S_t/G_t; action efficiency = 100·mean over completed runs of N/A_t; grasp-to-push
//! ratio = 100·mean over completed runs of G_t/A_t.
//!
//! Beside them (not in `evaluate.py`): the raw grasp success over every run, failed
//! ones included (Σ S_t / Σ G_t; the reference's figure ignores the runs that failed),
//! and 95% Wilson intervals of the completion and the raw grasp success, with the
//! counts they come from.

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

/// A 95% Wilson score interval of `k` successes in `n` trials, in percent; None for
/// n = 0.
pub fn wilson_95(k: usize, n: usize) -> Option<[f64; 2]> {
    if n == 0 {
        return None;
    }
    let (z, n_f) = (1.959_963_984_540_054_f64, n as f64);
    let p = k as f64 / n_f;
    let z2n = z * z / n_f;
    let centre = (p + z2n / 2.0) / (1.0 + z2n);
    let half = z * (p * (1.0 - p) / n_f + z2n / (4.0 * n_f)).sqrt() / (1.0 + z2n);
    Some([
        100.0 * (centre - half).max(0.0),
        100.0 * (centre + half).min(1.0),
    ])
}

/// The four figures, in percent; None where no run completed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TestMetrics {
    pub runs: usize,
    /// Runs that completed (completion = completed / runs).
    pub completed: usize,
    pub completion: f64,
    /// 95% Wilson interval of the completion, percent.
    pub completion_ci95: Option<[f64; 2]>,
    /// Grasps and successful grasps over every run, failed runs included.
    pub grasps: usize,
    pub successes: usize,
    /// 100 · successes / grasps over every run (None without grasps), and its 95%
    /// Wilson interval.
    pub raw_grasp_success: Option<f64>,
    pub raw_grasp_success_ci95: Option<[f64; 2]>,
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
    let grasps = runs.iter().map(|r| r.grasps).sum::<usize>();
    let successes = runs.iter().map(|r| r.successes).sum::<usize>();
    TestMetrics {
        runs: runs.len(),
        completed: done.len(),
        completion_ci95: wilson_95(done.len(), runs.len()),
        grasps,
        successes,
        raw_grasp_success: (grasps > 0).then(|| 100.0 * successes as f64 / grasps as f64),
        raw_grasp_success_ci95: wilson_95(successes, grasps),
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
        assert_eq!((m.completed, m.grasps, m.successes), (2, 22, 9));
        assert!((m.raw_grasp_success.unwrap() - 100.0 * 9.0 / 22.0).abs() < 1e-9);
    }

    /// Known Wilson intervals (z = 1.96): 0/30, 30/30, 15/30, 27/30.
    #[test]
    fn wilson_intervals() {
        let close =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 0.01 && (a[1] - b[1]).abs() < 0.01;
        assert!(close(wilson_95(0, 30).unwrap(), [0.0, 11.35]));
        assert!(close(wilson_95(30, 30).unwrap(), [88.65, 100.0]));
        assert!(close(wilson_95(15, 30).unwrap(), [33.15, 66.85]));
        assert!(close(wilson_95(27, 30).unwrap(), [74.38, 96.54]));
        assert_eq!(wilson_95(0, 0), None);
    }
}
