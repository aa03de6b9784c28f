//! `armada eval`: the push-grasp reference protocol and the pick-place episodes run,
//! write their reports, and the same seed and command give the same metrics; missing
//! inputs are clear errors.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_armada");

fn eval(out: &std::path::Path, extra: &[&str]) -> (bool, String, String) {
    eval_task("push-grasp", out, extra)
}

fn eval_pick_place(out: &std::path::Path, extra: &[&str]) -> (bool, String, String) {
    eval_task("pick-place", out, extra)
}

/// `armada --task TASK --seed 4 eval --out OUT EXTRA…`: (success, stdout, stderr).
fn eval_task(task: &str, out: &std::path::Path, extra: &[&str]) -> (bool, String, String) {
    let o = Command::new(BIN)
        .args([
            "--metrics-addr",
            "",
            "--seed",
            "4",
            "--task",
            task,
            "eval",
            "--out",
        ])
        .arg(out)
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

#[test]
fn pick_place_eval_draws_fig10_and_is_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let args = ["--policy", "heuristic", "--episodes", "3", "--json"];
    let (ok, a, err) = eval_pick_place(&dir.path().join("a"), &args);
    assert!(ok, "{err}");
    let (ok, b, err) = eval_pick_place(&dir.path().join("b"), &args);
    assert!(ok, "{err}");
    assert_eq!(a, b, "same seed, same metrics");
    let m: serde_json::Value = serde_json::from_str(a.trim()).unwrap();
    assert_eq!(m["episodes"], 3);
    let stages: u64 = m["max_stage_counts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(stages, 3, "{m}");
    // The expert grasps by friction in at least one of three episodes.
    assert!(m["grasp_success"].as_f64().unwrap() > 0.0, "{m}");
    for png in [
        "a_return",
        "b_success_rate",
        "c_final_stage",
        "d_lift_height",
        "e_time_to_success",
        "f_smoothness",
        "g_max_stage",
    ] {
        let p = dir.path().join(format!("a/{png}.png"));
        let img = image::open(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(img.width() > 100);
    }
    let report = std::fs::read_to_string(dir.path().join("a/report.md")).unwrap();
    assert!(report.contains("seed 001") && report.contains("g_max_stage.png"));
    let lines = std::fs::read_to_string(dir.path().join("a/episodes.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), 3);
    // Random actions in pure mode: a different policy, a different outcome, still a report.
    let (ok, c, err) = eval_pick_place(
        &dir.path().join("c"),
        &[
            "--policy",
            "random",
            "--mode",
            "pure",
            "--episodes",
            "1",
            "--json",
            "--no-pictures",
        ],
    );
    assert!(ok, "{err}");
    let m: serde_json::Value = serde_json::from_str(c.trim()).unwrap();
    assert_eq!(m["success_rate"], 0.0);
}

#[test]
fn pick_place_eval_refuses_a_push_grasp_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, _, err) = eval_pick_place(&dir.path().join("x"), &["--checkpoint", "/nonexistent"]);
    assert!(!ok && err.contains("/nonexistent"), "{err}");
    let (ok, _, err) = eval_pick_place(&dir.path().join("y"), &["--policy", "grasp-only"]);
    assert!(!ok && err.contains("push-grasp"), "{err}");
}

#[test]
fn several_scenarios_get_a_table_and_a_folder_each() {
    let dir = tempfile::tempdir().unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/push-grasp");
    let (a, b) = (
        root.join("grid-2x2-cubes.toml"),
        root.join("flat-tiles-2x2.toml"),
    );
    let out = dir.path().join("multi");
    let (ok, json, err) = eval(
        &out,
        &[
            "--policy",
            "heuristic",
            "--runs",
            "1",
            "--max-actions",
            "3",
            "--json",
            "--scenario",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
        ],
    );
    assert!(ok, "{err}");
    let m: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    for name in ["grid-2x2-cubes", "flat-tiles-2x2"] {
        assert_eq!(m["scenarios"][name]["runs"], 1, "{m}");
        assert!(out.join(name).join("report.md").is_file());
        assert!(out.join(name).join("steps.jsonl").is_file());
    }
    assert!(m["mean"]["completion"].as_f64().is_some(), "{m}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("grid-2x2-cubes") && md.contains("flat-tiles-2x2") && md.contains("mean"),
        "{md}"
    );
}

/// `--suite`: every set for every policy, one table; preset runs are perturbed unless
/// `--no-perturb`, and then two runs of an arrangement are the same run.
#[test]
fn the_suite_covers_three_sets_and_arrangement_runs_are_perturbed() {
    let dir = tempfile::tempdir().unwrap();
    let grid = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/push-grasp/grid-2x2-cubes.toml");
    let grid = grid.to_str().unwrap();
    let out = dir.path().join("suite");
    let (ok, json, err) = eval(
        &out,
        &[
            "--suite",
            "--suite-policies",
            "heuristic,masked-grasp",
            "--runs",
            "1",
            "--max-actions",
            "2",
            "--random",
            "3",
            "--novel",
            "3",
            "--scenario",
            grid,
            "--json",
        ],
    );
    assert!(ok, "{err}");
    let m: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    for policy in ["heuristic", "masked-grasp"] {
        for set in ["random", "arrangements", "novel"] {
            assert_eq!(m["policies"][policy][set]["runs"], 1, "{policy} {set}: {m}");
        }
        assert!(
            out.join(policy)
                .join("arrangements/grid-2x2-cubes/report.md")
                .is_file()
        );
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("| heuristic |") && md.contains("| masked-grasp |"),
        "{md}"
    );

    // Two runs of one arrangement: the same run without the perturbation.
    let steps = |extra: &[&str], name: &str| -> (serde_json::Value, Vec<serde_json::Value>) {
        let out = dir.path().join(name);
        let mut args = vec![
            "--policy",
            "heuristic",
            "--runs",
            "2",
            "--max-actions",
            "2",
            "--scenario",
            grid,
        ];
        args.extend_from_slice(extra);
        let (ok, _, err) = eval(&out, &args);
        assert!(ok, "{err}");
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap())
                .unwrap();
        let lines = std::fs::read_to_string(out.join("steps.jsonl")).unwrap();
        (
            m,
            lines
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect(),
        )
    };
    let run = |lines: &[serde_json::Value], r: u64| -> Vec<serde_json::Value> {
        lines
            .iter()
            .filter(|l| l["run"] == r)
            .map(|l| {
                let mut l = l.clone();
                l.as_object_mut().unwrap().remove("run");
                l
            })
            .collect()
    };
    let (m, exact) = steps(&["--no-perturb"], "exact");
    assert_eq!(m["perturbed"], false);
    assert_eq!(run(&exact, 0), run(&exact, 1), "unperturbed runs repeat");
    let (m, _) = steps(&[], "perturbed");
    assert_eq!(m["perturbed"], true);
    assert!(m["metrics"]["completion_ci95"].is_array(), "{m}");
}
