//! `armada train --task pick-place` end to end with a small SAC batch: demonstrations
//! and policy episodes through the in-process replay and learner; the episode log,
//! checkpoint and curves land in the run folder; `--resume` continues the update count.
//! Then the same roles as separate processes (`replay`, `learner --task pick-place`,
//! `actor --task pick-place`) over loopback: the actor acts with broadcast weights.

use armada_tests::{Proc, free_port, http_get, logged_metrics_addr, records, wait_for};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_armada");

fn settings() -> Vec<String> {
    [
        "learner.pick-place.batch_size=16",
        "learner.pick-place.learning_starts=20",
        "replay.pick-place.min_size_to_sample=16",
        "replay.pick-place.samples_per_insert=16",
        "learner.broadcast_every=2",
        "learner.checkpoint_interval_s=1",
        "train.progress_every=1",
        "sim.pick-place.hybrid_policy_steps=25",
    ]
    .iter()
    .flat_map(|s| ["--set".to_string(), s.to_string()])
    .collect()
}

fn train(run_dir: &Path, extra: &[&str]) -> (bool, String) {
    let mut args: Vec<String> = [
        "--task",
        "pick-place",
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--run-id",
        "t",
        "--metrics-addr",
        "",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(settings());
    args.push("train".into());
    args.extend(extra.iter().map(|s| s.to_string()));
    let out = Command::new(BIN).args(&args).output().expect("run armada");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn last_update(run: &Path) -> u64 {
    records(&run.join("learner.jsonl"))
        .last()
        .and_then(|v| v["update"].as_u64())
        .unwrap_or(0)
}

#[test]
fn pick_place_trains_in_one_process_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("t");
    let (ok, err) = train(dir.path(), &["--max-steps", "80", "--demos", "2"]);
    assert!(ok, "{err}");
    let eps = records(&run.join("episodes.jsonl"));
    assert!(eps.len() >= 3, "{} episodes: {err}", eps.len());
    // The expert's demonstrations succeed (the physics allows the task).
    let demos: Vec<_> = eps.iter().filter(|e| e["demo"] == true).collect();
    assert_eq!(demos.len(), 2);
    assert!(demos.iter().all(|e| e["success"] == true), "{demos:?}");
    assert!(run.join("plots/success_rate.png").is_file());
    assert!(run.join("plots/episode_return.png").is_file());
    let updates = last_update(&run);
    assert!(updates > 10, "{updates} updates: {err}");
    // An existing run is not overwritten; --resume continues it.
    let (ok, err) = train(dir.path(), &["--max-steps", "40"]);
    assert!(!ok && err.contains("--resume"), "{err}");
    let (ok, err) = train(dir.path(), &["--max-steps", "120", "--resume"]);
    assert!(ok, "{err}");
    assert!(
        last_update(&run) > updates,
        "the update count goes on: {err}"
    );
    // The run's report: curves against steps, including the stage reached.
    let out = Command::new(BIN)
        .args(["report", "--run", run.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(run.join("plots/stage_reached.png").is_file());
    let md = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(md.contains("Pick-place training"), "{md}");
    // Its checkpoint evaluates: the learned policy's episodes, metrics and panels.
    let eval_dir = dir.path().join("eval");
    let out = Command::new(BIN)
        .args([
            "--task",
            "pick-place",
            "--metrics-addr",
            "",
            "eval",
            "--checkpoint",
        ])
        .arg(run.join("checkpoints"))
        .args(["--episodes", "1", "--json", "--out"])
        .arg(&eval_dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("sac-compact"), "{err}");
    let m: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(m["episodes"], 1);
    assert!(eval_dir.join("g_max_stage.png").is_file());
}

#[test]
fn pick_place_roles_run_as_separate_processes() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let base = |role_mode: &str| -> Vec<String> {
        let mut a: Vec<String> = [
            "--task",
            "pick-place",
            "--run-id",
            "m",
            "--run-dir",
            dir.path().to_str().unwrap(),
            "--metrics-addr",
            "127.0.0.1:0",
            "--bus-mode",
            role_mode,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        if role_mode == "router" {
            a.extend(["--listen".into(), format!("tcp/127.0.0.1:{port}")]);
        } else {
            a.extend(["--connect".into(), format!("tcp/127.0.0.1:{port}")]);
        }
        a.extend(settings());
        a.extend(["--set".into(), "bus.max_message_bytes=4194304".into()]);
        a
    };
    let logs = dir.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mut replay_args = base("router");
    replay_args.push("replay".into());
    let mut replay = Proc::spawn(
        Path::new(BIN),
        &replay_args,
        &logs.join("replay.log"),
        "replay",
    );
    std::thread::sleep(Duration::from_millis(500));
    let mut learner_args = base("client");
    learner_args.push("learner".into());
    let mut learner = Proc::spawn(
        Path::new(BIN),
        &learner_args,
        &logs.join("learner.log"),
        "learner",
    );
    let mut actor_args = base("client");
    actor_args.extend(["actor".into(), "--max-actions".into(), "120".into()]);
    let mut actor = Proc::spawn(
        Path::new(BIN),
        &actor_args,
        &logs.join("actor.log"),
        "actor",
    );
    let run = dir.path().join("m");
    let eps = run.join("episodes-actor-0.jsonl");
    // The pick-place metrics the Grafana dashboard plots are served by this actor.
    let addr = logged_metrics_addr(&actor, Duration::from_secs(30)).expect("actor metrics address");
    let dashboard = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/deploy/grafana/armada.json"
    ))
    .unwrap();
    let wanted: Vec<String> = dashboard
        .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .filter(|w| {
            w.starts_with("armada_") && (w.contains("pick_place") || *w == "armada_env_steps_total")
        })
        .map(|w| w.to_string())
        .collect();
    assert!(wanted.len() >= 2, "{wanted:?}");
    let ok = wait_for(Duration::from_secs(60), || {
        let m = std::panic::catch_unwind(|| http_get(&addr, "/metrics")).unwrap_or_default();
        wanted.iter().all(|w| m.contains(w.as_str())) && m.contains("armada_env_steps_total{actor=")
    });
    assert!(
        ok,
        "pick-place dashboard metrics {wanted:?} not served by the actor"
    );
    let done = wait_for(Duration::from_secs(120), || actor.exited());
    assert!(done, "actor did not finish: {}", actor.log_text());
    let recs = records(&eps);
    assert!(!recs.is_empty(), "no episodes: {}", actor.log_text());
    let version = recs
        .iter()
        .filter_map(|r| r["policy_version"].as_u64())
        .max()
        .unwrap_or(0);
    assert!(
        version > 1,
        "the actor acted with broadcast weights (version {version}): {}",
        learner.log_text()
    );
    assert_eq!(
        learner.terminate(Duration::from_secs(20)),
        Some(0),
        "{}",
        learner.log_text()
    );
    assert!(
        run.join("checkpoints/latest").exists()
            || std::fs::read_dir(run.join("checkpoints"))
                .map(|d| d.count() > 0)
                .unwrap_or(false)
    );
    replay.terminate(Duration::from_secs(20));
}
