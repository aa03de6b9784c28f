//! `armada bench replay|bus`: throughput measurements, one JSON line per figure with
//! `--json`. Multi-process figures start a second `armada` process on loopback.

use super::bench_data::{push_grasp_action, rendered_heightmap};
use super::bench_processes::{free_port, spawn_replay, spawn_self, wait_alive};
use crate::cli::{BenchArgs, BenchWhat, CommonArgs, SinkArgs};
use crate::process;
use anyhow::{Context, bail};
use armada_actor::{Adder, Step};
use armada_bus::Bus;
use armada_core::wire::{self, HeightmapObs, KeyPriority, Observation};
use armada_core::{Config, Metrics, Task};
use armada_learner::ReplayClient;
use armada_replay::sum_tree::SumTree;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

struct Reporter {
    json: bool,
}

impl Reporter {
    fn emit(&self, name: &str, value: f64, unit: &str) {
        if self.json {
            println!(
                "{}",
                serde_json::json!({"bench": name, "value": value, "unit": unit})
            );
        } else {
            println!("{name:<34} {value:>16.1} {unit}");
        }
    }
    fn note(&self, text: &str) {
        if !self.json {
            eprintln!("{text}");
        } else {
            tracing::info!("{text}");
        }
    }
}

pub fn run(common: &CommonArgs, args: &BenchArgs) -> anyhow::Result<()> {
    let r = Reporter { json: args.json };
    let scale = crate::smoke::bench_scale(args.scale);
    match args.what {
        BenchWhat::Replay => bench_replay(common, scale, &r),
        BenchWhat::Bus => bench_bus(common, scale, &r),
        BenchWhat::Net => {
            crate::commands::bench_net::bench(common, args, &|n, v, u| r.emit(n, v, u))
        }
        BenchWhat::Sac => {
            crate::commands::bench_sac::bench(common, scale, &|n, v, u| r.emit(n, v, u))
        }
        BenchWhat::Fuzz => {
            crate::commands::bench_fuzz::bench(common, scale, &|n, v, u| r.emit(n, v, u))
        }
        BenchWhat::Sim => crate::commands::sim::bench(common, scale, &|n, v, u| r.emit(n, v, u)),
        BenchWhat::Fleet => {
            crate::commands::bench_fleet::bench(common, args, &|n, v, u| r.emit(n, v, u))
        }
    }
}

fn scaled(n: f64, scale: f64) -> usize {
    ((n * scale).round() as usize).max(1)
}

/// A push-grasp observation of random (incompressible) bytes, `side_h × side_w`.
fn random_obs(rng: &mut ChaCha8Rng, h: u16, w: u16) -> Observation {
    let n = h as usize * w as usize;
    let colour: Vec<u8> = (0..n * 3).map(|_| rng.random()).collect();
    let depth: Vec<f32> = (0..n).map(|_| rng.random::<f32>() * 0.3).collect();
    Observation::PushGrasp(HeightmapObs::pack(h, w, &colour, &depth, false))
}

fn step(obs: &Observation, i: usize, episode_len: usize) -> Step {
    Step {
        action: push_grasp_action(i),
        reward: (i % 3) as f32 * 0.5,
        next_obs: obs.clone(),
        done: (i + 1).is_multiple_of(episode_len),
        truncated: false,
        change: i.is_multiple_of(2),
        success: false,
        priority: 1.0 + (i % 10) as f32,
        policy_version: 0,
    }
}

/// Bytes one transition message takes on the wire; `first` steps also carry s_0.
fn message_bytes(obs: &Observation, first: bool) -> usize {
    wire::encode(
        "actor-0.1765000000000",
        12345,
        3,
        &super::bench_data::grasp_transition(obs, first),
    )
    .len()
}

/// Sample requests a pipelined sampler keeps outstanding in `bench replay`.
const SAMPLES_IN_FLIGHT: usize = 4;

/// Priority updates the replay has applied or refused as stale.
fn handled_priority_updates(client: &ReplayClient) -> anyhow::Result<u64> {
    let s = client.stats(Duration::from_secs(10))?;
    Ok(s.priority_updates + s.stale_priority_updates)
}

/// Feeds `n` transitions through an adder and waits for every acknowledgement.
fn feed(adder: &mut Adder, obs: &Observation, n: usize, episode_len: usize) -> anyhow::Result<f64> {
    let t0 = Instant::now();
    for i in 0..n {
        if i % episode_len == 0 {
            adder.begin_episode(obs.clone());
        }
        adder.add(step(obs, i, episode_len))?;
    }
    let sent = t0.elapsed().as_secs_f64();
    if !adder.flush(Duration::from_secs(300)) {
        bail!(
            "the replay did not acknowledge every transition: {:?}",
            adder.stats()
        );
    }
    let total = t0.elapsed().as_secs_f64();
    tracing::debug!("{n} transitions: sent in {sent:.3} s, all acknowledged after {total:.3} s");
    Ok(total)
}

fn bench_replay(common: &CommonArgs, scale: f64, r: &Reporter) -> anyhow::Result<()> {
    let seed = common.seed.unwrap_or(1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);

    // 1. Sum tree, in process, 1M items.
    let leaves = 1 << 20;
    let mut tree = SumTree::new(leaves);
    for i in 0..leaves {
        tree.set(i, rng.random::<f64>() + 1e-3);
    }
    let n = scaled(2_000_000.0, scale);
    let us: Vec<f64> = (0..n).map(|_| rng.random::<f64>() * tree.total()).collect();
    let t0 = Instant::now();
    let mut acc = 0usize;
    for &u in &us {
        acc = acc.wrapping_add(tree.find(u).unwrap_or(0));
    }
    let dt = t0.elapsed().as_secs_f64();
    std::hint::black_box(acc);
    r.emit("sumtree_sample_per_s", n as f64 / dt, "samples/s");
    let ups: Vec<(usize, f64)> = (0..n)
        .map(|_| (rng.random_range(0..leaves), rng.random::<f64>()))
        .collect();
    let t0 = Instant::now();
    for &(i, v) in &ups {
        tree.set(i, v);
    }
    let dt = t0.elapsed().as_secs_f64();
    std::hint::black_box(tree.total());
    r.emit("sumtree_update_per_s", n as f64 / dt, "updates/s");
    // The same updates in batches of 256, as a priority message applies them.
    let ups: Vec<(usize, f64)> = ups.iter().map(|&(i, v)| (i, v + 1.0)).collect();
    let t0 = Instant::now();
    for batch in ups.chunks(256) {
        tree.set_many(batch);
    }
    let dt = t0.elapsed().as_secs_f64();
    std::hint::black_box(tree.total());
    r.emit("sumtree_update_batch256_per_s", n as f64 / dt, "updates/s");

    // 2. Bytes of one push-grasp transition (224×224 heightmaps) on the wire.
    let (raw, lz4, first) = push_grasp_transition_bytes(&common.load_config()?);
    r.emit("pg_transition_bytes", raw as f64, "bytes");
    r.emit("pg_transition_lz4_bytes", lz4 as f64, "bytes");
    r.note(&format!(
        "push-grasp: the first step of an episode also carries s_0: {first} bytes with lz4"
    ));

    // 3. The replay service in its own process, fed over the bus.
    let tmp = tempfile::tempdir()?;
    let port = free_port()?;
    let run_id = format!("bench-{}", std::process::id());
    let log = tmp.path().join("replay.log");
    let _child = spawn_replay(
        tmp.path(),
        &run_id,
        port,
        &[
            "replay.push-grasp.capacity=300000",
            "replay.push-grasp.min_size_to_sample=1",
            "replay.push-grasp.error_buffer=1e15",
        ],
    )?;
    let mut cfg = Config::loopback_peer(&run_id, port);
    cfg.adder.outbox_capacity = 1 << 16;
    cfg.adder.resend_after_ms = 30_000;
    let metrics = Metrics::new();
    let bus = Bus::open(&cfg, "actor", "bench", &metrics)?;
    wait_alive(&bus, "replay", Duration::from_secs(30))
        .with_context(|| format!("replay log: {}", log.display()))?;
    let mut adder = Adder::new(&bus, Task::PushGrasp, &cfg.adder)?;
    std::thread::sleep(Duration::from_millis(300));

    let small = random_obs(&mut rng, 13, 14);
    let small_bytes = message_bytes(&small, false);
    r.note(&format!(
        "1 KB case: {small_bytes} bytes per transition message"
    ));
    feed(&mut adder, &small, 2_000, 50)?; // warm-up
    let n = scaled(200_000.0, scale);
    let dt = feed(&mut adder, &small, n, 50)?;
    r.emit("replay_insert_1kb_per_s", n as f64 / dt, "items/s");

    // Sampling: batches of 256, one request at a time, then with requests in flight.
    let mut client = ReplayClient::new(&bus, Task::PushGrasp);
    let rounds = scaled(400.0, scale);
    client.try_sample(256, Duration::from_secs(10))?;
    let t0 = Instant::now();
    let mut items = 0usize;
    for _ in 0..rounds {
        let reply = client.sample(256, Duration::from_secs(10))?;
        items += reply.items.len();
    }
    let dt = t0.elapsed().as_secs_f64();
    r.emit(
        "replay_sample_items_per_s_serial",
        items as f64 / dt,
        "items/s",
    );
    let mut sampler = client.pipelined(256, SAMPLES_IN_FLIGHT, Duration::from_secs(10));
    sampler.next_reply()?;
    let t0 = Instant::now();
    let mut items = 0usize;
    for _ in 0..rounds {
        items += sampler.next_reply()?.items.len();
    }
    let dt = t0.elapsed().as_secs_f64();
    drop(sampler);
    r.emit("replay_sample_items_per_s", items as f64 / dt, "items/s");
    r.note(&format!(
        "sampling: batches of 256 items of {small_bytes} bytes; replay_sample_items_per_s keeps \
         {SAMPLES_IN_FLIGHT} requests in flight, _serial waits for each reply"
    ));

    // Priority updates: batches of 256 random held keys, published from this process;
    // timed until the replay's counters show every one handled.
    let held = client.stats(Duration::from_secs(10))?.inserts;
    let before = handled_priority_updates(&client)?;
    let batches = scaled(8_000.0, scale);
    let sent = (batches * 256) as u64;
    let t0 = Instant::now();
    for _ in 0..batches {
        let updates = (0..256)
            .map(|_| KeyPriority {
                key: rng.random_range(0..held),
                priority: rng.random::<f32>() * 4.0,
            })
            .collect();
        client.update_priorities(updates)?;
    }
    let deadline = Instant::now() + Duration::from_secs(120);
    while handled_priority_updates(&client)? - before < sent {
        if Instant::now() > deadline {
            bail!("the replay did not handle {sent} priority updates within 120 s");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let dt = t0.elapsed().as_secs_f64();
    r.emit(
        "replay_priority_updates_per_s",
        sent as f64 / dt,
        "updates/s",
    );

    let big = random_obs(&mut rng, 140, 143);
    let big_bytes = message_bytes(&big, false);
    r.note(&format!(
        "100 KB case: {big_bytes} bytes per transition message"
    ));
    drop(adder);
    cfg.adder.outbox_capacity = 2048;
    let mut adder = Adder::new(&bus, Task::PushGrasp, &cfg.adder)?;
    std::thread::sleep(Duration::from_millis(300));
    feed(&mut adder, &big, 200, 50)?;
    let n = scaled(20_000.0, scale);
    let dt = feed(&mut adder, &big, n, 50)?;
    r.emit(
        "replay_insert_100kb_mb_per_s",
        (n * big_bytes) as f64 / dt / 1e6,
        "MB/s",
    );
    Ok(())
}

/// Message sizes of one push-grasp transition with the simulator's own 224×224
/// heightmaps of a 10-block random scene: (raw, lz4, lz4 with s_0).
fn push_grasp_transition_bytes(cfg: &Config) -> (usize, usize, usize) {
    let hm = rendered_heightmap(cfg);
    let obs = |compress| Observation::PushGrasp(hm.to_obs(compress));
    (
        message_bytes(&obs(false), false),
        message_bytes(&obs(true), false),
        message_bytes(&obs(true), true),
    )
}

const END: &[u8] = b"END";

fn bench_bus(common: &CommonArgs, scale: f64, r: &Reporter) -> anyhow::Result<()> {
    let _ = common;
    let tmp = tempfile::tempdir()?;
    let port = free_port()?;
    let run_id = format!("bench-{}", std::process::id());
    let cfg = Config::loopback_peer(&run_id, port);
    let key = format!("armada/{run_id}/bench/stream");
    let child_args: Vec<String> = [
        "bench-sink",
        "--key",
        &key,
        "--run-id",
        &run_id,
        "--run-dir",
        &tmp.path().display().to_string(),
        "--listen",
        &format!("tcp/127.0.0.1:{port}"),
        "--metrics-addr",
        "",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let log = tmp.path().join("sink.log");
    let _child = spawn_self(&child_args, &log)?;
    let metrics = Metrics::new();
    let bus = Bus::open(&cfg, "bench", "source", &metrics)?;
    wait_alive(&bus, "bench-sink", Duration::from_secs(30))
        .with_context(|| format!("sink log: {}", log.display()))?;
    let (tx, rx) = mpsc::channel::<(u64, u64)>();
    let _done = bus.subscribe_raw(&format!("{key}/done"), move |b| {
        if let Ok(s) = std::str::from_utf8(b) {
            let mut it = s.split(',').filter_map(|x| x.parse::<u64>().ok());
            if let (Some(n), Some(bytes)) = (it.next(), it.next()) {
                let _ = tx.send((n, bytes));
            }
        }
    })?;
    std::thread::sleep(Duration::from_millis(500));

    let publisher = bus.publisher(&key)?;
    let run = |size: usize, n: usize| -> anyhow::Result<f64> {
        let payload: Vec<u8> = (0..size).map(|i| (i % 251) as u8).collect();
        let t0 = Instant::now();
        for _ in 0..n {
            publisher.put_raw(payload.clone())?;
        }
        publisher.put_raw(END.to_vec())?;
        let (got, bytes) = rx
            .recv_timeout(Duration::from_secs(120))
            .context("the sink did not report")?;
        let dt = t0.elapsed().as_secs_f64();
        if got != n as u64 || bytes != (n * size) as u64 {
            bail!("sent {n} messages of {size} B, the sink counted {got} ({bytes} B)");
        }
        Ok(dt)
    };
    run(64, 10_000)?; // warm-up
    let n = scaled(1_000_000.0, scale);
    let dt = run(64, n)?;
    r.emit("bus_64b_msgs_per_s", n as f64 / dt, "msgs/s");
    let n = scaled(300_000.0, scale);
    let dt = run(1_000, n)?;
    r.emit("bus_1kb_msgs_per_s", n as f64 / dt, "msgs/s");
    run(100_000, 200)?;
    let n = scaled(20_000.0, scale);
    let dt = run(100_000, n)?;
    r.emit(
        "bus_100kb_mb_per_s",
        (n * 100_000) as f64 / dt / 1e6,
        "MB/s",
    );
    Ok(())
}

/// The receiving end of `bench bus`: counts messages on `key` until an END marker, then
/// publishes `count,bytes` on `<key>/done` and starts over.
pub fn sink(common: &CommonArgs, args: &SinkArgs) -> anyhow::Result<()> {
    let cfg = common.load_config()?;
    let metrics = Metrics::new();
    let bus = process::open_bus(&cfg, "bench-sink", "sink", &metrics)?;
    let count = Arc::new(AtomicU64::new(0));
    let bytes = Arc::new(AtomicU64::new(0));
    let done_key = format!("{}/done", args.key);
    let (c, b, bus2) = (count.clone(), bytes.clone(), bus.clone());
    let _sub = bus.subscribe_raw(&args.key, move |p| {
        if p == END {
            let n = c.swap(0, Ordering::SeqCst);
            let nb = b.swap(0, Ordering::SeqCst);
            let _ = bus2.put_raw(&done_key, format!("{n},{nb}").into_bytes());
        } else {
            c.fetch_add(1, Ordering::Relaxed);
            b.fetch_add(p.len() as u64, Ordering::Relaxed);
        }
    })?;
    process::wait_for_shutdown()
}
