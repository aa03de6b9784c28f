//! `armada bench fuzz`: generated inputs for every reader of outside bytes — each wire
//! message decoder, the chunk reassembler, log records, replay log segments, snapshots,
//! checkpoints (safetensors against a network layout) and scenario files — counting
//! inputs and panics (there must be none) and the peak RSS.
//!
//! Inputs are valid encodings mutated 1–8 times (a byte flipped, set to 0 or 0xff,
//! bytes cut, appended or inserted, a huge varint length planted) or plain random
//! bytes, from a seeded generator: the same `--seed` gives the same inputs.

use crate::cli::CommonArgs;
use armada_actor::tasks::push_grasp::Scenario;
use armada_bus::Reassembler;
use armada_core::Task;
use armada_core::wire::{self, *};
use armada_nets::checkpoint::{self, Layout};
use armada_replay::log::SegmentLog;
use armada_replay::record::LogRecord;
use armada_replay::snapshot::Snapshot;
use candle_core::{Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Generated inputs per target at `--scale 1` (13 fast targets: 13 M inputs).
const ROUNDS: f64 = 1_000_000.0;
/// Inputs for the heavier targets (files, safetensors, TOML) at `--scale 1`.
const SLOW_ROUNDS: f64 = 50_000.0;

fn seeds() -> Vec<Vec<u8>> {
    let hm = HeightmapObs::pack(8, 8, &[9; 8 * 8 * 3], &[0.01; 64], true);
    let obs = Observation::PushGrasp(hm);
    let t = super::bench_data::grasp_transition(&obs, true);
    let item = SampledItem {
        key: 7,
        probability: 0.5,
        weight: 1.0,
        behaviour_version: 2,
        transition: StoredTransition {
            obs: Arc::new(obs.clone()),
            action: t.action.clone(),
            reward: 1.0,
            next_obs: Arc::new(obs.clone()),
            done: false,
            truncated: false,
            change: true,
            success: true,
        },
    };
    vec![
        wire::encode("actor-0.1", 1, 0, &t),
        wire::encode(
            "replay.1",
            0,
            0,
            &Ack {
                task: Task::PushGrasp,
                highest_seq: 9,
            },
        ),
        wire::encode(
            "learner.1",
            0,
            0,
            &SampleRequest {
                task: Task::PushGrasp,
                batch_size: 2,
            },
        ),
        wire::encode(
            "replay.1",
            0,
            0,
            &SampleReply {
                status: SampleStatus::Ok,
                table_size: 3,
                beta: 0.4,
                items: vec![item],
            },
        ),
        wire::encode(
            "learner.1",
            0,
            0,
            &PriorityUpdate {
                task: Task::PushGrasp,
                updates: vec![KeyPriority {
                    key: 1,
                    priority: 0.5,
                }],
            },
        ),
        wire::encode(
            "learner.1",
            3,
            3,
            &WeightsAnnounce {
                task: Task::PushGrasp,
                version: 3,
                updates: 10,
                network: "tiny".into(),
                weights: vec![1, 2, 3].into(),
            },
        ),
        wire::encode(
            "actor-0.1",
            0,
            0,
            &Chunk {
                message_id: 1,
                index: 0,
                count: 2,
                total_len: 2048,
                data: vec![5; 1024].into(),
            },
        ),
        wire::encode(
            "x.1",
            0,
            0,
            &StatsRequest {
                task: Task::PickPlace,
            },
        ),
        wire::encode(
            "x.1",
            0,
            0,
            &WeightsRequest {
                task: Task::PickPlace,
            },
        ),
        LogRecord::Insert {
            key: 3,
            message: wire::encode("actor-0.1", 1, 0, &t).into(),
        }
        .encode(),
        LogRecord::Anchor {
            sender: "actor-0.1".into(),
            episode: 2,
            next_step: 4,
            obs,
        }
        .encode(),
    ]
}

/// One mutation of `seed` (or random bytes).
fn mutate(rng: &mut ChaCha8Rng, seed: &[u8]) -> Vec<u8> {
    if rng.random_bool(0.1) {
        let n = rng.random_range(0..256);
        return (0..n).map(|_| rng.random()).collect();
    }
    let mut b = seed.to_vec();
    for _ in 0..rng.random_range(1..=8) {
        let at = if b.is_empty() {
            0
        } else {
            rng.random_range(0..b.len())
        };
        match rng.random_range(0..7) {
            0 if !b.is_empty() => b[at] ^= 1 << rng.random_range(0..8),
            1 if !b.is_empty() => b[at] = 0xff,
            2 if !b.is_empty() => b[at] = 0,
            3 => b.truncate(at),
            4 => b.extend((0..rng.random_range(1..32)).map(|_| rng.random::<u8>())),
            5 => {
                // A huge varint length: 0xfd then a u64.
                let huge: u64 = rng.random_range(1u64 << 20..1u64 << 40);
                let mut v = vec![0xfd];
                v.extend_from_slice(&huge.to_le_bytes());
                b.splice(at..at, v);
            }
            _ => b.insert(at, rng.random()),
        }
    }
    b
}

struct Tally {
    inputs: u64,
    panics: u64,
    first_panic: Option<String>,
}

impl Tally {
    fn feed(&mut self, name: &str, f: impl FnOnce()) {
        self.inputs += 1;
        if catch_unwind(AssertUnwindSafe(f)).is_err() {
            self.panics += 1;
            if self.first_panic.is_none() {
                self.first_panic = Some(name.to_string());
            }
        }
    }
}

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

pub fn bench(
    common: &CommonArgs,
    scale: f64,
    emit: &dyn Fn(&str, f64, &str),
) -> anyhow::Result<()> {
    let cfg = common.load_config()?;
    let rounds = ((ROUNDS * scale).round() as u64).max(1);
    let slow = ((SLOW_ROUNDS * scale).round() as u64).max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed ^ 0xf022);
    let pool = seeds();
    let max = cfg.bus.max_message_bytes;
    // A panic inside a target is counted, not printed for every input.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let mut tally = Tally {
        inputs: 0,
        panics: 0,
        first_panic: None,
    };
    let mut reassembler = Reassembler::new(armada_bus::Limits {
        timeout: Duration::from_secs(1),
        ..armada_bus::Limits::of(&cfg.bus)
    });
    let start = Instant::now();
    let mut last_progress = Instant::now();
    for i in 0..rounds {
        let b = mutate(&mut rng, &pool[i as usize % pool.len()]);
        tally.feed("Transition", || drop(wire::decode::<Transition>(&b, max)));
        tally.feed("Ack", || drop(wire::decode::<Ack>(&b, max)));
        tally.feed("SampleRequest", || {
            drop(wire::decode::<SampleRequest>(&b, max))
        });
        tally.feed("SampleReply", || drop(wire::decode::<SampleReply>(&b, max)));
        tally.feed("PriorityUpdate", || {
            drop(wire::decode::<PriorityUpdate>(&b, max))
        });
        tally.feed("WeightsAnnounce", || {
            drop(wire::decode::<WeightsAnnounce>(&b, max))
        });
        tally.feed("Chunk", || drop(wire::decode::<Chunk>(&b, max)));
        tally.feed("StatsRequest", || {
            drop(wire::decode::<StatsRequest>(&b, max))
        });
        tally.feed("StatsReply", || drop(wire::decode::<StatsReply>(&b, max)));
        tally.feed("WeightsRequest", || {
            drop(wire::decode::<WeightsRequest>(&b, max))
        });
        tally.feed("reassembler", || drop(reassembler.add(&b)));
        tally.feed("log record", || drop(LogRecord::decode(&b)));
        tally.feed("snapshot", || {
            let mut file = b"ARSN".to_vec();
            // The snapshot's checksum, so that mutated bodies reach the decoder.
            file.extend_from_slice(&armada_replay::snapshot::checksum(&b).to_le_bytes());
            file.extend_from_slice(&b);
            drop(Snapshot::from_bytes(&file));
            drop(Snapshot::from_bytes(&b));
        });
        if last_progress.elapsed() > Duration::from_secs(10) {
            eprintln!(
                "fuzz: {} of {rounds} rounds, {} inputs, {} panics",
                i + 1,
                tally.inputs,
                tally.panics
            );
            last_progress = Instant::now();
        }
    }
    slow_targets(&mut tally, &mut rng, slow, &cfg)?;
    std::panic::set_hook(hook);
    let secs = start.elapsed().as_secs_f64();
    if let Some(p) = &tally.first_panic {
        eprintln!("fuzz: the first panic was in {p}");
    }
    emit("fuzz_inputs", tally.inputs as f64, "inputs");
    emit("fuzz_panics", tally.panics as f64, "panics");
    emit("fuzz_inputs_per_s", tally.inputs as f64 / secs, "inputs/s");
    emit("fuzz_peak_rss_mb", peak_rss_mb(), "MB");
    if tally.panics > 0 {
        anyhow::bail!("{} inputs made a reader panic", tally.panics);
    }
    Ok(())
}

/// Log segment files, checkpoints and scenario files.
fn slow_targets(
    tally: &mut Tally,
    rng: &mut ChaCha8Rng,
    rounds: u64,
    cfg: &armada_core::Config,
) -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let seg = dir.path().join("seg-0000000000.log");
    // A valid segment of three records: [len u32][crc32 u32][payload].
    let mut segment = vec![];
    for r in seeds().iter().skip(9) {
        segment.extend_from_slice(&(r.len() as u32).to_le_bytes());
        segment.extend_from_slice(&armada_replay::snapshot::checksum(r).to_le_bytes());
        segment.extend_from_slice(r);
    }
    // A network layout and its safetensors.
    let dev = Device::Cpu;
    let vars: Vec<(String, Var)> = [("a.weight", vec![4, 3]), ("a.bias", vec![4])]
        .into_iter()
        .map(|(n, s)| Ok((n.to_string(), Var::zeros(s, candle_core::DType::F32, &dev)?)))
        .collect::<candle_core::Result<_>>()?;
    let layout = Layout::of(&vars);
    let tensors: BTreeMap<String, Tensor> = vars
        .iter()
        .map(|(n, v)| (n.clone(), v.as_tensor().clone()))
        .collect();
    let st = checkpoint::to_bytes(&tensors)?;
    let toml_seed = std::fs::read_to_string("scenarios/push-grasp/grid-2x2-cubes.toml")
        .unwrap_or_else(|_| {
            "name = \"s\"\n[[object]]\nshape = \"cube\"\nposition = [-0.5, 0.0]\nyaw_deg = 10\n"
                .into()
        });
    let preset_seed =
        "cube.obj 1 0 0 -0.5 0.0 0.02 0 0 0.3\ncylinder.obj 0 1 0 -0.45 0.05 0.02 0 0 0\n";
    let sim = &cfg.sim.push_grasp;
    for _ in 0..rounds {
        let b = mutate(rng, &segment);
        tally.feed("log segment", || {
            if std::fs::write(&seg, &b).is_ok()
                && let Ok((_, recovery)) = SegmentLog::open(dir.path(), 1 << 20)
            {
                drop(recovery.read_each(|_, r| drop(LogRecord::decode(r))));
            }
            for e in std::fs::read_dir(dir.path())
                .into_iter()
                .flatten()
                .flatten()
            {
                let _ = std::fs::remove_file(e.path());
            }
        });
        let b = mutate(rng, &st);
        tally.feed("checkpoint", || {
            drop(layout.check_bytes(&b, "fuzz"));
        });
        let t = mutate(rng, toml_seed.as_bytes());
        tally.feed("scenario toml", || {
            let text = String::from_utf8_lossy(&t);
            drop(Scenario::from_toml(
                &text,
                std::path::Path::new("fuzz.toml"),
                sim,
            ));
        });
        let t = mutate(rng, preset_seed.as_bytes());
        tally.feed("scenario preset", || {
            let text = String::from_utf8_lossy(&t);
            drop(Scenario::from_preset(
                &text,
                std::path::Path::new("fuzz.txt"),
                sim,
            ));
        });
    }
    Ok(())
}
