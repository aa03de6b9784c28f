//! `armada train` end to end on a tiny network: a few real physics actions through
//! the in-process replay, learner and actor; the per-action log, checkpoint and learning
//! curve land in the run folder; `--resume` continues the run (update count, weights
//! version and action count go on), and an existing run is not overwritten by accident.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_armada");

fn train(run_dir: &std::path::Path, extra: &[&str]) -> (bool, String) {
    let mut args = vec![
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--run-id",
        "t",
        "--metrics-addr",
        "",
        "--set",
        "net.push-grasp.preset=tiny",
        "--set",
        "sim.push-grasp.num_objects=3",
        "--set",
        "train.progress_every=1",
        "--set",
        "learner.broadcast_every=1",
        "--set",
        "actor.push-grasp.initial_weights_wait_s=5",
        "train",
    ];
    args.extend_from_slice(extra);
    let out = Command::new(BIN).args(&args).output().expect("run armada");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn lines(p: &std::path::Path) -> usize {
    std::fs::read_to_string(p)
        .map(|s| s.lines().count())
        .unwrap_or(0)
}

#[test]
fn single_process_training_runs_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, err) = train(dir.path(), &["--max-actions", "5"]);
    assert!(ok, "{err}");
    let run = dir.path().join("t");
    let log = run.join("actions.jsonl");
    assert!(lines(&log) >= 5, "{err}");
    let first: serde_json::Value = serde_json::from_str(
        std::fs::read_to_string(&log)
            .unwrap()
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();
    for key in [
        "primitive",
        "rotation",
        "row",
        "col",
        "reward",
        "epsilon",
        "policy_version",
    ] {
        assert!(first.get(key).is_some(), "{key} missing in {first}");
    }
    assert!(err.contains("[5/5]"), "progress lines: {err}");
    assert!(run.join("checkpoints").join("latest").is_file());
    let png = run.join("plots").join("learning_curve.png");
    assert!(image_size(&png).0 > 100, "learning curve");
    assert!(err.contains("learner:"), "{err}");

    // The same command again refuses to overwrite the run.
    let (ok, err2) = train(dir.path(), &["--max-actions", "5"]);
    assert!(!ok);
    assert!(err2.contains("--resume"), "{err2}");

    // --resume continues to the new total.
    let (ok, err3) = train(dir.path(), &["--max-actions", "8", "--resume"]);
    assert!(ok, "{err3}");
    assert!(lines(&log) >= 8, "{err3}");
    assert!(err3.contains("resumed from update"), "{err3}");

    // `armada report` turns the run's logs into curves and a report.
    let out = Command::new(BIN)
        .args(["report", "--run", run.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let md = std::fs::read_to_string(run.join("report.md")).unwrap();
    assert!(
        md.contains("| actions |") && md.contains("learner.png"),
        "{md}"
    );
    assert!(image_size(&run.join("plots").join("actions_curve.png")).0 > 100);
    assert!(image_size(&run.join("plots").join("learner.png")).0 > 100);

    // The checkpoint evaluates by the reference protocol, with a Q-map picture per step.
    let ev = dir.path().join("eval");
    let out = Command::new(BIN)
        .args(["--metrics-addr", "", "eval", "--checkpoint"])
        .arg(run.join("checkpoints"))
        .args([
            "--random",
            "3",
            "--runs",
            "1",
            "--max-actions",
            "2",
            "--json",
            "--out",
        ])
        .arg(&ev)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(m["runs"], 1);
    assert!(image_size(&ev.join("steps").join("run000_step001.png")).0 > 400);

    // --adapt (the reference's test-time training): the network learns from each action
    // (so later Q values differ from the fixed network's) and is restored for every run
    // (so each run's first decision is the fixed network's).
    let steps = |adapt: bool| -> Vec<serde_json::Value> {
        let out_dir = dir.path().join(if adapt { "adapt" } else { "fixed" });
        let mut c = Command::new(BIN);
        c.args(["--metrics-addr", "", "--seed", "5", "eval", "--checkpoint"])
            .arg(run.join("checkpoints"))
            .args([
                "--random",
                "4",
                "--runs",
                "2",
                "--max-actions",
                "3",
                "--no-pictures",
                "--out",
            ])
            .arg(&out_dir);
        if adapt {
            c.arg("--adapt");
        }
        let out = c.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::fs::read_to_string(out_dir.join("steps.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let (fixed, adapted) = (steps(false), steps(true));
    let first = |v: &[serde_json::Value], run: u64| {
        v.iter()
            .find(|s| s["run"] == run && s["action"] == 1)
            .cloned()
            .unwrap()
    };
    for run in 0..2 {
        assert_eq!(
            first(&fixed, run),
            first(&adapted, run),
            "run {run} starts from the checkpoint"
        );
    }
    let later = |v: &[serde_json::Value]| -> Vec<f64> {
        v.iter()
            .filter(|s| s["action"] != 1)
            .map(|s| s["q"].as_f64().unwrap())
            .collect()
    };
    assert!(!later(&adapted).is_empty());
    assert_ne!(
        later(&fixed),
        later(&adapted),
        "the adapted network changed"
    );

    // A corrupt checkpoint at start-up is refused with the file named.
    let ckpts = run.join("checkpoints");
    let latest = std::fs::read_to_string(ckpts.join("latest")).unwrap();
    let model = ckpts.join(latest.trim()).join("model.safetensors");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..bytes.len() / 3]).unwrap();
    let (ok, err4) = train(dir.path(), &["--max-actions", "12", "--resume"]);
    assert!(!ok, "a corrupt checkpoint was accepted");
    assert!(err4.contains("model.safetensors"), "{err4}");
}

/// `train.max_minutes` ends a run that has no action target (`--max-actions 0`: until
/// Ctrl-C) on its own, with a checkpoint, and says how to go on.
#[test]
fn a_time_budget_ends_a_run_with_no_action_target() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, err) = train(
        dir.path(),
        &["--max-actions", "0", "--set", "train.max_minutes=0.05"],
    );
    assert!(ok, "{err}");
    assert!(err.contains("train.max_minutes = 0.05 reached"), "{err}");
    assert!(err.contains("--resume"), "{err}");
    let run = dir.path().join("t");
    assert!(lines(&run.join("actions.jsonl")) >= 1, "{err}");
    assert!(run.join("checkpoints").join("latest").is_file(), "{err}");
}

fn image_size(p: &std::path::Path) -> (u32, u32) {
    let bytes = std::fs::read(p).unwrap_or_default();
    // PNG IHDR: width and height at bytes 16..24.
    if bytes.len() < 24 || &bytes[1..4] != b"PNG" {
        return (0, 0);
    }
    (
        u32::from_be_bytes(bytes[16..20].try_into().unwrap()),
        u32::from_be_bytes(bytes[20..24].try_into().unwrap()),
    )
}
