//! Pick-place evaluation figures (the panels of seed 001's Fig. 10): per-episode
//! outcomes and their summary. Pure functions, tested by hand below.

use nalgebra::Vector3;
use serde::Serialize;

/// One evaluated episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeOutcome {
    pub episode: usize,
    pub seed: u64,
    pub success: bool,
    /// Both fingers held an object at some point.
    pub grasped: bool,
    pub max_stage: u8,
    /// Stage of the target when the episode ended.
    pub final_stage: u8,
    /// Highest lift of a held object above its start, metres.
    pub lift_height_m: f64,
    /// Control steps (policy and scripted) and the policy's share of them.
    pub control_steps: usize,
    pub policy_steps: usize,
    /// Seconds of simulated time to success (control steps / control rate).
    pub time_to_success_s: Option<f64>,
    /// Root-mean-square jerk of the hand path, m/s³ (lower is smoother).
    pub rms_jerk: f64,
    pub episode_return: f64,
    /// Objects released in the destination tray (several-object episodes) and objects
    /// that left the trays.
    pub objects_delivered: usize,
    pub objects_lost: usize,
}

/// Root-mean-square jerk of positions sampled every `dt` seconds: the third finite
/// difference over dt³. Fewer than four samples: 0.
pub fn rms_jerk(path: &[Vector3<f64>], dt: f64) -> f64 {
    if path.len() < 4 || dt <= 0.0 {
        return 0.0;
    }
    let sum: f64 = path
        .windows(4)
        .map(|w| ((w[3] - 3.0 * w[2] + 3.0 * w[1] - w[0]) / dt.powi(3)).norm_squared())
        .sum();
    (sum / (path.len() - 3) as f64).sqrt()
}

/// The summary of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PickPlaceMetrics {
    pub episodes: usize,
    /// Percentages.
    pub success_rate: f64,
    pub grasp_success: f64,
    /// Episodes whose maximum stage was 0, 1, 2, 3, 4.
    pub max_stage_counts: [usize; 5],
    pub mean_lift_height_cm: f64,
    pub max_lift_height_cm: f64,
    /// Over successful episodes (None without one).
    pub mean_time_to_success_s: Option<f64>,
    pub mean_policy_steps_to_success: Option<f64>,
    pub mean_rms_jerk: f64,
    pub mean_return: f64,
    pub objects_lost: usize,
}

pub fn summarise(eps: &[EpisodeOutcome]) -> PickPlaceMetrics {
    let n = eps.len().max(1) as f64;
    let pct = |k: usize| 100.0 * k as f64 / n;
    let mut counts = [0usize; 5];
    for e in eps {
        counts[e.max_stage.min(4) as usize] += 1;
    }
    let wins: Vec<&EpisodeOutcome> = eps.iter().filter(|e| e.success).collect();
    let mean_of = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    PickPlaceMetrics {
        episodes: eps.len(),
        success_rate: pct(wins.len()),
        grasp_success: pct(eps.iter().filter(|e| e.grasped).count()),
        max_stage_counts: counts,
        mean_lift_height_cm: 100.0 * eps.iter().map(|e| e.lift_height_m).sum::<f64>() / n,
        max_lift_height_cm: 100.0 * eps.iter().map(|e| e.lift_height_m).fold(0.0, f64::max),
        mean_time_to_success_s: mean_of(wins.iter().filter_map(|e| e.time_to_success_s).collect()),
        mean_policy_steps_to_success: mean_of(wins.iter().map(|e| e.policy_steps as f64).collect()),
        mean_rms_jerk: eps.iter().map(|e| e.rms_jerk).sum::<f64>() / n,
        mean_return: eps.iter().map(|e| e.episode_return).sum::<f64>() / n,
        objects_lost: eps.iter().map(|e| e.objects_lost).sum(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(success: bool, stage: u8, lift: f64, policy: usize, t: Option<f64>) -> EpisodeOutcome {
        EpisodeOutcome {
            episode: 0,
            seed: 0,
            success,
            grasped: stage >= 2,
            max_stage: stage,
            final_stage: stage,
            lift_height_m: lift,
            control_steps: 10,
            policy_steps: policy,
            time_to_success_s: t,
            rms_jerk: 2.0,
            episode_return: if success { 600.0 } else { 0.0 },
            objects_delivered: 0,
            objects_lost: 0,
        }
    }

    #[test]
    fn jerk_of_a_cubic_path_by_hand() {
        // p(t) = t³ x̂ sampled at dt = 0.5: the third difference is 6·dt³, so jerk = 6.
        let path: Vec<_> = (0..6)
            .map(|k| Vector3::new((0.5 * k as f64).powi(3), 0.0, 0.0))
            .collect();
        assert!((rms_jerk(&path, 0.5) - 6.0).abs() < 1e-9);
        // A straight line at constant speed has none; too short a path is 0.
        let line: Vec<_> = (0..5).map(|k| Vector3::new(k as f64, 2.0, 0.0)).collect();
        assert!(rms_jerk(&line, 0.05).abs() < 1e-6);
        assert_eq!(rms_jerk(&line[..3], 0.05), 0.0);
    }

    #[test]
    fn summary_by_hand() {
        let eps = [
            ep(true, 4, 0.06, 5, Some(2.0)),
            ep(true, 4, 0.08, 7, Some(3.0)),
            ep(false, 2, 0.01, 40, None),
            ep(false, 0, 0.0, 40, None),
        ];
        let m = summarise(&eps);
        assert_eq!(m.episodes, 4);
        assert_eq!(m.success_rate, 50.0);
        assert_eq!(m.grasp_success, 75.0);
        assert_eq!(m.max_stage_counts, [1, 0, 1, 0, 2]);
        assert!((m.mean_lift_height_cm - 3.75).abs() < 1e-9);
        assert!((m.max_lift_height_cm - 8.0).abs() < 1e-9);
        assert_eq!(m.mean_time_to_success_s, Some(2.5));
        assert_eq!(m.mean_policy_steps_to_success, Some(6.0));
        assert_eq!(m.mean_return, 300.0);
        let none = summarise(&[ep(false, 1, 0.0, 40, None)]);
        assert_eq!(none.mean_time_to_success_s, None);
    }
}
