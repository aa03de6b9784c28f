//! A pick-place training run's `episodes.jsonl` as learning curves: success rate over
//! the last 100 policy episodes, episode return and the stage reached, against
//! environment steps. Used by `train --task pick-place` (as it goes) and `report`.

use crate::plots::{Series, line_chart};
use anyhow::Context;
use plotters::style::RGBColor;
use std::collections::VecDeque;
use std::path::Path;

/// Policy episodes in the moving windows.
pub const WINDOW: usize = 100;

/// One point per policy episode (demonstrations are left out of the rates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    /// Environment steps of all actors when the episode ended.
    pub steps: f64,
    /// Success rate over the last `WINDOW` policy episodes.
    pub success_rate: f64,
    pub episode_return: f64,
    /// Mean maximum stage over the last `WINDOW` policy episodes.
    pub mean_max_stage: f64,
}

/// Folds episodes into the curves as they arrive.
#[derive(Debug, Default)]
pub struct Curves {
    success: VecDeque<bool>,
    stage: VecDeque<u8>,
    /// Per actor: steps of its earlier sessions (a resumed actor counts from 0 again)
    /// and its count in the current one.
    per_actor_steps: Vec<(String, u64, u64)>,
    pub points: Vec<CurvePoint>,
    pub episodes: u64,
    pub demos: u64,
}

impl Curves {
    /// Adds one episode record (the JSON of `EpisodeRecord`); returns false for a record
    /// that is not one.
    pub fn add(&mut self, r: &serde_json::Value) -> bool {
        let (Some(actor), Some(env_steps), Some(success)) = (
            r["actor"].as_str(),
            r["env_steps"].as_u64(),
            r["success"].as_bool(),
        ) else {
            return false;
        };
        self.episodes += 1;
        match self.per_actor_steps.iter_mut().find(|(a, _, _)| a == actor) {
            Some(s) => {
                if env_steps < s.2 {
                    s.1 += s.2;
                }
                s.2 = env_steps;
            }
            None => self.per_actor_steps.push((actor.to_string(), 0, env_steps)),
        }
        if r["demo"].as_bool().unwrap_or(false) {
            self.demos += 1;
            return true;
        }
        let stage = r["max_stage"].as_u64().unwrap_or(0).min(4) as u8;
        self.success.push_back(success);
        if self.success.len() > WINDOW {
            self.success.pop_front();
        }
        self.stage.push_back(stage);
        if self.stage.len() > WINDOW {
            self.stage.pop_front();
        }
        self.points.push(CurvePoint {
            steps: self.steps() as f64,
            success_rate: self.success_rate(),
            episode_return: r["episode_return"].as_f64().unwrap_or(0.0),
            mean_max_stage: self.stage.iter().map(|&s| s as f64).sum::<f64>()
                / self.stage.len() as f64,
        });
        true
    }

    /// Success rate over the last `WINDOW` policy episodes (0 before any).
    pub fn success_rate(&self) -> f64 {
        self.success.iter().filter(|s| **s).count() as f64 / self.success.len().max(1) as f64
    }

    /// Policy episodes in the current window.
    pub fn window_len(&self) -> usize {
        self.success.len()
    }

    /// Environment steps of all actors so far.
    pub fn steps(&self) -> u64 {
        self.per_actor_steps.iter().map(|s| s.1 + s.2).sum()
    }

    /// Reads a whole `episodes.jsonl` (lines that do not parse are skipped).
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut c = Self::default();
        for line in text.lines() {
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(line) {
                c.add(&v);
            }
        }
        Ok(c)
    }

    /// `success_rate.png`, `episode_return.png` and `stage_reached.png` in `dir`.
    pub fn draw(&self, dir: &Path) -> anyhow::Result<()> {
        let p = &self.points;
        if p.is_empty() {
            return Ok(());
        }
        std::fs::create_dir_all(dir)?;
        line_chart(
            &dir.join("success_rate.png"),
            "pick-place: success rate over the last 100 policy episodes",
            "environment steps",
            "success rate",
            (0.0, 1.0),
            &[Series {
                name: "success",
                points: p.iter().map(|c| (c.steps, c.success_rate)).collect(),
                colour: RGBColor(31, 119, 180),
            }],
        )?;
        let lo = p.iter().map(|c| c.episode_return).fold(0.0, f64::min);
        let hi = p.iter().map(|c| c.episode_return).fold(1.0, f64::max);
        line_chart(
            &dir.join("episode_return.png"),
            "pick-place: episode return",
            "environment steps",
            "return",
            (lo, hi),
            &[Series {
                name: "return",
                points: p.iter().map(|c| (c.steps, c.episode_return)).collect(),
                colour: RGBColor(214, 39, 40),
            }],
        )?;
        line_chart(
            &dir.join("stage_reached.png"),
            "pick-place: maximum stage reached (mean over the last 100 policy episodes)",
            "environment steps",
            "stage (0 approach … 4 success)",
            (0.0, 4.0),
            &[Series {
                name: "mean maximum stage",
                points: p.iter().map(|c| (c.steps, c.mean_max_stage)).collect(),
                colour: RGBColor(44, 160, 44),
            }],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_leave_out_demonstrations_and_sum_actor_steps() {
        let mut c = Curves::default();
        let rec = |actor: &str, steps: u64, success: bool, stage: u8, demo: bool| {
            serde_json::json!({"actor": actor, "env_steps": steps, "success": success,
                "max_stage": stage, "demo": demo, "episode_return": 1.0})
        };
        assert!(c.add(&rec("actor-0", 50, true, 4, true)));
        assert!(c.add(&rec("actor-0", 90, false, 1, false)));
        assert!(c.add(&rec("actor-1", 30, true, 4, false)));
        assert!(!c.add(&serde_json::json!({"nothing": 1})));
        assert_eq!((c.episodes, c.demos, c.window_len()), (3, 1, 2));
        assert_eq!(c.success_rate(), 0.5);
        assert_eq!(c.steps(), 120);
        let last = c.points.last().unwrap();
        assert_eq!((last.steps, last.mean_max_stage), (120.0, 2.5));
        for i in 0..150 {
            c.add(&rec("actor-1", 40 + i, false, 0, false));
        }
        assert_eq!(c.window_len(), WINDOW);
        assert_eq!(c.success_rate(), 0.0);
        // A resumed actor counts from 0 again: its steps add to the earlier session's.
        let before = c.steps();
        c.add(&rec("actor-0", 10, false, 0, false));
        assert_eq!(c.steps(), before + 10);
    }
}
