//! A hostile peer against a real run: `armada replay` (router), `armada learner` and
//! `armada actor` processes on loopback, and this test as a Zenoh client of the router
//! that sends, on every key they listen to, forged messages for a bounded time:
//!
//! - chunks that claim `u32::MAX` pieces, pieces that exceed their message, partial
//!   messages that never complete (beyond the reassembly budget);
//! - a header whose sender id claims 1 GiB; random garbage; truncated and oversized
//!   messages;
//! - weights with `version = u64::MAX`, weights from a sender that is not the learner,
//!   weights that are not the network, genuine weights re-announced far ahead;
//! - an lz4 observation that claims a 4096 × 4096 image from one byte;
//! - a sample request for 65 536 items; a transition at step `u32::MAX`; transitions
//!   from more forged senders than the replay remembers; replayed sequence numbers.
//!
//! Then: every process is alive, training went on (weights versions rose, transitions
//! were stored), peak RSS stayed within a stated bound of what it was before the
//! attack, the forged messages are counted in `armada_messages_rejected_total{reason}`
//! (and as duplicates), and the replay's log re-reads clean after a restart.

use armada_bus::Bus;
use armada_core::config::BusMode;
use armada_core::wire::{
    self, Blob, Chunk, Codec, HeightmapObs, Observation, SampleReply, SampleRequest, Transition,
    WeightsAnnounce,
};
use armada_core::{Config, Metrics, Task};
use armada_tests::{Proc, free_port, http_get, logged_metrics_addr, loopback_args, wait_for};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_armada");
/// How long the attack lasts.
const ATTACK: Duration = Duration::from_secs(15);
/// The stated bound: no process's peak RSS grows by more than this during the attack.
const RSS_GROWTH_BOUND_KB: u64 = 256 * 1024;
const MAX_MESSAGE_BYTES: usize = 1 << 20;

fn settings() -> Vec<String> {
    [
        "net.push-grasp.preset=tiny".to_string(),
        "sim.push-grasp.num_objects=3".into(),
        "learner.broadcast_every=1".into(),
        "learner.checkpoint_interval_s=2".into(),
        "replay.push-grasp.min_size_to_sample=2".into(),
        "replay.max_senders=32".into(),
        format!("bus.max_message_bytes={MAX_MESSAGE_BYTES}"),
        format!("bus.reassembly_budget_bytes={}", 2 * MAX_MESSAGE_BYTES),
        "bus.chunk_bytes=65536".into(),
    ]
    .into_iter()
    .flat_map(|s| ["--set".to_string(), s])
    .collect()
}

/// One sample of a Prometheus family's value with the given label fragment.
fn metric(addr: &str, name: &str, label: &str) -> f64 {
    http_get(addr, "/metrics")
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter(|l| l.starts_with(name) && l.contains(label))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum()
}

fn peak_rss_kb(pid: i32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

/// A tiny deterministic generator for garbage (no seed file, no dependency).
struct Bytes(u64);
impl Bytes {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn vec(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next() as u8).collect()
    }
}

/// A header whose sender id claims 1 GiB: magic, schema, kind, then a varint length.
fn huge_sender_header() -> Vec<u8> {
    let real = wire::encode(
        "x",
        0,
        0,
        &SampleRequest {
            task: Task::PushGrasp,
            batch_size: 1,
        },
    );
    // magic (4 bytes) + schema (varint, 1 byte) + kind (varint, 1 byte).
    let mut b = real[..6].to_vec();
    b.push(0xfd); // u64 varint follows
    b.extend_from_slice(&(1u64 << 30).to_le_bytes());
    b.extend_from_slice(b"actor");
    b
}

#[test]
fn forged_messages_neither_crash_nor_stall_nor_bloat_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let base = |mode: &str| -> Vec<String> {
        let mut a = loopback_args("h", dir.path(), mode, format!("tcp/127.0.0.1:{port}"));
        a.extend(settings());
        a
    };
    let logs = dir.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let spawn = |mode: &str, role: &str, n: &str| {
        let mut a = base(mode);
        a.push(role.into());
        Proc::spawn(Path::new(BIN), &a, &logs.join(format!("{n}.log")), n)
    };
    let mut replay = spawn("router", "replay", "replay");
    std::thread::sleep(Duration::from_millis(500));
    let mut learner = spawn("client", "learner", "learner");
    let mut actor = spawn("client", "actor", "actor");
    let addr = |p: &Proc| logged_metrics_addr(p, Duration::from_secs(60)).expect("metrics address");
    let (m_replay, m_learner, m_actor) = (addr(&replay), addr(&learner), addr(&actor));
    let version = |a: &str, name: &str| metric(a, name, "push-grasp");
    let ok = wait_for(Duration::from_secs(180), || {
        version(&m_actor, "armada_actor_weights_version") >= 2.0
    });
    assert!(ok, "the run never started:\n{}", actor.log_text());

    // The attacker: a client of the router, like any actor.
    let mut cfg = Config::default();
    cfg.run.id = "h".into();
    cfg.bus.mode = BusMode::Client;
    cfg.bus.connect = vec![format!("tcp/127.0.0.1:{port}")];
    cfg.bus.max_message_bytes = 64 << 20;
    cfg.bus.reassembly_budget_bytes = 64 << 20;
    let bus = Bus::open(&cfg, "mallory", "mallory", &Metrics::new()).unwrap();
    let keys = bus.keys().clone();
    let t_key = keys.transitions(Task::PushGrasp);
    let w_key = keys.weights(Task::PushGrasp);
    let p_key = keys.priorities(Task::PushGrasp);
    // Capture genuine traffic to replay and to re-announce.
    let captured: Arc<Mutex<Vec<(wire::Header, Transition)>>> = Arc::default();
    let weights: Arc<Mutex<Option<WeightsAnnounce>>> = Arc::default();
    let (c, w) = (captured.clone(), weights.clone());
    let _s1 = bus
        .subscribe::<Transition, _>(&t_key, move |env| {
            let mut c = c.lock().unwrap();
            if c.len() < 50 && !env.header.sender.starts_with("forged") {
                c.push((env.header, env.body));
            }
        })
        .unwrap();
    let _s2 = bus
        .subscribe::<WeightsAnnounce, _>(&w_key, move |env| {
            *w.lock().unwrap() = Some(env.body);
        })
        .unwrap();
    assert!(wait_for(Duration::from_secs(120), || {
        captured.lock().unwrap().len() >= 5 && weights.lock().unwrap().is_some()
    }));
    // Stop listening: the router would otherwise send this client its own flood.
    drop((_s1, _s2));
    eprintln!("captured genuine traffic; attacking");

    let before = [&replay, &learner, &actor].map(|p| peak_rss_kb(p.pid()));
    let learner_v0 = version(&m_learner, "armada_learner_weights_version");
    let actor_v0 = version(&m_actor, "armada_actor_weights_version");
    let inserts0 = metric(&m_replay, "armada_replay_inserts_total", "push-grasp");

    let mut rng = Bytes(0x9e37_79b9_7f4a_7c15);
    let start = Instant::now();
    let mut round = 0u64;
    let actor_acks = {
        let c = captured.lock().unwrap();
        keys.acks(&c[0].0.sender)
    };
    let every_key = [&t_key, &w_key, &p_key, &actor_acks];
    while start.elapsed() < ATTACK {
        round += 1;
        for key in every_key {
            // Chunks: u32::MAX pieces; pieces larger than their message; a count that
            // does not fit the length.
            for chunk in [
                Chunk {
                    message_id: round,
                    index: 0,
                    count: u32::MAX,
                    total_len: 4096,
                    data: vec![0; 16].into(),
                },
                Chunk {
                    message_id: round,
                    index: 1,
                    count: 3,
                    total_len: 3000,
                    data: vec![0; 2900].into(),
                },
                Chunk {
                    message_id: round,
                    index: 0,
                    count: 2,
                    total_len: u64::MAX,
                    data: vec![0; 8].into(),
                },
            ] {
                bus.put_raw(key, wire::encode("forged-chunk.1", 0, 0, &chunk))
                    .unwrap();
            }
            // Partial messages that never complete, from a few senders: the budget.
            for s in 0..6 {
                let chunk = Chunk {
                    message_id: round,
                    index: 0,
                    count: 16,
                    total_len: MAX_MESSAGE_BYTES as u64,
                    data: vec![7; 65536].into(),
                };
                bus.put_raw(
                    key,
                    wire::encode(&format!("forged-partial{s}.1"), 0, 0, &chunk),
                )
                .unwrap();
            }
            // A header claiming 1 GiB; garbage; a truncated and an oversized message.
            bus.put_raw(key, huge_sender_header()).unwrap();
            let n = (rng.next() % 2000) as usize;
            bus.put_raw(key, rng.vec(n)).unwrap();
            let (h, t) = captured.lock().unwrap()[0].clone();
            let real = wire::encode(&h.sender, h.seq, h.policy_version, &t);
            let cut = (rng.next() as usize) % real.len();
            bus.put_raw(key, real[..cut].to_vec()).unwrap();
            if round % 10 == 1 {
                bus.put_raw(key, vec![0x41; MAX_MESSAGE_BYTES + 1]).unwrap();
            }
        }
        // Weights: u64::MAX from a forged learner with garbage; from a non-learner;
        // genuine weights re-announced 5 000 versions ahead.
        let genuine = weights.lock().unwrap().clone().unwrap();
        let forged = [
            (
                "learner.1",
                WeightsAnnounce {
                    version: u64::MAX,
                    weights: vec![1, 2, 3].into(),
                    ..genuine.clone()
                },
            ),
            (
                "mallory.1",
                WeightsAnnounce {
                    version: genuine.version + 1,
                    ..genuine.clone()
                },
            ),
            (
                "learner.2",
                WeightsAnnounce {
                    version: genuine.version + 5_000,
                    ..genuine.clone()
                },
            ),
        ];
        for (sender, w) in &forged {
            bus.put_raw(&w_key, wire::encode(sender, 0, w.version, w))
                .unwrap();
        }
        // An lz4 blob that claims a 4096 × 4096 heightmap from one byte.
        let (_, real_t) = captured.lock().unwrap()[0].clone();
        let bomb = Observation::PushGrasp(HeightmapObs {
            height: 4096,
            width: 4096,
            colour: Blob {
                codec: Codec::Lz4,
                raw_len: 4096 * 4096 * 3,
                data: vec![0].into(),
            },
            depth: Blob {
                codec: Codec::Lz4,
                raw_len: 4096 * 4096 * 2,
                data: vec![0].into(),
            },
        });
        let t = Transition {
            next_obs: bomb,
            step: 1,
            obs: None,
            ..real_t.clone()
        };
        bus.put_raw(&t_key, wire::encode("forged-lz4.1", 1, 0, &t))
            .unwrap();
        // Step u32::MAX (with its observation, so it is otherwise a valid insert), from
        // a new forged sender each round: more senders than the replay remembers.
        let obs = real_t.obs.clone().or_else(|| Some(real_t.next_obs.clone()));
        let t = Transition {
            step: u32::MAX,
            obs,
            oldest_unacked: 1,
            ..real_t.clone()
        };
        bus.put_raw(
            &t_key,
            wire::encode(&format!("forged-sender{round}.1"), 1, 0, &t),
        )
        .unwrap();
        // Replayed sequence numbers: genuine transitions sent again as they were.
        for (h, t) in captured.lock().unwrap().iter().take(5) {
            bus.put_raw(&t_key, wire::encode(&h.sender, h.seq, h.policy_version, t))
                .unwrap();
        }
        // A sample request for 65 536 items is refused.
        let reply = bus.query::<_, SampleReply>(
            &keys.sample(Task::PushGrasp),
            &SampleRequest {
                task: Task::PushGrasp,
                batch_size: 65_536,
            },
            Duration::from_millis(500),
        );
        assert!(reply.is_err(), "a 65 536-item sample was served");
        std::thread::sleep(Duration::from_millis(50));
    }
    eprintln!(
        "attack: {round} rounds in {:.1} s",
        start.elapsed().as_secs_f64()
    );

    // Everyone is alive and training goes on.
    for p in [&mut replay, &mut learner, &mut actor] {
        assert!(
            !p.exited(),
            "{} died under attack:\n{}",
            p.name,
            p.log_text()
        );
    }
    let ok = wait_for(Duration::from_secs(120), || {
        version(&m_learner, "armada_learner_weights_version") > learner_v0 + 2.0
            && version(&m_actor, "armada_actor_weights_version") > actor_v0 + 2.0
            && metric(&m_replay, "armada_replay_inserts_total", "push-grasp") > inserts0 + 2.0
    });
    assert!(
        ok,
        "training stalled after the attack (learner v{learner_v0} -> {}, actor v{actor_v0} -> {}):\nactor:\n{}",
        version(&m_learner, "armada_learner_weights_version"),
        version(&m_actor, "armada_actor_weights_version"),
        actor.log_text()
    );
    // The actor never took a forged version: it acts with one the learner made.
    assert!(
        version(&m_actor, "armada_actor_weights_version")
            <= version(&m_learner, "armada_learner_weights_version"),
        "the actor runs a version the learner never broadcast"
    );

    // Peak memory stayed within the stated bound.
    for (p, b) in [&replay, &learner, &actor].iter().zip(before) {
        let now = peak_rss_kb(p.pid());
        assert!(
            now <= b + RSS_GROWTH_BOUND_KB,
            "{}: peak RSS {} kB before the attack, {now} kB after (bound: +{RSS_GROWTH_BOUND_KB} kB)",
            p.name,
            b
        );
        eprintln!("{}: peak RSS {b} kB before, {now} kB after", p.name);
    }

    // Every kind of forged message was counted.
    let rejected = |a: &str, reason: &str| {
        metric(
            a,
            "armada_messages_rejected_total",
            &format!("reason=\"{reason}\""),
        )
    };
    for reason in ["invalid", "oversized", "malformed", "over_budget"] {
        assert!(
            rejected(&m_replay, reason) > 0.0,
            "replay: no `{reason}` rejections"
        );
    }
    for reason in [
        "weights_invalid",
        "weights_sender",
        "weights_version",
        "malformed",
        "over_budget",
    ] {
        assert!(
            rejected(&m_actor, reason) > 0.0,
            "actor: no `{reason}` rejections"
        );
    }
    assert!(metric(&m_replay, "armada_replay_duplicates_total", "push-grasp") > 0.0);
    assert!(
        metric(
            &m_replay,
            "armada_replay_senders_forgotten_total",
            "push-grasp"
        ) > 0.0
    );

    eprintln!("checked liveness, progress, memory and counters; restarting the replay");
    // The replay's log re-reads clean.
    actor.terminate(Duration::from_secs(20));
    learner.terminate(Duration::from_secs(20));
    let items = metric(&m_replay, "armada_replay_items", "push-grasp");
    assert_eq!(
        replay.terminate(Duration::from_secs(30)),
        Some(0),
        "{}",
        replay.log_text()
    );
    let mut again = spawn("router", "replay", "replay-again");
    let m_again = addr(&again);
    let ok = wait_for(Duration::from_secs(60), || {
        metric(&m_again, "armada_replay_items", "push-grasp") >= items
    });
    assert!(ok, "the restarted replay lost items:\n{}", again.log_text());
    assert_eq!(
        metric(&m_again, "armada_replay_log_damage_total", ""),
        0.0,
        "log damage"
    );
    again.terminate(Duration::from_secs(20));
}
