//! `armada eval --task pick-place`: seeded test episodes of a trained SAC policy (the
//! mean action), the scripted expert (`--policy heuristic`; in hybrid mode it approaches
//! and the scripted controller takes over as for a policy) or uniform random actions,
//! in hybrid or pure mode, with the panels of seed 001's Fig. 10 as PNG, `report.md`,
//! `metrics.json` and `episodes.jsonl`.

use super::report::{Evaluated, write_report};
use crate::cli::{CommonArgs, EvalArgs, EvalPolicy, ModeArg};
use crate::plots::{Series, bar_chart, line_chart, point_chart};
use anyhow::{Context, bail};
use armada_actor::eval::pick_place::{EpisodePolicy, EpisodeSpec};
use armada_actor::eval::pick_place_metrics::{EpisodeOutcome, PickPlaceMetrics, summarise};
use armada_actor::eval::{PickPlaceTest, evaluate};
use armada_core::Task;
use armada_core::config::{Config, PickPlaceMode};
use armada_nets::sac::{SacPolicy, named_vars};
use armada_nets::{Checkpoint, NetworkId, checkpoint, default_device};
use plotters::style::RGBColor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::io::Write;
use std::path::Path;

/// Seed 001's hybrid figures (§V, Fig. 10) for the report.
const PUBLISHED: &str =
    "| seed 001, hybrid RL/manual (2025) | 100.0 | 100.0 | ≈ 275 | ≈ 6 | < 5 (9.6 in its log) |\n";

/// Loads the actor of a pick-place SAC checkpoint ([`checkpoint::SacLayout::ACTOR`]).
fn load_policy(cfg: &mut Config, dir: &Path) -> anyhow::Result<SacPolicy> {
    let found =
        Checkpoint::find(dir)?.with_context(|| format!("no checkpoint in {}", dir.display()))?;
    let c = Checkpoint::load(&found)?;
    if c.meta.task != Task::PickPlace.as_str() {
        bail!(
            "{} is a {} checkpoint, not pick-place",
            found.display(),
            c.meta.task
        );
    }
    cfg.net.pick_place.extractor = match NetworkId::parse(Task::PickPlace, &c.meta.network) {
        Some(NetworkId::PickPlace(extractor)) => extractor,
        _ => bail!(
            "{}: unknown pick-place network `{}`",
            found.display(),
            c.meta.network
        ),
    };
    let spec =
        armada_nets::SacSpec::from_config(&cfg.net.pick_place, cfg.sim.pick_place.image_size);
    let policy = SacPolicy::new(&spec, cfg.run.seed, &default_device())?;
    let actor = checkpoint::part(&c.model, checkpoint::SacLayout::ACTOR);
    checkpoint::assign(
        &named_vars(&policy.vars),
        &actor,
        &found.display().to_string(),
    )?;
    eprintln!(
        "policy: {} from {} (update {})",
        c.meta.network,
        found.display(),
        c.meta.updates
    );
    Ok(policy)
}

pub fn run(mut cfg: Config, common: &CommonArgs, args: &EvalArgs) -> anyhow::Result<Evaluated> {
    if let Some(k) = args.objects {
        cfg.sim.pick_place.num_objects = k;
    }
    if let Some(m) = args.mode {
        cfg.sim.pick_place.mode = match m {
            ModeArg::Hybrid => PickPlaceMode::Hybrid,
            ModeArg::Pure => PickPlaceMode::Pure,
        };
    }
    cfg.validate()?;
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let seed = common.seed.unwrap_or(cfg.run.seed);
    let (name, mut policy) = match args.policy {
        EvalPolicy::Learned => {
            let dir = args
                .checkpoint
                .as_ref()
                .context("--checkpoint DIR is needed for the learned policy")?;
            let p = load_policy(&mut cfg, dir)?;
            (
                "learned (SAC, mean action)",
                EpisodePolicy::Learned(Box::new(p)),
            )
        }
        EvalPolicy::Heuristic => ("scripted expert", EpisodePolicy::Expert),
        EvalPolicy::Random => (
            "random",
            EpisodePolicy::Random(Box::new(ChaCha8Rng::seed_from_u64(seed ^ 0x5eed))),
        ),
        EvalPolicy::GraspOnly => bail!("--policy grasp-only is a push-grasp baseline"),
        EvalPolicy::MaskedGrasp => bail!("--policy masked-grasp is a push-grasp baseline"),
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let sim = cfg.sim.pick_place.clone();
    let mode = match sim.mode {
        PickPlaceMode::Hybrid => "hybrid",
        PickPlaceMode::Pure => "pure",
    };
    let mut log = std::fs::File::create(args.out.join("episodes.jsonl"))?;
    let spec = EpisodeSpec {
        sim: sim.clone(),
        episodes: args.episodes,
        seed,
    };
    let mut on_episode = |o: &EpisodeOutcome, all: &[EpisodeOutcome]| -> anyhow::Result<()> {
        writeln!(log, "{}", serde_json::to_string(o)?)?;
        if all.len().is_multiple_of(10) || all.len() == args.episodes {
            let wins = all.iter().filter(|o| o.success).count();
            eprintln!(
                "{}/{} episodes, {wins} successful ({:.1}%)",
                all.len(),
                args.episodes,
                100.0 * wins as f64 / all.len() as f64
            );
        }
        Ok(())
    };
    let outcomes = evaluate(
        &mut PickPlaceTest::new(&spec, &mut policy)?,
        &mut |_| Ok(()),
        &mut on_episode,
        &crate::smoke::expired,
    )?;
    let m = summarise(&outcomes);
    let json = serde_json::json!({
        "task": "pick-place",
        "policy": name,
        "mode": mode,
        "objects": sim.num_objects,
        "object_source": format!("{:?}", sim.object_source).to_lowercase(),
        "seed": seed,
        "checkpoint": args.checkpoint.as_ref().map(|p| p.display().to_string()),
        "metrics": m,
    });
    let pictures = if args.no_pictures {
        vec![]
    } else {
        draw_panels(&args.out, &outcomes, &m, sim.lift_height)?
    };
    write_report(&args.out, &json, &report(&m, name, mode, &json, &pictures))?;
    Ok(Evaluated {
        json: json["metrics"].clone(),
        summary: format!(
            "success {:.1}%, grasp {:.1}%, stages {:?}; report in {}",
            m.success_rate,
            m.grasp_success,
            m.max_stage_counts,
            args.out.join("report.md").display()
        ),
    })
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".into(), |v| format!("{v:.digits$}"))
}

fn report(
    m: &PickPlaceMetrics,
    policy: &str,
    mode: &str,
    json: &serde_json::Value,
    pictures: &[(&str, String)],
) -> String {
    let mut md = format!(
        "# Pick-place evaluation\n\nPolicy: {policy}; mode: {mode}; {} object(s) per episode; object positions from {}; {} episodes; seed {}.\n\n",
        json["objects"],
        json["object_source"].as_str().unwrap_or("?"),
        m.episodes,
        json["seed"]
    );
    md += "| | success % | grasp % | mean return | policy steps to success | lift height cm (mean) |\n|---|---|---|---|---|---|\n";
    md += &format!(
        "| Armada (this run) | {:.1} | {:.1} | {:.1} | {} | {:.1} (max {:.1}) |\n",
        m.success_rate,
        m.grasp_success,
        m.mean_return,
        opt(m.mean_policy_steps_to_success, 1),
        m.mean_lift_height_cm,
        m.max_lift_height_cm
    );
    md += PUBLISHED;
    md += &format!(
        "\nMaximum stage reached (0 approach, 1 descent, 2 grasp, 3 lift, 4 success): {:?} episodes. Time to success {} s of simulated time (mean over successful episodes); hand RMS jerk {:.1} m/s³ (mean; lower is smoother); {} object(s) left the trays.\n\n",
        m.max_stage_counts,
        opt(m.mean_time_to_success_s, 2),
        m.mean_rms_jerk,
        m.objects_lost
    );
    for (title, file) in pictures {
        md += &format!("![{title}]({file})\n\n");
    }
    md += "Per-episode outcomes: `episodes.jsonl`; all figures: `metrics.json`.\n";
    md
}

/// The panels of seed 001's Fig. 10: (a) return, (b) success rate, (c) final stage,
/// (d) lift height, (e) time to success, (f) smoothness, (g) maximum-stage histogram.
fn draw_panels(
    out: &Path,
    eps: &[EpisodeOutcome],
    m: &PickPlaceMetrics,
    lift_threshold: f64,
) -> anyhow::Result<Vec<(&'static str, String)>> {
    let x = |e: &EpisodeOutcome| e.episode as f64 + 1.0;
    let range = |v: &[(f64, f64)]| {
        let lo = v.iter().map(|p| p.1).fold(0.0f64, f64::min);
        let hi = v.iter().map(|p| p.1).fold(1.0f64, f64::max);
        (lo * 1.1, hi * 1.1)
    };
    let mut files = vec![];
    let returns: Vec<_> = eps.iter().map(|e| (x(e), e.episode_return)).collect();
    point_chart(
        &out.join("a_return.png"),
        "(a) episode return",
        "episode",
        "return",
        range(&returns),
        &returns,
        &[],
    )?;
    files.push(("(a) episode return", "a_return.png".to_string()));
    let mut wins = 0;
    let rate: Vec<_> = eps
        .iter()
        .map(|e| {
            wins += e.success as usize;
            (x(e), wins as f64 / x(e))
        })
        .collect();
    line_chart(
        &out.join("b_success_rate.png"),
        "(b) success rate (cumulative)",
        "episode",
        "success rate",
        (0.0, 1.05),
        &[Series {
            name: "success rate",
            points: rate,
            colour: RGBColor(31, 119, 180),
        }],
    )?;
    files.push(("(b) success rate", "b_success_rate.png".to_string()));
    let stages: Vec<_> = eps.iter().map(|e| (x(e), e.final_stage as f64)).collect();
    point_chart(
        &out.join("c_final_stage.png"),
        "(c) stage at the end of each episode",
        "episode",
        "stage",
        (-0.2, 4.4),
        &stages,
        &[],
    )?;
    files.push(("(c) final stage", "c_final_stage.png".to_string()));
    let lifts: Vec<_> = eps
        .iter()
        .map(|e| (x(e), 100.0 * e.lift_height_m))
        .collect();
    let hi = lifts
        .iter()
        .map(|p| p.1)
        .fold(100.0 * lift_threshold, f64::max)
        * 1.2;
    point_chart(
        &out.join("d_lift_height.png"),
        "(d) lift height of the held object",
        "episode",
        "lift height (cm)",
        (0.0, hi),
        &lifts,
        &[("lift threshold", 100.0 * lift_threshold)],
    )?;
    files.push(("(d) lift height", "d_lift_height.png".to_string()));
    let times: Vec<_> = eps
        .iter()
        .filter_map(|e| e.time_to_success_s.map(|t| (x(e), t)))
        .collect();
    point_chart(
        &out.join("e_time_to_success.png"),
        "(e) time to success (successful episodes)",
        "episode",
        "simulated seconds",
        range(&times),
        &times,
        &[],
    )?;
    files.push(("(e) time to success", "e_time_to_success.png".to_string()));
    let jerk: Vec<_> = eps.iter().map(|e| (x(e), e.rms_jerk)).collect();
    point_chart(
        &out.join("f_smoothness.png"),
        "(f) motion smoothness: RMS jerk of the hand",
        "episode",
        "RMS jerk (m/s³)",
        range(&jerk),
        &jerk,
        &[],
    )?;
    files.push(("(f) smoothness", "f_smoothness.png".to_string()));
    let labels: Vec<String> = ["0 approach", "1 descent", "2 grasp", "3 lift", "4 success"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let counts: Vec<f64> = m.max_stage_counts.iter().map(|&c| c as f64).collect();
    bar_chart(
        &out.join("g_max_stage.png"),
        "(g) maximum stage reached",
        "stage",
        "episodes",
        &labels,
        &counts,
    )?;
    files.push(("(g) maximum stage", "g_max_stage.png".to_string()));
    Ok(files)
}
