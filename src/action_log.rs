//! The per-action log of a push-grasp run (`actions.jsonl`, one JSON object per
//! action), the progress line, and the learning-curve PNG drawn from them. On
//! `--resume` the existing log is read back so figures and curves continue.

use crate::plots::{Series, line_chart};
use crate::train_stats::{ActionSummary, TrainStats};
use anyhow::Context;
use armada_actor::ActionRecord;
use plotters::style::RGBColor;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The time `remaining` actions take at `per_s` actions per second, or the time budget
/// left (`budget_s`) where that is shorter, as "1 h 05 min" or "12 min"; None before any
/// rate is known and with no budget.
fn eta(remaining: Option<u64>, per_s: f64, budget_s: Option<f64>) -> Option<String> {
    let by_actions = remaining
        .filter(|_| per_s.is_finite() && per_s > 0.0)
        .map(|n| n as f64 / per_s);
    let secs = match (by_actions, budget_s.map(|b| b.max(0.0))) {
        (Some(a), Some(b)) => a.min(b),
        (a, b) => a.or(b)?,
    };
    let minutes = (secs / 60.0).ceil() as u64;
    Some(if minutes >= 60 {
        format!("{} h {:02} min", minutes / 60, minutes % 60)
    } else {
        format!("{minutes} min")
    })
}

pub struct ActionLog {
    path: PathBuf,
    file: std::fs::File,
    pub stats: TrainStats,
    /// Actions read back from an earlier session of this run.
    pub resumed_actions: u64,
    /// Of those, the prior actors'.
    pub resumed_prior_actions: u64,
    started: Instant,
}

/// One logged action's figures: actor, grasp, success, reset, cleared, ε, prior (logs
/// written before prior actors existed have no `prior`).
type Summary = (String, bool, bool, bool, bool, f64, bool);

fn summary(v: &serde_json::Value) -> Option<Summary> {
    Some((
        v.get("actor")?.as_str()?.to_string(),
        v.get("primitive")?.as_str()? == "grasp",
        v.get("grasp_success")?.as_bool()?,
        v.get("reset")?.as_bool()?,
        v.get("cleared")?.as_bool()?,
        v.get("epsilon")?.as_f64()?,
        v.get("prior").and_then(|p| p.as_bool()).unwrap_or(false),
    ))
}

/// Reads an action log into training figures (unreadable lines, e.g. a torn last
/// line, are skipped).
pub fn read(path: &Path, window: usize) -> anyhow::Result<TrainStats> {
    let mut stats = TrainStats::new(window);
    let f = std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    for line in std::io::BufReader::new(f).lines() {
        let Ok(line) = line else { break };
        let Some((actor, grasp, success, reset, cleared, epsilon, prior)) =
            serde_json::from_str::<serde_json::Value>(&line)
                .ok()
                .as_ref()
                .and_then(summary)
        else {
            continue;
        };
        stats.add(&ActionSummary {
            actor: &actor,
            grasp,
            success,
            reset,
            cleared,
            epsilon,
            prior,
        });
    }
    Ok(stats)
}

/// Draws the learning curve (grasp success, push-then-grasp success, ε) as PNG.
pub fn plot_curve(stats: &TrainStats, path: &Path, window: usize) -> anyhow::Result<()> {
    let c = &stats.curve;
    let pick = |f: fn(&crate::train_stats::CurvePoint) -> f64| {
        c.iter()
            .map(|p| (p.action as f64, f(p)))
            .collect::<Vec<_>>()
    };
    line_chart(
        path,
        "Push-grasp training",
        "actions",
        "rate",
        (0.0, 1.0),
        &[
            Series {
                name: &format!("grasp success (last {window} grasps)"),
                points: pick(|p| p.grasp_success),
                colour: RGBColor(31, 119, 180),
            },
            Series {
                name: "push-then-grasp success",
                points: pick(|p| p.push_then_grasp),
                colour: RGBColor(255, 127, 14),
            },
            Series {
                name: "ε",
                points: pick(|p| p.epsilon),
                colour: RGBColor(120, 120, 120),
            },
        ],
    )
}

impl ActionLog {
    /// Opens `path` for appending; with `resume`, replays its lines into the stats
    /// (unreadable lines, e.g. a torn last line, are skipped).
    pub fn open(path: &Path, window: usize, resume: bool) -> anyhow::Result<Self> {
        let mut stats = TrainStats::new(window);
        let (mut resumed, mut resumed_prior) = (0, 0);
        if resume && path.exists() {
            stats = read(path, window)?;
            resumed = stats.actions;
            resumed_prior = stats.prior_actions;
        } else if path.exists() {
            std::fs::remove_file(path)
                .with_context(|| format!("cannot replace {}", path.display()))?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(Self {
            path: path.to_owned(),
            file,
            stats,
            resumed_actions: resumed,
            resumed_prior_actions: resumed_prior,
            started: Instant::now(),
        })
    }

    pub fn record(&mut self, r: &ActionRecord) -> anyhow::Result<()> {
        let line = serde_json::to_string(r)?;
        writeln!(self.file, "{line}")
            .with_context(|| format!("cannot write {}", self.path.display()))?;
        self.stats.add(&ActionSummary {
            actor: &r.actor,
            grasp: r.primitive == "grasp",
            success: r.grasp_success,
            reset: r.reset,
            cleared: r.cleared,
            epsilon: r.epsilon,
            prior: r.prior,
        });
        Ok(())
    }

    /// Actions per second in this session.
    pub fn actions_per_s(&self) -> f64 {
        (self.stats.actions - self.resumed_actions) as f64
            / self.started.elapsed().as_secs_f64().max(1e-9)
    }

    /// One progress line; the learner's figures (updates, updates/s, loss) only where
    /// this process has them (an actor process does not: the learner prints its own).
    /// The time left counts to the action target or the time budget (`budget_s`, seconds
    /// left of `train.max_minutes`), whichever comes first.
    pub fn progress(
        &self,
        max_actions: u64,
        budget_s: Option<f64>,
        learner: Option<(u64, f64, f64)>,
    ) -> String {
        let s = &self.stats;
        let of = if max_actions > 0 {
            format!("/{max_actions}")
        } else {
            String::new()
        };
        let learner = learner.map_or(String::new(), |(updates, per_s, loss)| {
            format!("  {updates} updates ({per_s:.2}/s)  loss {loss:.4}")
        });
        let prior = if s.prior_actions > 0 {
            format!(" ({} by prior actors)", s.prior_actions)
        } else {
            String::new()
        };
        let per_s = self.actions_per_s();
        let remaining = (max_actions > 0).then(|| max_actions.saturating_sub(s.actions));
        let left =
            eta(remaining, per_s, budget_s).map_or(String::new(), |t| format!(" (about {t} left)"));
        format!(
            "[{}{of}]{prior} grasp {:5.1}% (last {} grasps)  push→grasp {:5.1}%  ε {:.3}  episodes {} (cleared {})  {per_s:.2} actions/s{left}{learner}",
            s.actions,
            100.0 * s.grasp_success(),
            s.grasps_in_window(),
            100.0 * s.push_then_grasp(),
            s.epsilon,
            s.episodes,
            s.clears,
        )
    }

    /// Draws the learning curve (grasp success, push-then-grasp success, ε) as PNG.
    pub fn plot(&self, path: &Path, window: usize) -> anyhow::Result<()> {
        plot_curve(&self.stats, path, window)
    }
}

#[cfg(test)]
mod tests {
    use super::eta;

    #[test]
    fn the_time_left_reads_in_minutes_and_hours() {
        assert_eq!(eta(Some(600), 0.0, None), None);
        assert_eq!(eta(Some(600), f64::NAN, None), None);
        assert_eq!(eta(None, 3.0, None), None);
        assert_eq!(eta(Some(0), 3.0, None).as_deref(), Some("0 min"));
        // 600 actions at 2 per second: 5 minutes.
        assert_eq!(eta(Some(600), 2.0, None).as_deref(), Some("5 min"));
        // 14 250 actions at 2.7 per second: 87.96 minutes, rounded up.
        assert_eq!(eta(Some(14_250), 2.7, None).as_deref(), Some("1 h 28 min"));
    }

    /// With `train.max_minutes` the time left is the budget's where it ends first, and
    /// the budget's alone with no action target or no rate yet.
    #[test]
    fn the_time_left_stops_at_the_time_budget() {
        assert_eq!(
            eta(Some(14_250), 2.7, Some(1200.0)).as_deref(),
            Some("20 min")
        );
        assert_eq!(eta(Some(600), 2.0, Some(3600.0)).as_deref(), Some("5 min"));
        assert_eq!(eta(None, 2.0, Some(90.0)).as_deref(), Some("2 min"));
        assert_eq!(eta(Some(600), 0.0, Some(90.0)).as_deref(), Some("2 min"));
        assert_eq!(eta(None, 2.0, Some(-5.0)).as_deref(), Some("0 min"));
    }
}
