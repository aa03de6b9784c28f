//! `armada eval --task push-grasp`: the reference protocol runs, writes its report, and
//! the same seed and command give the same metrics; missing inputs are clear errors.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_armada");

fn eval(out: &std::path::Path, extra: &[&str]) -> (bool, String, String) {
    let o = Command::new(BIN)
        .args([
            "--metrics-addr",
            "",
            "--seed",
            "4",
            "eval",
            "--out",
            out.to_str().unwrap(),
        ])
        .args(extra)
        .output()
        .expect("run armada eval");
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn heuristic_eval_is_reproducible_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "--policy",
        "heuristic",
        "--random",
        "3",
        "--runs",
        "2",
        "--json",
    ];
    let (ok, a, err) = eval(&dir.path().join("a"), &args);
    assert!(ok, "{err}");
    let (ok, b, err) = eval(&dir.path().join("b"), &args);
    assert!(ok, "{err}");
    assert_eq!(a, b, "same seed, same metrics");
    let m: serde_json::Value = serde_json::from_str(a.trim()).unwrap();
    assert_eq!(m["runs"], 2);
    assert!(m["completion"].as_f64().is_some());
    let report = std::fs::read_to_string(dir.path().join("a/report.md")).unwrap();
    assert!(
        report.contains("completion") && report.contains("seed 000"),
        "{report}"
    );
    assert!(dir.path().join("a/metrics.json").is_file());
    assert!(dir.path().join("a/steps.jsonl").is_file());
}

#[test]
fn learned_policy_without_a_checkpoint_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, _, err) = eval(dir.path(), &["--random", "3", "--runs", "1"]);
    assert!(!ok);
    assert!(err.contains("--checkpoint"), "{err}");
    let (ok, _, err) = eval(
        dir.path(),
        &["--checkpoint", "/nonexistent/ckpt", "--runs", "1"],
    );
    assert!(!ok);
    assert!(err.contains("/nonexistent/ckpt"), "{err}");
}
