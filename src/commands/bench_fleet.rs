//! `armada bench fleet`: how far one replay process serves a fleet. For each fleet
//! size N (`--fleet-sizes`, default 1, 4, 16, 64, 256) a fresh replay process (the
//! router, on loopback) takes transitions from N synthetic actors — each its own Zenoh
//! session and adder in this process, publishing one stored, real-sized transition of
//! the task (`--task`) at `--fleet-rate` per second, without physics — while a
//! learner-shaped load in this process samples batches of 256, sends their priorities
//! back and broadcasts weights of the task's network size to every actor.
//!
//! Figures per N (`fleet_<task>_<N>_<figure>`): transitions stored/s, ack latency p50
//! and p99 (from `armada_actor_ack_seconds`), sample latency p50/p99 at batch 256,
//! priority updates/s, weights fan-out (publish → the last actor has them), replay RSS
//! and the CPU of the replay and of this process (actors and learner load), in cores.

use super::bench_data::{push_grasp_action, rendered_heightmap};
use super::bench_processes::{ChildProc, free_port, spawn_replay, wait_alive};
use crate::cli::{BenchArgs, CommonArgs};
use anyhow::{Context, bail};
use armada_actor::tasks::pick_place::PickPlaceEnv;
use armada_actor::{Adder, Step};
use armada_bus::Bus;
use armada_bus::weights::{WeightsPublisher, WeightsReceiver};
use armada_core::wire::{Action, ImageStateObs, KeyPriority, Observation};
use armada_core::{Config, Metrics, Task};
use armada_learner::ReplayClient;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Weights of the task's default network: compact push-grasp DQN ≈ 5 MB, SAC ≈ 2 MB
/// (the safetensors sizes the learner broadcasts).
fn weights_bytes(task: Task) -> usize {
    match task {
        Task::PushGrasp => 5 << 20,
        Task::PickPlace => 2 << 20,
    }
}

/// One stored observation of the task, as the simulator renders it.
fn stored_obs(cfg: &Config, task: Task) -> Observation {
    let seed = cfg.run.seed;
    match task {
        Task::PushGrasp => Observation::PushGrasp(rendered_heightmap(cfg).to_obs(true)),
        Task::PickPlace => {
            let sim = &cfg.sim.pick_place;
            let mut env = PickPlaceEnv::new(sim, seed);
            env.render_image = true;
            let o = env.reset(seed);
            let side = (o.image.len() / 3).isqrt() as u16;
            Observation::PickPlace(ImageStateObs::pack(side, &o.image, &o.state, true))
        }
    }
}

fn step(task: Task, obs: &Observation, i: u64) -> Step {
    let action = match task {
        Task::PushGrasp => push_grasp_action(i as usize),
        Task::PickPlace => Action::PickPlace {
            action: [0.1, -0.2, 0.3, 0.0, 0.0, 1.0, -1.0],
        },
    };
    Step {
        action,
        reward: 0.0,
        next_obs: obs.clone(),
        done: (i + 1).is_multiple_of(50),
        truncated: false,
        change: true,
        success: false,
        priority: 1.0,
        policy_version: 0,
    }
}

/// The q-quantile of histogram `name` in a Prometheus text page, from its cumulative
/// buckets summed over label sets (linear within a bucket, as `histogram_quantile`).
fn quantile(page: &str, name: &str, q: f64) -> f64 {
    let prefix = format!("{name}_bucket{{");
    let mut buckets: Vec<(f64, f64)> = vec![];
    for l in page.lines().filter(|l| l.starts_with(&prefix)) {
        let le = l
            .split("le=\"")
            .nth(1)
            .and_then(|r| r.split('"').next())
            .map(|v| {
                if v == "+Inf" {
                    f64::INFINITY
                } else {
                    v.parse().unwrap_or(f64::NAN)
                }
            });
        let count = l.rsplit(' ').next().and_then(|v| v.parse::<f64>().ok());
        if let (Some(le), Some(count)) = (le, count) {
            match buckets.iter_mut().find(|(b, _)| *b == le) {
                Some(b) => b.1 += count,
                None => buckets.push((le, count)),
            }
        }
    }
    buckets.sort_by(|a, b| a.0.total_cmp(&b.0));
    let Some(&(_, total)) = buckets.last() else {
        return f64::NAN;
    };
    if total == 0.0 {
        return f64::NAN;
    }
    let rank = q * total;
    let (mut lo, mut below) = (0.0, 0.0);
    for &(hi, count) in &buckets {
        if count >= rank {
            if hi.is_infinite() {
                return lo;
            }
            let inside = (count - below).max(1.0);
            return lo + (hi - lo) * (rank - below) / inside;
        }
        (lo, below) = (hi, count);
    }
    lo
}

fn sorted_quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// (utime + stime) seconds of process `pid` (Linux `/proc`).
fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map(|(_, r)| r.split_whitespace().collect())
        .unwrap_or_default();
    let tick = 100.0; // USER_HZ on Linux
    let f = |i: usize| {
        fields
            .get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (f(11) + f(12)) / tick
}

fn rss_mb(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

struct Figures {
    stored_per_s: f64,
    ack_p50_ms: f64,
    ack_p99_ms: f64,
    sample_p50_ms: f64,
    sample_p99_ms: f64,
    priority_updates_per_s: f64,
    fanout_ms: f64,
    replay_rss_mb: f64,
    replay_cpu: f64,
    fleet_cpu: f64,
}

fn one_fleet(
    common: &CommonArgs,
    task: Task,
    n: usize,
    rate: f64,
    seconds: f64,
    obs: &Observation,
) -> anyhow::Result<Figures> {
    let tmp = tempfile::tempdir()?;
    let port = free_port()?;
    let run_id = format!("fleet-{}-{n}", std::process::id());
    let table = task.as_str();
    let log = tmp.path().join("replay.log");
    let sets = [
        format!("replay.{table}.capacity=20000"),
        format!("replay.{table}.min_size_to_sample=256"),
        format!("replay.{table}.error_buffer=1e15"),
        "replay.max_senders=1024".to_string(),
    ];
    let sets: Vec<&str> = sets.iter().map(String::as_str).collect();
    let child: ChildProc = spawn_replay(tmp.path(), &run_id, port, &sets)?;
    let replay_pid = child.0.id();
    // Every session is a client of the replay, the router (as across hosts).
    let mut cfg = Config::loopback_peer(&run_id, port);
    cfg.bus.mode = armada_core::config::BusMode::Client;
    cfg.adder = common.load_config()?.adder;
    let metrics = Metrics::new();
    let learner_bus = Bus::open(&cfg, "learner", "learner", &metrics)?;
    wait_alive(&learner_bus, "replay", Duration::from_secs(30))
        .with_context(|| format!("replay log: {}", log.display()))?;

    // The actors: a session, an adder and a weights receiver each.
    let network = "bench-fleet";
    let mut actors = Vec::with_capacity(n);
    for i in 0..n {
        let bus = Bus::open(&cfg, "actor", &format!("actor-{i}"), &metrics)
            .with_context(|| format!("opening actor session {i} of {n}"))?;
        let adder = Adder::new(&bus, task, &cfg.adder)?;
        let rx = WeightsReceiver::new(&bus, task, network, Arc::new(|_| Ok(())))?;
        actors.push((bus, adder, rx));
    }
    // Enough items for batches of 256 before the clock starts.
    {
        // Its own registry: its acks are not the fleet's.
        let bus = Bus::open(&cfg, "actor", "prefill", &Metrics::new())?;
        let mut adder = Adder::new(&bus, task, &cfg.adder)?;
        adder.begin_episode(obs.clone());
        for k in 0..300 {
            adder.add(step(task, obs, k))?;
            if (k + 1).is_multiple_of(50) {
                adder.begin_episode(obs.clone());
            }
        }
        if !adder.flush(Duration::from_secs(60)) {
            bail!(
                "the replay did not acknowledge the prefill: {:?}",
                adder.stats()
            );
        }
    }
    std::thread::sleep(Duration::from_millis(500));
    let prefilled = ReplayClient::new(&learner_bus, task).stats(Duration::from_secs(10))?;
    if prefilled.inserts != 300 {
        bail!(
            "the prefill stored {} of 300 transitions",
            prefilled.inserts
        );
    }

    let stop = Arc::new(AtomicBool::new(false));
    let cpu0 = (cpu_seconds(replay_pid), cpu_seconds(std::process::id()));
    let t0 = Instant::now();
    let mut receivers = vec![];
    let handles: Vec<_> = actors
        .into_iter()
        .enumerate()
        .map(|(i, (bus, mut adder, rx))| {
            receivers.push(rx);
            let (stop, obs) = (stop.clone(), obs.clone());
            std::thread::spawn(move || -> anyhow::Result<u64> {
                let _bus = bus;
                let period = Duration::from_secs_f64(1.0 / rate);
                // Spread the actors' phases over one period.
                let start = Instant::now() + period.mul_f64(i as f64 / n as f64);
                let mut k = 0u64;
                adder.begin_episode(obs.clone());
                while !stop.load(Ordering::Relaxed) {
                    let due = start + period.mul_f64(k as f64);
                    std::thread::sleep(due.saturating_duration_since(Instant::now()));
                    adder.add(step(task, &obs, k))?;
                    if (k + 1).is_multiple_of(50) {
                        adder.begin_episode(obs.clone());
                    }
                    k += 1;
                }
                adder.flush(Duration::from_secs(30));
                Ok(k)
            })
        })
        .collect();

    // The learner-shaped load: weights of the network's size every 2 s, timed until
    // the last actor has them (a thread of its own), and batches of 256 sampled with
    // their priorities sent back.
    let publisher = WeightsPublisher::new(&learner_bus, task)?;
    let broadcaster = {
        let stop = stop.clone();
        std::thread::spawn(move || -> anyhow::Result<Vec<f64>> {
            let weights = vec![7u8; weights_bytes(task)];
            let mut fanout_ms = vec![];
            let mut version = 0u64;
            std::thread::sleep(Duration::from_millis(500));
            while !stop.load(Ordering::Relaxed) {
                version += 1;
                let sent = Instant::now();
                publisher.publish(version, version, network, weights.clone())?;
                let all = || {
                    receivers
                        .iter()
                        .all(|r| r.newer_than(version - 1).is_some())
                };
                while !all() && sent.elapsed() < Duration::from_secs(10) {
                    std::thread::sleep(Duration::from_millis(1));
                }
                if all() {
                    fanout_ms.push(sent.elapsed().as_secs_f64() * 1e3);
                } else {
                    tracing::warn!("weights v{version} did not reach every actor within 10 s");
                }
                std::thread::sleep(Duration::from_secs(2));
            }
            Ok(fanout_ms)
        })
    };
    let mut client = ReplayClient::new(&learner_bus, task);
    let mut sample_ms = vec![];
    let mut priority_updates = 0u64;
    let deadline = t0 + Duration::from_secs_f64(seconds);
    while Instant::now() < deadline {
        let s = Instant::now();
        match client.try_sample(256, Duration::from_secs(5)) {
            Ok(reply) if !reply.items.is_empty() => {
                sample_ms.push(s.elapsed().as_secs_f64() * 1e3);
                let updates: Vec<KeyPriority> = reply
                    .items
                    .iter()
                    .map(|it| KeyPriority {
                        key: it.key,
                        priority: 0.5,
                    })
                    .collect();
                priority_updates += updates.len() as u64;
                client.update_priorities(updates)?;
            }
            _ => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    stop.store(true, Ordering::Relaxed);
    let elapsed = t0.elapsed().as_secs_f64();
    let cpu1 = (cpu_seconds(replay_pid), cpu_seconds(std::process::id()));
    let rss = rss_mb(replay_pid);
    let mut fanout_ms = match broadcaster.join() {
        Ok(r) => r?,
        Err(_) => bail!("the weights broadcaster panicked"),
    };
    for h in handles {
        match h.join() {
            Ok(r) => {
                r?;
            }
            Err(_) => bail!("a synthetic actor panicked"),
        }
    }
    let stats = client.stats(Duration::from_secs(10))?;
    let page = metrics.render();
    let ack_p50 = quantile(&page, "armada_actor_ack_seconds", 0.5) * 1e3;
    let ack_p99 = quantile(&page, "armada_actor_ack_seconds", 0.99) * 1e3;
    // The prefill is not part of the rate.
    let stored = stats.inserts.saturating_sub(prefilled.inserts) as f64;
    drop(child);
    Ok(Figures {
        stored_per_s: stored / elapsed,
        ack_p50_ms: ack_p50,
        ack_p99_ms: ack_p99,
        sample_p50_ms: sorted_quantile(&mut sample_ms.clone(), 0.5),
        sample_p99_ms: sorted_quantile(&mut sample_ms, 0.99),
        priority_updates_per_s: priority_updates as f64 / elapsed,
        fanout_ms: sorted_quantile(&mut fanout_ms, 0.5),
        replay_rss_mb: rss,
        replay_cpu: (cpu1.0 - cpu0.0) / elapsed,
        fleet_cpu: (cpu1.1 - cpu0.1) / elapsed,
    })
}

pub fn bench(
    common: &CommonArgs,
    args: &BenchArgs,
    emit: &dyn Fn(&str, f64, &str),
) -> anyhow::Result<()> {
    let task = common.task.unwrap_or(Task::PushGrasp);
    let cfg = common.load_config()?;
    let obs = stored_obs(&cfg, task);
    let rate = args.fleet_rate.unwrap_or(match task {
        Task::PushGrasp => 5.0,
        Task::PickPlace => 50.0,
    });
    if !(rate > 0.0 && rate <= 10_000.0) {
        bail!("--fleet-rate must be in (0, 10000] transitions/s per actor");
    }
    let t = task.as_str().replace('-', "_");
    // A smoke run (`ARMADA_SMOKE_SECONDS`, the README test): two small fleets, briefly.
    let smoke = crate::smoke::seconds().is_some();
    let (sizes, seconds): (Vec<usize>, f64) = if smoke {
        (
            args.fleet_sizes
                .iter()
                .copied()
                .filter(|&n| n <= 4)
                .take(2)
                .collect(),
            args.fleet_seconds.min(3.0),
        )
    } else {
        (args.fleet_sizes.clone(), args.fleet_seconds)
    };
    if !(seconds > 0.0 && seconds <= 3600.0) {
        bail!("--fleet-seconds must be in (0, 3600]");
    }
    for &n in &sizes {
        if n == 0 || n > 1024 {
            bail!("fleet sizes must be in 1..=1024 (got {n})");
        }
        tracing::info!("fleet of {n} {task} actors at {rate}/s each for {seconds} s");
        let f = one_fleet(common, task, n, rate, seconds, &obs)
            .with_context(|| format!("fleet of {n}"))?;
        let name = |what: &str| format!("fleet_{t}_{n}_{what}");
        emit(&name("offered_per_s"), n as f64 * rate, "transitions/s");
        emit(&name("inserts_per_s"), f.stored_per_s, "transitions/s");
        emit(&name("ack_p50_ms"), f.ack_p50_ms, "ms");
        emit(&name("ack_p99_ms"), f.ack_p99_ms, "ms");
        emit(&name("sample_b256_p50_ms"), f.sample_p50_ms, "ms");
        emit(&name("sample_b256_p99_ms"), f.sample_p99_ms, "ms");
        emit(
            &name("priority_updates_per_s"),
            f.priority_updates_per_s,
            "updates/s",
        );
        emit(&name("weights_fanout_ms"), f.fanout_ms, "ms");
        emit(&name("replay_rss_mb"), f.replay_rss_mb, "MB");
        emit(&name("replay_cpu_cores"), f.replay_cpu, "cores");
        emit(&name("actors_learner_cpu_cores"), f.fleet_cpu, "cores");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 100 observations: 50 in (0, 1 ms], 49 in (1, 10 ms], 1 above 10 ms.
    #[test]
    fn quantiles_interpolate_within_buckets() {
        let page = "x_bucket{task=\"a\",le=\"0.001\"} 50\n\
                    x_bucket{task=\"a\",le=\"0.01\"} 99\n\
                    x_bucket{task=\"a\",le=\"+Inf\"} 100\n\
                    x_count{task=\"a\"} 100\n";
        assert!((quantile(page, "x", 0.5) - 0.001).abs() < 1e-9);
        let p99 = quantile(page, "x", 0.99);
        assert!((p99 - 0.01).abs() < 1e-9, "{p99}");
        assert!(quantile("", "x", 0.5).is_nan());
    }
}
