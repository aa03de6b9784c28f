//! Crash recovery across processes: a test process inserts through two adders while the
//! replay process is SIGKILLed and restarted; afterwards every transition each sender
//! sent is stored exactly once (counted by sender and sequence).

use armada_actor::{Adder, Step};
use armada_bus::Bus;
use armada_core::wire::{Action, HeightmapObs, Observation, Primitive};
use armada_core::{Metrics, Task};
use armada_learner::ReplayClient;
use armada_tests::{Proc, free_port, peer_config, wait_for};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_armada");
const PER_SENDER: u32 = 3000;

fn replay_args(run: &str, port: u16, dir: &Path) -> Vec<String> {
    [
        "replay",
        "--run-id",
        run,
        "--run-dir",
        &dir.join("runs").display().to_string(),
        "--data-dir",
        &dir.join("data").display().to_string(),
        "--listen",
        &format!("tcp/127.0.0.1:{port}"),
        "--metrics-addr",
        "",
        "--set",
        "replay.fsync=\"always\"",
        "--set",
        "replay.segment_bytes=200000",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn obs(i: u32) -> Observation {
    let colour: Vec<u8> = (0..16 * 16 * 3).map(|k| (k as u32 ^ i) as u8).collect();
    let depth: Vec<f32> = (0..16 * 16)
        .map(|k| ((k as u32 + i) % 50) as f32 * 1e-3)
        .collect();
    Observation::PushGrasp(HeightmapObs::pack(16, 16, &colour, &depth, true))
}

#[test]
fn sigkill_of_the_replay_loses_and_duplicates_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let run = "crash";
    let log = dir.path().join("replay.log");
    let mut replay = Proc::spawn(
        Path::new(BIN),
        &replay_args(run, port, dir.path()),
        &log,
        "replay",
    );

    let mut cfg = peer_config(run, port);
    cfg.adder.outbox_capacity = 512;
    cfg.adder.resend_after_ms = 500;
    let metrics = Metrics::new();
    let acked = Arc::new(AtomicU64::new(0));
    let mut senders = vec![];
    let mut handles = vec![];
    for a in 0..2 {
        let bus = Bus::open(&cfg, "actor", &format!("a{a}"), &metrics).unwrap();
        senders.push(bus.sender_id().to_string());
        let cfg = cfg.clone();
        let acked = acked.clone();
        handles.push(std::thread::spawn(move || {
            let mut adder = Adder::new(&bus, Task::PushGrasp, &cfg.adder).unwrap();
            for i in 0..PER_SENDER {
                if i % 40 == 0 {
                    adder.begin_episode(obs(i));
                }
                adder
                    .add(Step {
                        action: Action::PushGrasp {
                            primitive: Primitive::Push,
                            rotation: (i % 16) as u8,
                            row: 1,
                            col: 2,
                        },
                        reward: 0.5,
                        next_obs: obs(i + 1),
                        done: i % 40 == 39,
                        truncated: false,
                        change: true,
                        success: false,
                        priority: 1.0,
                        policy_version: 1,
                    })
                    .unwrap();
                acked.store(adder.stats().acked, Ordering::Relaxed);
                if i % 100 == 0 {
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
            assert!(
                adder.flush(Duration::from_secs(120)),
                "not everything was acknowledged: {:?}",
                adder.stats()
            );
            adder.stats()
        }));
    }

    // Kill the replay in the middle of the stream, then bring it back on the same data.
    assert!(
        wait_for(Duration::from_secs(60), || acked.load(Ordering::Relaxed)
            > 800),
        "no progress before the kill; replay log:\n{}",
        replay.log_text()
    );
    replay.kill9();
    std::thread::sleep(Duration::from_millis(700));
    let mut replay = Proc::spawn(
        Path::new(BIN),
        &replay_args(run, port, dir.path()),
        &log,
        "replay",
    );

    let mut resent = 0;
    for h in handles {
        let s = h.join().expect("sender thread");
        assert_eq!(s.sent, PER_SENDER as u64);
        resent += s.resent;
    }
    assert!(resent > 0, "the kill should have forced resends");

    let bus = Bus::open(&cfg, "learner", "check", &metrics).unwrap();
    let client = ReplayClient::new(&bus, Task::PushGrasp);
    let mut stats = None;
    assert!(wait_for(Duration::from_secs(20), || {
        stats = client.stats(Duration::from_secs(2)).ok();
        stats.is_some()
    }));
    let stats = stats.unwrap();
    for s in &senders {
        let st = &stats.senders[s];
        assert_eq!(st.first_seq, 1, "{s}: {st:?}");
        assert_eq!(st.last_seq, PER_SENDER as u64, "{s}: {st:?}");
        assert_eq!(
            st.stored, PER_SENDER as u64,
            "{s}: stored exactly once: {st:?}"
        );
    }
    assert_eq!(stats.items, 2 * PER_SENDER as u64);
    assert_eq!(stats.inserts, 2 * PER_SENDER as u64);
    assert_eq!(
        replay.terminate(Duration::from_secs(20)),
        Some(0),
        "{}",
        replay.log_text()
    );
}
