//! The replay service with real adders and a real learner client on one in-process bus
//! (the single-process code path): exactly-once inserts, shared observations,
//! sampling, priorities, the rate limiter, restart from the data folder, bad input.

use armada_actor::{Adder, Step};
use armada_bus::Bus;
use armada_core::config::BusMode;
use armada_core::wire::{
    self, Action, HeightmapObs, KeyPriority, Observation, Primitive, SampleStatus, Transition,
};
use armada_core::{Config, Metrics, Task};
use armada_learner::ReplayClient;
use armada_replay::ReplayService;
use std::time::Duration;

fn config(run: &str, dir: &std::path::Path) -> Config {
    let mut c = Config::default();
    c.run.id = run.into();
    c.run.dir = dir.join("runs");
    c.bus.mode = BusMode::InProcess;
    c.metrics.addr.clear();
    c.replay.data_dir = dir.join("replay");
    c.replay.push_grasp.min_size_to_sample = 4;
    c.replay.push_grasp.samples_per_insert = 2.0;
    c.replay.push_grasp.error_buffer = 8.0;
    c.replay.sample_timeout_ms = 300;
    c.replay.snapshot_interval_s = 3600.0;
    c
}

fn obs(tag: u8) -> Observation {
    let n = 8 * 8;
    let colour: Vec<u8> = (0..n * 3).map(|i| (i as u8).wrapping_mul(tag)).collect();
    let depth: Vec<f32> = (0..n).map(|i| (i % 5) as f32 * 0.01 * tag as f32).collect();
    Observation::PushGrasp(HeightmapObs::pack(8, 8, &colour, &depth, true))
}

fn step(i: u32, done: bool) -> Step {
    Step {
        action: Action::PushGrasp {
            primitive: Primitive::Grasp,
            rotation: (i % 16) as u8,
            row: i as u16,
            col: 3,
        },
        reward: i as f32,
        next_obs: obs(i as u8 + 1),
        done,
        truncated: false,
        change: true,
        success: false,
        priority: 1.0,
        policy_version: 7,
    }
}

#[test]
fn inserts_share_observations_sample_and_survive_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config("svc", dir.path());
    let metrics = Metrics::new();
    let bus = Bus::open(&cfg, "replay", "replay", &metrics).unwrap();
    let service = ReplayService::start(&cfg, &bus).unwrap();
    let actor_bus = bus.attach(&cfg, "actor", "a0").unwrap();
    let mut adder = Adder::new(&actor_bus, Task::PushGrasp, &cfg.adder).unwrap();
    let client = ReplayClient::new(&bus, Task::PushGrasp);

    // Too few items: the request waits, then gets Retry (the rate limiter's min size).
    let r = client.try_sample(1, Duration::from_secs(5)).unwrap();
    assert!(matches!(r.status, SampleStatus::Retry { .. }), "{r:?}");

    // Two episodes of 5 steps.
    for ep in 0..2 {
        adder.begin_episode(obs(0));
        for i in 0..5u32 {
            adder.add(step(i, i == 4)).unwrap();
        }
        let _ = ep;
    }
    assert!(adder.flush(Duration::from_secs(10)), "{:?}", adder.stats());
    let stats = client.stats(Duration::from_secs(5)).unwrap();
    assert_eq!(stats.items, 10);
    let s = &stats.senders[actor_bus.sender_id()];
    assert_eq!(
        (s.stored, s.first_seq, s.last_seq, s.duplicates),
        (10, 1, 10, 0)
    );

    // Observations were resolved: step i's s_t is step i-1's s_{t+1}.
    let reply = client.sample(8, Duration::from_secs(5)).unwrap();
    assert_eq!(reply.items.len(), 8);
    for it in &reply.items {
        let step_i = it.transition.reward as u8;
        let expect_obs = if step_i == 0 { obs(0) } else { obs(step_i) };
        assert_eq!(*it.transition.obs, expect_obs);
        assert_eq!(*it.transition.next_obs, obs(step_i + 1));
        assert_eq!(it.behaviour_version, 7);
        assert!(it.weight > 0.0 && it.weight <= 1.0);
    }

    // Rate limiter: 10 inserts × 2 = 20 sampled items allowed (+ slack 8 − 8 offset):
    // after 8 + 12 more, a request must wait and time out.
    let r = client.sample(12, Duration::from_secs(5)).unwrap();
    assert_eq!(r.items.len(), 12);
    let r = client.try_sample(4, Duration::from_secs(5)).unwrap();
    assert!(
        matches!(r.status, SampleStatus::Retry { .. }),
        "rate limiter must hold: {r:?}"
    );

    // Priority updates flow back; stale keys are ignored.
    let mut c2 = client.clone();
    c2.update_priorities(vec![
        KeyPriority {
            key: 3,
            priority: 50.0,
        },
        KeyPriority {
            key: 999,
            priority: 1.0,
        },
    ])
    .unwrap();
    assert!(armada_tests::wait_for(Duration::from_secs(5), || {
        metrics
            .render()
            .contains("armada_replay_stale_priority_updates_total{table=\"push-grasp\"} 1")
    }));

    // A resent transition (same sender and sequence) is stored once.
    let dup = Transition {
        task: Task::PushGrasp,
        episode: 1,
        step: 0,
        obs: Some(obs(0)),
        action: Action::PushGrasp {
            primitive: Primitive::Push,
            rotation: 0,
            row: 0,
            col: 0,
        },
        reward: 0.0,
        next_obs: obs(1),
        done: false,
        truncated: false,
        change: false,
        success: false,
        initial_priority: 1.0,
        oldest_unacked: 3,
    };
    let bytes = wire::encode(actor_bus.sender_id(), 3, 7, &dup);
    actor_bus
        .put_encoded(
            &actor_bus.keys().transitions(Task::PushGrasp),
            wire::MessageKind::Transition,
            bytes,
        )
        .unwrap();
    // Garbage, and a message of the wrong kind, on the same key.
    actor_bus
        .put_raw(
            &actor_bus.keys().transitions(Task::PushGrasp),
            vec![0xde, 0xad],
        )
        .unwrap();
    actor_bus
        .put(
            &actor_bus.keys().transitions(Task::PushGrasp),
            1,
            0,
            &wire::Ack {
                task: Task::PushGrasp,
                highest_seq: 1,
            },
        )
        .unwrap();
    assert!(armada_tests::wait_for(Duration::from_secs(5), || {
        let s = client.stats(Duration::from_secs(5)).unwrap();
        s.senders[actor_bus.sender_id()].duplicates == 1
    }));
    assert_eq!(client.stats(Duration::from_secs(5)).unwrap().items, 10);
    assert_eq!(metrics.rejected_count("malformed"), 1);
    assert_eq!(metrics.rejected_count("wrong_kind"), 1);

    drop(adder);
    service.shutdown();

    // Restart from the data folder: items, sender state and priorities come back.
    let metrics2 = Metrics::new();
    let bus2 = Bus::open(&cfg, "replay", "replay", &metrics2).unwrap();
    let service2 = ReplayService::start(&cfg, &bus2).unwrap();
    let client2 = ReplayClient::new(&bus2, Task::PushGrasp);
    let stats = client2.stats(Duration::from_secs(5)).unwrap();
    assert_eq!(stats.items, 10);
    assert_eq!(stats.senders[actor_bus.sender_id()].last_seq, 10);
    assert_eq!(
        stats.samples, 20,
        "sampled-item count restored from the snapshot"
    );
    service2.shutdown();
}
