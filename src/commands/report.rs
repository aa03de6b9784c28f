//! `armada report --run DIR`: a training run's logs as learning curves (PNG) and a
//! `report.md` with the run's configuration and final figures.

use crate::action_log::{plot_curve, read};
use crate::cli::{CommonArgs, ReportArgs};
use crate::episode_log::Curves;
use crate::plots::{Series, line_chart};
use anyhow::{Context, bail};
use plotters::style::RGBColor;
use std::io::BufRead;

pub fn run(_common: &CommonArgs, args: &ReportArgs) -> anyhow::Result<()> {
    let run = &args.run;
    if !run.is_dir() {
        bail!("{} is not a run folder", run.display());
    }
    let mut logs: Vec<_> = std::fs::read_dir(run)
        .with_context(|| format!("cannot list {}", run.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("actions") && n.ends_with(".jsonl"))
        })
        .collect();
    logs.sort();
    let episodes = run.join("episodes.jsonl");
    if logs.is_empty() && !episodes.is_file() {
        bail!(
            "{} holds neither a push-grasp actions*.jsonl nor a pick-place episodes.jsonl log",
            run.display()
        );
    }
    let plots = run.join("plots");
    let mut md = format!("# Training report: {}\n\n", run.display());
    if episodes.is_file() {
        md += &pick_place_section(&episodes, &plots)?;
    }
    if !logs.is_empty() {
        md += "| log | actions | grasps | grasp success (last window) | push-then-grasp | episodes | cleared | ε |\n|---|---|---|---|---|---|---|---|\n";
        for log in &logs {
            let s = read(log, args.window)?;
            let name = log
                .file_stem()
                .and_then(|n| n.to_str())
                .unwrap_or("actions");
            let png = plots.join(format!("{name}_curve.png"));
            plot_curve(&s, &png, args.window)?;
            md += &format!(
                "| {name} | {} | {} | {:.1}% ({} grasps) | {:.1}% | {} | {} | {:.3} |\n",
                s.actions,
                s.grasps,
                100.0 * s.grasp_success(),
                s.grasps_in_window(),
                100.0 * s.push_then_grasp(),
                s.episodes,
                s.clears,
                s.epsilon
            );
            eprintln!("{}", png.display());
        }
        md += "\n";
    }
    for log in &logs {
        let name = log
            .file_stem()
            .and_then(|n| n.to_str())
            .unwrap_or("actions");
        md += &format!("![{name}](plots/{name}_curve.png)\n\n");
    }
    let learner = run.join("learner.jsonl");
    if learner.is_file() {
        let f = std::fs::File::open(&learner)?;
        let mut loss = vec![];
        let mut q = vec![];
        for line in std::io::BufReader::new(f).lines() {
            let Ok(line) = line else { break };
            let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
                continue;
            };
            if let (Some(u), Some(l), Some(m)) = (
                v["update"].as_f64(),
                // push-grasp: the Huber loss; pick-place: SAC's critic loss.
                v["loss"].as_f64().or(v["critic_loss"].as_f64()),
                v["mean_q"].as_f64(),
            ) {
                loss.push((u, l));
                q.push((u, m));
            }
        }
        // Smooth over 50 updates so the curve is readable.
        let smooth = |v: &[(f64, f64)]| -> Vec<(f64, f64)> {
            v.iter()
                .enumerate()
                .map(|(i, &(x, _))| {
                    let w = &v[i.saturating_sub(49)..=i];
                    (x, w.iter().map(|p| p.1).sum::<f64>() / w.len() as f64)
                })
                .collect()
        };
        let (ls, qs) = (smooth(&loss), smooth(&q));
        let hi = ls.iter().chain(&qs).map(|p| p.1).fold(0.1f64, f64::max) * 1.1;
        let lo = qs.iter().map(|p| p.1).fold(0.0f64, f64::min);
        let png = plots.join("learner.png");
        line_chart(
            &png,
            "Learner",
            "updates",
            "value (mean of 50 updates)",
            (lo, hi),
            &[
                Series {
                    name: "loss",
                    points: ls,
                    colour: RGBColor(214, 39, 40),
                },
                Series {
                    name: "mean Q(s, a)",
                    points: qs,
                    colour: RGBColor(44, 160, 44),
                },
            ],
        )?;
        md += &format!(
            "Learner: {} updates, final loss (mean of the last 50) {:.4}.\n\n![learner](plots/learner.png)\n\n",
            loss.len(),
            loss.iter().rev().take(50).map(|p| p.1).sum::<f64>() / loss.len().clamp(1, 50) as f64
        );
        eprintln!("{}", png.display());
    }
    for cfg in ["config-train.toml", "config-learner.toml"] {
        if let Ok(text) = std::fs::read_to_string(run.join(cfg)) {
            md += &format!("## Configuration ({cfg})\n\n```toml\n{text}```\n");
            break;
        }
    }
    let out = run.join("report.md");
    std::fs::write(&out, md).with_context(|| format!("cannot write {}", out.display()))?;
    eprintln!("{}", out.display());
    Ok(())
}

/// Pick-place: success rate, return and stage reached against environment steps.
fn pick_place_section(
    episodes: &std::path::Path,
    plots: &std::path::Path,
) -> anyhow::Result<String> {
    let c = Curves::read(episodes)?;
    c.draw(plots)?;
    let last = c.points.last();
    let mut md = "## Pick-place training\n\n| environment steps | episodes | demonstrations | success (last 100 policy episodes) | mean maximum stage (last 100) |\n|---|---|---|---|---|\n".to_string();
    md += &format!(
        "| {} | {} | {} | {:.1}% ({} episodes) | {:.2} |\n\n",
        c.steps(),
        c.episodes,
        c.demos,
        100.0 * c.success_rate(),
        c.window_len(),
        last.map_or(0.0, |p| p.mean_max_stage)
    );
    if !c.points.is_empty() {
        for name in ["success_rate", "episode_return", "stage_reached"] {
            md += &format!("![{name}](plots/{name}.png)\n\n");
            eprintln!("{}", plots.join(format!("{name}.png")).display());
        }
    }
    Ok(md)
}
