//! `deploy/local.sh` with real processes on loopback (a tiny network so that it is
//! quick): weights cross processes, Prometheus scrapes an Armada metric (when the
//! `prometheus` binary is installed), and the run survives faults, restarted by the
//! script's supervisors without help:
//! 1. SIGKILL of one of two actors: the other actor and the learner go on; the actor
//!    comes back by itself (restart count 1), rejoins and liveliness shows it;
//! 2. SIGKILL of the learner: the actors go on acting on their last weights; the
//!    learner comes back by itself and resumes from its checkpoint (updates and
//!    weights version go on, not from zero).

use armada_tests::{Proc, free_port, http_get, wait_for};
use std::path::{Path, PathBuf};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_armada");

fn lines(p: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(p)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// The live process of a role (its supervisor writes it on every start).
fn pid_of(run: &Path, name: &str) -> i32 {
    std::fs::read_to_string(run.join("roles").join(format!("{name}.pid")))
        .ok()
        .and_then(|p| p.trim().parse().ok())
        .unwrap_or_else(|| panic!("no pid file of {name}"))
}

/// How often a role's supervisor restarted it.
fn restarts_of(run: &Path, name: &str) -> u32 {
    std::fs::read_to_string(run.join("roles").join(format!("{name}.restarts")))
        .ok()
        .and_then(|p| p.trim().parse().ok())
        .unwrap_or(0)
}

fn running(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    unsafe { libc::kill(pid, 0) == 0 }
}

fn kill9(pid: i32) {
    // SAFETY: kill(2) with a valid signal on a pid this test's script started.
    unsafe {
        libc::kill(pid, libc::SIGKILL);
    }
}

fn metric(addr: &str, name: &str) -> f64 {
    let body = std::panic::catch_unwind(|| http_get(addr, "/metrics")).unwrap_or_default();
    body.lines()
        .filter(|l| l.starts_with(name))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .fold(0.0, f64::max)
}

fn status(port: u16, run_dir: &Path) -> String {
    let out = std::process::Command::new(BIN)
        .args([
            "--run-id",
            "t",
            "--run-dir",
            run_dir.to_str().unwrap(),
            "--metrics-addr",
            "",
        ])
        .args(["--connect", &format!("tcp/127.0.0.1:{port}"), "status"])
        .output()
        .expect("armada status");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn settings() -> Vec<String> {
    [
        "net.push-grasp.preset=tiny",
        "sim.push-grasp.num_objects=3",
        "learner.checkpoint_interval_s=1",
        "learner.broadcast_every=1",
        "replay.push-grasp.min_size_to_sample=2",
        "train.progress_every=1",
        "bus.max_message_bytes=1048576",
        "bus.chunk_bytes=65536",
        // No pacing: with it an actor that is `max_actions_ahead` actions ahead of the
        // learner waits for its updates, so whether actors go on after the learner's
        // SIGKILL would depend on how far ahead they happened to be.
        "actor.push-grasp.max_actions_ahead=0",
    ]
    .iter()
    .flat_map(|s| ["--set".to_string(), s.to_string()])
    .collect()
}

#[test]
fn local_run_scrapes_and_survives_actor_and_learner_kills() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir: PathBuf = dir.path().into();
    let run = run_dir.join("t");
    let (port, mport, pport) = (free_port(), free_port(), free_port());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/deploy/local.sh");
    let mut args: Vec<String> = vec![script.into()];
    for (k, v) in [
        ("--run-dir", run_dir.to_str().unwrap().to_string()),
        ("--run-id", "t".into()),
        ("--actors", "2".into()),
        ("--port", port.to_string()),
        ("--metrics-port", mport.to_string()),
        ("--prometheus-port", pport.to_string()),
    ] {
        args.push(k.into());
        args.push(v);
    }
    args.push("--".into());
    args.extend(settings());
    std::fs::create_dir_all(&run_dir).unwrap();
    // SAFETY: set before any thread of this test reads the environment.
    unsafe { std::env::set_var("ARMADA", BIN) };
    let mut local = Proc::spawn(
        Path::new("bash"),
        &args,
        &run_dir.join("local.log"),
        "local.sh",
    );
    // Whatever happens below, the roles and their supervisors stop with the test.
    let _stop = StopOnDrop {
        script,
        run_dir: run_dir.clone(),
    };
    let a0 = run.join("actions-actor-0.jsonl");
    let a1 = run.join("actions-actor-1.jsonl");
    let versions = |p: &Path| {
        lines(p)
            .iter()
            .filter_map(|v| v["policy_version"].as_u64())
            .max()
            .unwrap_or(0)
    };
    let ok = wait_for(Duration::from_secs(180), || {
        versions(&a0) >= 2 && versions(&a1) >= 2
    });
    assert!(
        ok,
        "weights did not reach both actor processes:\n{}",
        local.log_text()
    );
    let learner_metrics = format!("127.0.0.1:{}", mport + 1);

    // Prometheus (started by local.sh when installed) reads an Armada metric back.
    // Not optional: .ci/run installs it, and without it this check would pass unchecked.
    assert!(
        which("prometheus"),
        "no `prometheus` binary on PATH: install Debian's `prometheus` package (.ci/run does)"
    );
    {
        let q = "/api/v1/query?query=armada_actor_actions_total";
        let prom = format!("127.0.0.1:{pport}");
        let ok = wait_for(Duration::from_secs(60), || {
            std::panic::catch_unwind(|| http_get(&prom, q))
                .is_ok_and(|b| b.contains("\"result\":[{"))
        });
        assert!(ok, "Prometheus did not scrape armada_actor_actions_total");
    }

    // Every metric the Grafana dashboard plots is served by some process of the run.
    let served: String = [0, 1, 2, 3]
        .iter()
        .map(|i| {
            let addr = format!("127.0.0.1:{}", mport + i);
            std::panic::catch_unwind(|| http_get(&addr, "/metrics")).unwrap_or_default()
        })
        .collect();
    let dashboard = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/deploy/grafana/armada.json"
    ))
    .unwrap();
    let dash: serde_json::Value = serde_json::from_str(&dashboard).expect("dashboard is JSON");
    for panel in dash["panels"].as_array().unwrap() {
        for t in panel["targets"].as_array().unwrap() {
            let expr = t["expr"].as_str().unwrap();
            for name in expr.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_')) {
                // Pick-place metrics are checked against a pick-place actor
                // (tests/tests/train_pick_place.rs); this run is push-grasp.
                if name.starts_with("armada_") && !name.contains("pick_place") {
                    let base = name.trim_end_matches("_bucket");
                    assert!(
                        served.contains(base),
                        "dashboard metric {name} is not served"
                    );
                }
            }
        }
    }

    // Bad input on every key a service reads: garbage, truncated, oversized,
    // wrong-version and wrong-kind messages. No process crashes, the replay keeps
    // serving, and each reason is counted.
    bad_input(port, &run_dir, mport);
    for name in ["replay", "learner", "actor-0", "actor-1"] {
        let pid = pid_of(&run, name);
        // SAFETY: signal 0 only checks that the process exists.
        assert_eq!(
            unsafe { libc::kill(pid, 0) },
            0,
            "{name} died after bad input"
        );
    }

    // 1. SIGKILL actor-1: actor-0 and the learner go on; actor-1 comes back by itself.
    let old = pid_of(&run, "actor-1");
    kill9(old);
    let (n0, u0) = (
        lines(&a0).len(),
        metric(&learner_metrics, "armada_learner_updates_total"),
    );
    let ok = wait_for(Duration::from_secs(90), || {
        lines(&a0).len() >= n0 + 2 && metric(&learner_metrics, "armada_learner_updates_total") > u0
    });
    assert!(ok, "training stopped after an actor died");
    let ok = wait_for(Duration::from_secs(60), || {
        restarts_of(&run, "actor-1") == 1 && pid_of(&run, "actor-1") != old
    });
    assert!(ok, "actor-1 was not restarted:\n{}", local.log_text());
    assert!(
        running(pid_of(&run, "actor-1")),
        "the restarted actor-1 is not running"
    );
    let n1 = lines(&a1).len();
    let ok = wait_for(Duration::from_secs(90), || {
        status(port, &run_dir).contains("actor-1") && lines(&a1).len() > n1
    });
    assert!(
        ok,
        "the restarted actor is not on the bus: {}",
        status(port, &run_dir)
    );

    // 2. SIGKILL the learner once it has a checkpoint: actors go on; a new learner resumes.
    let latest = run.join("checkpoints").join("latest");
    assert!(
        wait_for(Duration::from_secs(60), || latest.is_file()),
        "no checkpoint"
    );
    std::thread::sleep(Duration::from_millis(1500));
    let learner_log = run.join("logs").join("learner.log");
    let log_before = std::fs::read_to_string(&learner_log)
        .unwrap_or_default()
        .len();
    kill9(pid_of(&run, "learner"));
    let ckpt = std::fs::read_to_string(&latest).unwrap();
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run.join("checkpoints").join(ckpt.trim()).join("meta.json"))
            .unwrap(),
    )
    .unwrap();
    let (updates, version) = (
        meta["updates"].as_u64().unwrap(),
        meta["version"].as_u64().unwrap(),
    );
    assert!(updates >= 1);
    let n0 = lines(&a0).len();
    assert!(
        wait_for(Duration::from_secs(60), || lines(&a0).len() >= n0 + 2),
        "actors stopped acting without a learner"
    );
    let since_kill = || {
        let all = std::fs::read_to_string(&learner_log).unwrap_or_default();
        all.get(log_before..).unwrap_or_default().to_string()
    };
    let ok = wait_for(Duration::from_secs(60), || {
        since_kill().contains("learner resumed from")
    });
    assert!(ok, "the learner did not come back: {}", since_kill());
    assert_eq!(restarts_of(&run, "learner"), 1);
    let text = since_kill();
    let resumed_at: u64 = text
        .split("(update ")
        .nth(1)
        .and_then(|r| r.split(',').next())
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or(0);
    assert!(
        resumed_at >= updates,
        "resumed at update {resumed_at}, checkpoint had {updates}"
    );
    // The actors receive versions above the checkpoint's.
    let ok = wait_for(Duration::from_secs(90), || versions(&a0) > version);
    assert!(ok, "no weights after the restart above version {version}");

    // Clean stop of everything local.sh started, the restarted roles included.
    let live: Vec<(&str, i32)> = ["replay", "learner", "actor-0", "actor-1"]
        .into_iter()
        .map(|n| (n, pid_of(&run, n)))
        .collect();
    let stop = std::process::Command::new("bash")
        .args([
            script,
            "stop",
            "--run-dir",
            run_dir.to_str().unwrap(),
            "--run-id",
            "t",
        ])
        .output()
        .unwrap();
    assert!(
        stop.status.success(),
        "{}",
        String::from_utf8_lossy(&stop.stderr)
    );
    for (name, pid) in live {
        assert!(!running(pid), "{name} still runs after stop");
    }
    local.terminate(Duration::from_secs(10));
}

/// Runs `deploy/local.sh stop` when dropped, also when the test panics: killing the
/// script alone would leave its supervisors restarting the roles.
struct StopOnDrop {
    script: &'static str,
    run_dir: PathBuf,
}

impl Drop for StopOnDrop {
    fn drop(&mut self) {
        let _ = std::process::Command::new("bash")
            .arg(self.script)
            .args(["stop", "--run-dir"])
            .arg(&self.run_dir)
            .args(["--run-id", "t"])
            .output();
    }
}

fn which(bin: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(bin).is_file()))
}

fn bad_input(port: u16, run_dir: &Path, mport: u16) {
    use armada_bus::Bus;
    use armada_core::wire::{self, Ack, KeyPriority, PriorityUpdate, StatsRequest};
    use armada_core::{Config, Metrics, Task};
    let mut cfg = Config::default();
    cfg.run.id = "t".into();
    cfg.run.dir = run_dir.into();
    cfg.metrics.addr.clear();
    cfg.bus.mode = armada_core::config::BusMode::Client;
    cfg.bus.connect = vec![format!("tcp/127.0.0.1:{port}")];
    let bus = Bus::open(&cfg, "tester", "bad-input", &Metrics::new()).unwrap();
    let k = bus.keys().clone();
    let good = wire::encode(
        "bad-input",
        1,
        0,
        &PriorityUpdate {
            task: Task::PushGrasp,
            updates: vec![KeyPriority {
                key: 1,
                priority: 1.0,
            }],
        },
    );
    let mut wrong_version = good.clone();
    wrong_version[4] = 99; // schema version right after the magic
    let inputs: Vec<(&str, Vec<u8>)> = vec![
        ("garbage", vec![0xAB; 300]),
        ("truncated", good[..good.len() / 2].to_vec()),
        ("oversized", vec![7u8; 2 << 20]),
        ("wrong version", wrong_version),
        (
            "wrong kind",
            wire::encode(
                "bad-input",
                2,
                0,
                &Ack {
                    task: Task::PushGrasp,
                    highest_seq: 9,
                },
            ),
        ),
    ];
    let keys = [
        k.transitions(Task::PushGrasp),
        k.transitions(Task::PickPlace),
        k.priorities(Task::PushGrasp),
        k.priorities(Task::PickPlace),
        k.weights(Task::PushGrasp),
    ];
    for key in &keys {
        for (what, bytes) in &inputs {
            bus.put_raw(key, bytes.clone())
                .unwrap_or_else(|e| panic!("{what} on {key}: {e}"));
        }
    }
    // A query of the wrong kind on the sample key gets an error reply, not a crash.
    let r = bus.query::<_, armada_core::wire::SampleReply>(
        &k.sample(Task::PushGrasp),
        &StatsRequest {
            task: Task::PushGrasp,
        },
        Duration::from_secs(5),
    );
    assert!(
        r.is_err(),
        "a wrong-kind sample request was answered: {r:?}"
    );
    let replay = format!("127.0.0.1:{mport}");
    let rejected = |addr: &str, reason: &str| {
        metric(
            addr,
            &format!("armada_messages_rejected_total{{reason=\"{reason}\"}}"),
        )
    };
    let ok = wait_for(Duration::from_secs(20), || {
        ["malformed", "oversized", "bad_version", "wrong_kind"]
            .iter()
            .all(|r| rejected(&replay, r) >= 1.0)
    });
    assert!(
        ok,
        "replay rejections: malformed {}, oversized {}, bad_version {}, wrong_kind {}",
        rejected(&replay, "malformed"),
        rejected(&replay, "oversized"),
        rejected(&replay, "bad_version"),
        rejected(&replay, "wrong_kind")
    );
    // The actors read the weights key: they counted the bad weights too.
    let actor0 = format!("127.0.0.1:{}", mport + 2);
    assert!(
        wait_for(Duration::from_secs(10), || rejected(&actor0, "malformed")
            >= 1.0),
        "actor-0 did not count the bad weights"
    );
    // The replay still serves and stores: its stats answer and items keep coming.
    let client = armada_learner::ReplayClient::new(&bus, Task::PushGrasp);
    let before = client
        .stats(Duration::from_secs(5))
        .expect("stats after bad input")
        .items;
    assert!(
        wait_for(Duration::from_secs(60), || client
            .stats(Duration::from_secs(5))
            .is_ok_and(|s| s.items > before)),
        "the replay stopped storing after bad input"
    );
}
