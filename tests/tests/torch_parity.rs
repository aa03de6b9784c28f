//! Armada's checkpoints in PyTorch (`armada.torch`, actor/python/python/armada/torch.py):
//! the compact push-grasp networks and the pick-place SAC actor built in PyTorch from
//! an Armada checkpoint give Armada's outputs on the same inputs.
//!
//! This test writes two real checkpoints (every tensor drawn at random, so that each
//! parameter's mapping matters, BatchNorm's included), the inputs and Armada's outputs,
//! then runs `actor/python/torch_tests` with pytest in the Python environment of
//! tests/tests/python_package.rs (`.ci/run` installs torch there). Without torch the
//! test fails: it never skips.

use armada_core::config::{Config, NetPreset, PushGraspNetConfig, Toggle};
use armada_nets::checkpoint::{Checkpoint, CheckpointMeta, SacLayout, to_bytes};
use armada_nets::sac::{SacPolicy, SacSpec, prepare_images};
use armada_nets::{PushGraspNet, push_grasp::PushGraspNetSpec};
use candle_core::{DType, Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::path::Path;

fn normal(rng: &mut ChaCha8Rng) -> f32 {
    // Box–Muller.
    let (u, v): (f32, f32) = (rng.random_range(1e-7..1.0), rng.random());
    (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
}

/// Redraws every variable: weights keep their scale with 30% noise, BatchNorm's γ, β and
/// running statistics move away from their initial 1 / 0.
fn scramble(vars: &[(String, Var)], seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for (name, var) in vars {
        let old = var
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let rms = (old.iter().map(|v| v * v).sum::<f32>() / old.len() as f32).sqrt();
        let new: Vec<f32> = old
            .iter()
            .map(|&v| {
                let n = normal(&mut rng);
                if name.ends_with("running_var") {
                    0.5 + n.abs()
                } else if name.ends_with("running_mean") {
                    0.2 * n
                } else if rms == 0.0 || name.contains("norm") {
                    v + 0.3 * n
                } else {
                    v + 0.3 * rms * n
                }
            })
            .collect();
        let t = Tensor::from_vec(new, var.as_tensor().shape(), &Device::Cpu).unwrap();
        var.set(&t).unwrap();
    }
}

fn snapshot(vars: &[(String, Var)], prefix: &str) -> BTreeMap<String, Tensor> {
    vars.iter()
        .map(|(k, v)| (format!("{prefix}{k}"), v.as_tensor().copy().unwrap()))
        .collect()
}

fn save(root: &Path, task: &str, network: &str, model: BTreeMap<String, Tensor>) {
    Checkpoint {
        meta: CheckpointMeta {
            task: task.into(),
            network: network.into(),
            updates: 1,
            version: 1,
            counters: BTreeMap::new(),
        },
        model,
        optimizer: BTreeMap::new(),
    }
    .save(root, 1)
    .unwrap();
}

/// A cluttered scene: blocks of random colour and height, some unseen (NaN) cells.
fn scene(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> (Vec<u8>, Vec<f32>) {
    let mut colour: Vec<u8> = (0..rows * cols * 3)
        .map(|_| rng.random_range(0..40))
        .collect();
    let mut depth = vec![0.0f32; rows * cols];
    for _ in 0..8 {
        let (r0, c0) = (
            rng.random_range(0..rows - 30),
            rng.random_range(0..cols - 30),
        );
        let (h, w) = (rng.random_range(10..30), rng.random_range(10..30));
        let z = rng.random_range(0.02..0.08f32);
        let rgb = [rng.random(), rng.random(), rng.random::<u8>()];
        for r in r0..r0 + h {
            for c in c0..c0 + w {
                depth[r * cols + c] = z;
                colour[(r * cols + c) * 3..(r * cols + c) * 3 + 3].copy_from_slice(&rgb);
            }
        }
    }
    for _ in 0..50 {
        depth[rng.random_range(0..rows * cols)] = f32::NAN;
    }
    (colour, depth)
}

/// One push-grasp checkpoint (`name`) and its inputs and outputs (`name-io.safetensors`).
fn push_grasp_fixture(dir: &Path, name: &str, fine_push_head: Toggle) {
    let cfg = Config::default();
    let sim = &cfg.sim.push_grasp;
    let (rows, cols) = sim.heightmap_shape();
    let rotations = sim.num_rotations as usize;
    let ncfg = PushGraspNetConfig {
        preset: NetPreset::Compact,
        fine_push_head,
        ..cfg.net.push_grasp.clone()
    };
    let spec = PushGraspNetSpec::from_config(&ncfg, rotations);
    let net = PushGraspNet::new(&spec, rows, cols, 5, &Device::Cpu).unwrap();
    scramble(&net.variables(), 6);
    save(
        &dir.join(name),
        "push-grasp",
        &spec.name,
        snapshot(&net.variables(), ""),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (c, d) = scene(rows, cols, &mut rng);
    let input = net.prepare(&c, &d);
    let mut io = BTreeMap::new();
    for k in [0, 3] {
        let (colour, depth) = net.canvas(&input, k).unwrap();
        let (push, grasp) = net.canvas_q(&colour, &depth).unwrap();
        io.insert(format!("colour.{k}"), colour);
        io.insert(format!("depth.{k}"), depth);
        io.insert(format!("push.{k}"), push);
        io.insert(format!("grasp.{k}"), grasp);
    }
    std::fs::write(
        dir.join(format!("{name}-io.safetensors")),
        to_bytes(&io).unwrap(),
    )
    .unwrap();
}

fn sac_fixture(dir: &Path) {
    let spec = SacSpec::compact();
    let policy = SacPolicy::new(&spec, 8, &Device::Cpu).unwrap();
    let vars = armada_nets::sac::named_vars(&policy.vars);
    scramble(&vars, 9);
    save(
        &dir.join("pick-place"),
        "pick-place",
        "compact",
        snapshot(&vars, SacLayout::ACTOR),
    );
    let n = 4;
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let s = spec.image_size;
    let image: Vec<u8> = (0..n * s * s * 3).map(|_| rng.random()).collect();
    let state: Vec<f32> = (0..n * spec.state_dim).map(|_| normal(&mut rng)).collect();
    let images = prepare_images(&spec, &image, n, &Device::Cpu).unwrap();
    let states = Tensor::from_vec(state, (n, spec.state_dim), &Device::Cpu).unwrap();
    let action = policy.actor.mean_action(&images, &states).unwrap();
    let (mu, log_std) = policy.actor.gaussian(&images, &states).unwrap();
    let mut io = BTreeMap::new();
    io.insert(
        "image".to_string(),
        Tensor::from_vec(image, (n, s, s, 3), &Device::Cpu).unwrap(),
    );
    io.insert("state".to_string(), states);
    io.insert("action".to_string(), action);
    io.insert("mu".to_string(), mu);
    io.insert("log_std".to_string(), log_std);
    assert!(
        io.values()
            .all(|t| matches!(t.dtype(), DType::F32 | DType::U8))
    );
    std::fs::write(
        dir.join("pick-place-io.safetensors"),
        to_bytes(&io).unwrap(),
    )
    .unwrap();
}

#[test]
fn checkpoints_give_the_same_outputs_in_pytorch() {
    let dir = tempfile::tempdir().unwrap();
    push_grasp_fixture(dir.path(), "push-grasp", Toggle::Preset);
    // A coarse push head beside the fine grasp head (`fine_push_head = "no"`).
    push_grasp_fixture(dir.path(), "push-grasp-coarse-push", Toggle::No);
    sac_fixture(dir.path());
    armada_tests::pytest(
        "armada, torch, safetensors, pytest",
        "target/ci-venv/bin/pip install torch safetensors pytest ./actor/python",
        "actor/python/torch_tests",
        &[("ARMADA_PARITY_DIR", dir.path())],
    );
}
