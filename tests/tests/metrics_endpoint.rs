//! A real `armada replay` process serves `/metrics` in the Prometheus text format, and
//! `promtool check metrics` (Debian package `prometheus`, installed by .ci/run) accepts it.

use armada_tests::{Proc, free_port, http_get, logged_metrics_addr};
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_armada");

#[test]
fn replay_metrics_pass_promtool() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let args: Vec<String> = [
        "replay",
        "--run-id",
        "metrics",
        "--run-dir",
        &dir.path().display().to_string(),
        "--listen",
        &format!("tcp/127.0.0.1:{port}"),
        "--metrics-addr",
        "127.0.0.1:0",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut p = Proc::spawn(
        Path::new(BIN),
        &args,
        &dir.path().join("replay.log"),
        "replay",
    );
    let addr = logged_metrics_addr(&p, Duration::from_secs(30))
        .unwrap_or_else(|| panic!("no metrics address logged:\n{}", p.log_text()));
    let names = [
        "armada_replay_items{table=\"push-grasp\"} 0",
        "armada_replay_items{table=\"pick-place\"} 0",
        "armada_replay_inserts_total",
        "armada_replay_samples_per_insert_target{table=\"pick-place\"} 64",
        "armada_messages_rejected_total{reason=\"malformed\"} 0",
        "armada_replay_commit_seconds_bucket",
    ];
    // The endpoint is up before the tables have restored and registered their families.
    let mut body = String::new();
    armada_tests::wait_for(Duration::from_secs(20), || {
        body = http_get(&addr, "/metrics");
        names.iter().all(|n| body.contains(n))
    });
    for name in names {
        assert!(body.contains(name), "missing `{name}` in:\n{body}");
    }
    match Command::new("promtool")
        .args(["check", "metrics"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
    {
        Ok(mut child) => {
            child
                .stdin
                .take()
                .unwrap()
                .write_all(body.as_bytes())
                .unwrap();
            let out = child.wait_with_output().unwrap();
            assert!(
                out.status.success(),
                "promtool check metrics failed:\n{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        Err(e) => panic!(
            "promtool not found ({e}): install Debian's `prometheus` package (.ci/run does); this check is not skipped"
        ),
    }
    assert_eq!(
        p.terminate(Duration::from_secs(20)),
        Some(0),
        "{}",
        p.log_text()
    );
}
