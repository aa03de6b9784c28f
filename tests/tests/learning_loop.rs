//! The learning loop on one in-process bus with real roles: an actor's transitions
//! reach the replay, the learner samples them and sends priorities back, and its
//! weight broadcasts reach the actor, whose weights version advances.

use armada_actor::{RolloutOptions, run_push_grasp};
use armada_bus::Bus;
use armada_core::config::{BusMode, NetPreset};
use armada_core::{Config, Metrics};
use armada_replay::ReplayService;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

fn metric(m: &Metrics, name: &str) -> f64 {
    m.render()
        .lines()
        .filter(|l| l.starts_with(name) && !l.starts_with('#'))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .fold(0.0, f64::max)
}

#[test]
fn priorities_flow_back_and_weights_reach_the_actor() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = Config::default();
    cfg.run.id = "loop".into();
    cfg.run.dir = dir.path().into();
    cfg.bus.mode = BusMode::InProcess;
    cfg.metrics.addr.clear();
    cfg.net.push_grasp.preset = NetPreset::Tiny;
    cfg.sim.push_grasp.num_objects = 3;
    cfg.learner.broadcast_every = 1;
    cfg.replay.push_grasp.min_size_to_sample = 2;
    cfg.actor.push_grasp.initial_weights_wait_s = 5.0;
    std::fs::create_dir_all(cfg.run_path()).unwrap();
    let metrics = Metrics::new();
    let bus = Bus::open(&cfg, "replay", "replay", &metrics).unwrap();
    let replay = ReplayService::start(&cfg, &bus).unwrap();
    let learner =
        armada_learner::spawn_push_grasp(&cfg, &bus.attach(&cfg, "learner", "learner").unwrap())
            .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let actor_bus = bus.attach(&cfg, "actor", "actor-0").unwrap();
    let (c, s) = (cfg.clone(), stop.clone());
    let actor = std::thread::spawn(move || {
        run_push_grasp(
            &c,
            &actor_bus,
            RolloutOptions {
                index: 0,
                stop: s,
                records: None,
                start_action: 0,
            },
        )
    });
    let ok = armada_tests::wait_for(Duration::from_secs(120), || {
        metric(&metrics, "armada_replay_priority_updates_total") >= 1.0
            && metric(&metrics, "armada_actor_weights_version") >= 2.0
    });
    stop.store(true, Ordering::Relaxed);
    let actions = actor.join().unwrap().unwrap();
    let summary = learner.stop().unwrap();
    replay.shutdown();
    assert!(
        ok,
        "priority updates {}, actor weights version {}, learner updates {}",
        metric(&metrics, "armada_replay_priority_updates_total"),
        metric(&metrics, "armada_actor_weights_version"),
        summary.updates
    );
    assert!(actions >= 2);
    assert!(summary.updates >= 1 && summary.version >= 2, "{summary:?}");
    assert!(metric(&metrics, "armada_learner_updates_total") >= 1.0);
}
