//! The `armada` command line: help, the documented configuration, clear errors.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_armada");

fn run(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(BIN).args(args).output().expect("run armada");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn help_lists_the_subcommands() {
    let (ok, out, _) = run(&["--help"]);
    assert!(ok);
    for sub in [
        "train", "learner", "actor", "replay", "config", "bench", "status",
    ] {
        assert!(out.contains(sub), "{out}");
    }
    assert!(!out.contains("bench-sink"), "internal helpers stay hidden");
}

#[test]
fn config_prints_a_loadable_documented_file() {
    let (ok, out, err) = run(&["config"]);
    assert!(ok, "{err}");
    assert!(out.contains("# Run id"));
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("armada.toml");
    std::fs::write(&f, &out).unwrap();
    let (ok, eff, err) = run(&[
        "config",
        "--effective",
        "--config",
        f.to_str().unwrap(),
        "--seed",
        "5",
    ]);
    assert!(ok, "{err}");
    assert!(eff.contains("seed = 5"), "{eff}");
}

#[test]
fn bad_configuration_is_refused_with_the_key_named() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("bad.toml");
    std::fs::write(&f, "[replay.push-grasp]\ncapacity = -3\n").unwrap();
    let (ok, _, err) = run(&["config", "--config", f.to_str().unwrap()]);
    assert!(!ok);
    assert!(
        err.contains("capacity") && err.contains("bad.toml"),
        "{err}"
    );
    let (ok, _, err) = run(&["config", "--config", "/nonexistent/armada.toml"]);
    assert!(!ok);
    assert!(err.contains("/nonexistent/armada.toml"), "{err}");
    let (ok, _, err) = run(&["config", "--set", "bus.moed=peer"]);
    assert!(!ok);
    assert!(err.contains("bus.moed"), "{err}");
    let (ok, _, err) = run(&["config", "--task", "stack-cups"]);
    assert!(!ok);
    assert!(err.contains("stack-cups"), "{err}");
}

/// `bench net --json` prints one {"bench", "value", "unit"} object per line with the
/// documented names (compact only: the reference network is minutes per decision).
#[test]
fn bench_net_prints_json_lines() {
    let (ok, out, err) = run(&[
        "bench", "net", "--net", "compact", "--scale", "0.2", "--json",
    ]);
    assert!(ok, "{err}");
    let names: Vec<String> = out
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("a JSON line");
            assert!(v["value"].as_f64().is_some_and(|x| x > 0.0), "{l}");
            assert_eq!(v["unit"], "ms");
            v["bench"].as_str().unwrap().to_string()
        })
        .collect();
    assert_eq!(names, ["compact_decision_ms", "compact_train_step_ms"]);
    let (ok, _, err) = run(&["bench", "net", "--net", "huge"]);
    assert!(!ok);
    assert!(err.contains("huge"), "{err}");
}

/// `sim snapshot --task pick-place` writes both stereo views and the policy image;
/// `bench sim --task pick-place --json` prints the three steps/s figures.
#[test]
fn pick_place_snapshot_and_bench() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("snap");
    let (ok, text, err) = run(&[
        "--task",
        "pick-place",
        "--set",
        "sim.pick-place.num_objects=3",
        "sim",
        "snapshot",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    for f in ["stereo.png", "policy_image.png", "policy_image_x4.png"] {
        assert!(out.join(f).is_file(), "{f} missing: {text}");
    }
    assert_eq!(text.matches("3-D error").count(), 3, "{text}");
    let (ok, text, err) = run(&[
        "--task",
        "pick-place",
        "bench",
        "sim",
        "--scale",
        "0.05",
        "--json",
    ]);
    assert!(ok, "{err}");
    let names: Vec<String> = text
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            assert!(v["value"].as_f64().unwrap() > 0.0);
            v["bench"].as_str().unwrap().to_string()
        })
        .collect();
    assert_eq!(
        names,
        [
            "pp_steps_per_s",
            "pp_steps_image_per_s",
            "pp_steps_stereo_per_s",
            "pp_detect_ms"
        ]
    );
    let (ok, _, err) = run(&[
        "--task",
        "pick-place",
        "--set",
        "sim.pick-place.num_objects=9",
        "sim",
        "snapshot",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("num_objects"), "{err}");
}

/// `sim snapshot --training` draws a training scene: a structured group alone here
/// (every structured scene alone, no drops), the same one for the same seed; it refuses
/// `--novel` beside it.
#[test]
fn a_training_scene_snapshot_is_a_structured_group() {
    let dir = tempfile::tempdir().unwrap();
    let snap = |name: &str, seed: &str| {
        let out = dir.path().join(name);
        let (ok, text, err) = run(&[
            "--metrics-addr",
            "",
            "--seed",
            seed,
            "--set",
            "sim.push-grasp.structured_scene_fraction=1",
            "--set",
            "sim.push-grasp.structured_alone_fraction=1",
            "sim",
            "snapshot",
            "--training",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(ok, "{err}");
        assert!(out.join("heightmap_colour.png").is_file(), "{text}");
        (
            text,
            std::fs::read(out.join("heightmap_depth.png")).unwrap(),
        )
    };
    let (text, a) = snap("a", "4");
    let blocks: usize = text.split(' ').next().unwrap().parse().unwrap();
    // A group alone holds at most the 9 of a 3×3 grid or the 8 of a cluster, never the
    // 10 blocks of a random drop.
    assert!((1..=9).contains(&blocks), "{text}");
    assert_eq!(snap("b", "4").1, a, "the same seed draws the same scene");
    let (ok, _, err) = run(&["sim", "snapshot", "--training", "--novel", "--out", "x"]);
    assert!(!ok && err.contains("--novel"), "{err}");
}

/// A short `bench fuzz`: generated inputs for every reader of outside bytes, no panic.
#[test]
fn bench_fuzz_finds_no_panic() {
    let (ok, out, err) = run(&[
        "--metrics-addr",
        "",
        "bench",
        "fuzz",
        "--scale",
        "0.01",
        "--json",
    ]);
    assert!(ok, "{err}");
    let figure = |name: &str| {
        out.lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .find(|v| v["bench"] == name)
            .and_then(|v| v["value"].as_f64())
            .unwrap_or_else(|| panic!("no {name} in {out}"))
    };
    assert!(figure("fuzz_inputs") >= 100_000.0);
    assert_eq!(figure("fuzz_panics"), 0.0);
}

/// `sim dataset`: both cameras of each scene, one label file per image whose lines are
/// YOLO pose labels in [0, 1], the dataset file, the preview; and clear errors.
/// `detector train` on a small dataset: weights, per-epoch figures and the curve are
/// written; a malformed label line is refused with its file and line.
#[test]
fn detector_train_writes_weights_and_curve_and_refuses_bad_labels() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let det = dir.path().join("det");
    let (ok, _, err) = run(&[
        "--metrics-addr",
        "",
        "sim",
        "dataset",
        "--out",
        data.to_str().unwrap(),
        "--images",
        "8",
        "--max-expert-steps",
        "0",
        "--val-fraction",
        "0.25",
    ]);
    assert!(ok, "{err}");
    let train = |out: &std::path::Path| {
        run(&[
            "--metrics-addr",
            "",
            "detector",
            "train",
            "--data",
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--epochs",
            "2",
            "--batch",
            "3",
        ])
    };
    let (ok, text, err) = train(&det);
    assert!(ok, "{err}");
    assert!(text.contains("val mAP@0.5"), "{text}");
    assert!(err.contains("[epoch 2/2, step 2/2]"), "{err}");
    assert!(det.join("detector.safetensors").is_file());
    assert!(det.join("detector-curve.png").is_file());
    let records: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(det.join("training.json")).unwrap()).unwrap();
    let records = records.as_array().unwrap();
    assert_eq!(records.len(), 2);
    assert!(records[1]["train_loss"].as_f64().unwrap().is_finite());
    assert!(records[1]["val_map50"].as_f64().unwrap() >= 0.0);
    // Its stereo test on fresh scenes runs and reports both detectors per appearance.
    let weights = det.join("detector.safetensors");
    let (ok, text, err) = run(&[
        "--metrics-addr",
        "",
        "detector",
        "eval",
        "--weights",
        weights.to_str().unwrap(),
        "--scenes",
        "1",
        "--objects",
        "2",
        "--json",
    ]);
    assert!(ok, "{err}");
    let report: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    let looks = report["appearances"].as_array().unwrap();
    assert_eq!(looks.len(), 2, "{text}");
    assert_eq!(looks[0]["appearance"], "same-colour");
    assert!(
        looks[1]["colour_blobs"]["objects"].as_u64().is_some(),
        "{text}"
    );
    // The environment takes its object positions from it.
    let (ok, _, err) = run(&[
        "--metrics-addr",
        "",
        "--task",
        "pick-place",
        "--set",
        "sim.pick-place.object_source=\"detector\"",
        "--set",
        &format!(
            "sim.pick-place.detector_weights={:?}",
            weights.to_str().unwrap()
        ),
        "eval",
        "--policy",
        "heuristic",
        "--episodes",
        "1",
        "--no-pictures",
        "--out",
        dir.path().join("expert").to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    // A label line with a missing field.
    let labels = data.join("labels").join("train").join("000000_0.txt");
    std::fs::write(&labels, "0 0.5 0.5 0.1\n").unwrap();
    let (ok, _, err) = train(&dir.path().join("det2"));
    assert!(!ok);
    assert!(
        err.contains("000000_0.txt line 1") && err.contains("expected 8 fields"),
        "{err}"
    );
}

#[test]
fn sim_dataset_writes_labelled_renders() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    let (ok, text, err) = run(&[
        "--metrics-addr",
        "",
        "sim",
        "dataset",
        "--out",
        out.to_str().unwrap(),
        "--images",
        "10",
        "--appearance",
        "same-colour",
        "--max-expert-steps",
        "5",
    ]);
    assert!(ok, "{err}");
    assert!(text.contains("wrote 10 images"), "{text}");
    let yaml = std::fs::read_to_string(out.join("dataset.yaml")).unwrap();
    assert!(
        yaml.contains("kpt_shape: [1, 3]") && yaml.contains("0: object"),
        "{yaml}"
    );
    assert!(out.join("preview.png").is_file());
    let mut images = 0;
    let mut objects = 0;
    for split in ["train", "val"] {
        for e in std::fs::read_dir(out.join("images").join(split)).unwrap() {
            let name = e.unwrap().file_name().into_string().unwrap();
            let stem = name.strip_suffix(".png").unwrap();
            assert!(out.join("depth").join(split).join(&name).is_file());
            let labels =
                std::fs::read_to_string(out.join("labels").join(split).join(format!("{stem}.txt")))
                    .unwrap();
            for line in labels.lines() {
                let v: Vec<f64> = line.split(' ').map(|x| x.parse().unwrap()).collect();
                assert_eq!(v.len(), 8, "{line}");
                assert_eq!(v[0], 0.0);
                assert!(v[1..7].iter().all(|x| (0.0..=1.0).contains(x)), "{line}");
                assert!([0.0, 1.0, 2.0].contains(&v[7]), "{line}");
                objects += 1;
            }
            images += 1;
        }
    }
    assert_eq!(images, 10);
    assert!(objects >= 5, "{objects} labelled objects in 10 images");
    assert_eq!(
        std::fs::read_dir(out.join("images").join("val"))
            .unwrap()
            .count(),
        2,
        "one of five scenes for validation"
    );
    let (ok, _, err) = run(&[
        "sim",
        "dataset",
        "--out",
        out.to_str().unwrap(),
        "--max-objects",
        "9",
    ]);
    assert!(!ok && err.contains("--max-objects"), "{err}");
    let (ok, _, err) = run(&[
        "--task",
        "push-grasp",
        "sim",
        "dataset",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("pick-place"), "{err}");
}
