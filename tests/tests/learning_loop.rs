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

/// A tiny network on a 3-block scene, every role on one in-process bus.
fn small_config(id: &str, dir: &std::path::Path) -> Config {
    let mut cfg = Config::default();
    cfg.run.id = id.into();
    cfg.run.dir = dir.into();
    cfg.bus.mode = BusMode::InProcess;
    cfg.metrics.addr.clear();
    cfg.net.push_grasp.preset = NetPreset::Tiny;
    cfg.sim.push_grasp.num_objects = 3;
    cfg.learner.broadcast_every = 1;
    cfg.replay.push_grasp.min_size_to_sample = 2;
    cfg.actor.push_grasp.initial_weights_wait_s = 5.0;
    cfg
}

/// The replay service and the push-grasp learner on a new bus.
fn start_replay_and_learner(
    cfg: &Config,
) -> (Metrics, Bus, ReplayService, armada_learner::LearnerHandle) {
    std::fs::create_dir_all(cfg.run_path()).unwrap();
    let metrics = Metrics::new();
    let bus = Bus::open(cfg, "replay", "replay", &metrics).unwrap();
    let replay = ReplayService::start(cfg, &bus).unwrap();
    let learner =
        armada_learner::spawn_push_grasp(cfg, &bus.attach(cfg, "learner", "learner").unwrap())
            .unwrap();
    (metrics, bus, replay, learner)
}

#[test]
fn priorities_flow_back_and_weights_reach_the_actor() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small_config("loop", dir.path());
    let (metrics, bus, replay, learner) = start_replay_and_learner(&cfg);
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
                prior: false,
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

/// A prior actor beside the network's actor: every action it takes is drawn inside
/// the action mask or by the depth heuristic, never by the network, and it keeps to
/// its own pace (its warm-up, then `prior_actions_per_update` per learner update).
#[test]
fn a_prior_actor_acts_without_the_network_at_its_own_pace() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = small_config("prior", dir.path());
    cfg.train.prior_actors = 1;
    cfg.actor.push_grasp.prior_warmup_actions = 6;
    cfg.actor.push_grasp.prior_actions_per_update = 1.0;
    let (_metrics, bus, replay, learner) = start_replay_and_learner(&cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let actors: Vec<_> = [("actor-0", 0, false), ("prior-0", 1, true)]
        .into_iter()
        .map(|(id, index, prior)| {
            let actor_bus = bus.attach(&cfg, "actor", id).unwrap();
            let (c, s, tx) = (cfg.clone(), stop.clone(), tx.clone());
            std::thread::spawn(move || {
                run_push_grasp(
                    &c,
                    &actor_bus,
                    RolloutOptions {
                        index,
                        stop: s,
                        records: Some(tx),
                        start_action: 0,
                        prior,
                    },
                )
            })
        })
        .collect();
    drop(tx);
    let mut records = vec![];
    let deadline = std::time::Instant::now() + Duration::from_secs(180);
    while std::time::Instant::now() < deadline {
        if let Ok(r) = rx.recv_timeout(Duration::from_millis(200)) {
            records.push(r);
        }
        let priors = records.iter().filter(|r| r.prior).count();
        if priors >= 12 && records.len() - priors >= 4 {
            break;
        }
    }
    stop.store(true, Ordering::Relaxed);
    for a in actors {
        a.join().unwrap().unwrap();
    }
    records.extend(rx.try_iter());
    let summary = learner.stop().unwrap();
    replay.shutdown();
    let prior: Vec<_> = records.iter().filter(|r| r.prior).collect();
    assert!(
        prior.len() >= 12,
        "{} prior actions after {} updates",
        prior.len(),
        summary.updates
    );
    assert!(records.iter().any(|r| !r.prior && r.actor == "actor-0"));
    for r in &prior {
        assert_eq!(r.actor, "prior-0");
        assert!(
            r.explored || r.heuristic,
            "a prior action from the network: {r:?}"
        );
        assert_eq!(r.epsilon, 1.0);
    }
    // Warm-up, one per update, and the lag of one broadcast (plus the step that was
    // allowed when the last broadcast arrived).
    let allowed = 6 + summary.updates as usize + 1 + 1;
    assert!(
        prior.len() <= allowed,
        "{} prior actions, {} allowed after {} updates",
        prior.len(),
        allowed,
        summary.updates
    );
}
