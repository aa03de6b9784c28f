//! `armada bench net`: network timings, in the units `deploy/peers/bench_vpg.py`
//! measures in PyTorch (`--parts bare,trunk_train`), so the two compare in one run.
//!
//! - `<net>_decision_ms`: Q maps of both primitives at every rotation for one heightmap
//!   (what an actor computes per action);
//! - `compact_train_step_ms`: one DQN update on one grasp transition (target recomputed
//!   over all rotations of s′, forward + backward at k and k + n/2, SGD step);
//! - `densenet121_forward_224_b1_ms`: DenseNet-121 features, eval, 1×3×224×224;
//! - `densenet121_train_step_224_b1_ms`: features + VPG head (1024 channels), train
//!   mode, Huber on one output pixel, backward, SGD with momentum.

use crate::cli::{BenchArgs, CommonArgs};
use armada_core::config::{NetPreset, PushGraspNetConfig};
use armada_core::wire::{
    Action, HeightmapObs, Observation, Primitive, SampledItem, StoredTransition,
};
use armada_learner::dqn::{Dqn, huber};
use armada_nets::densenet::{DenseNet, DenseNetSpec};
use armada_nets::layers::NormStats;
use armada_nets::push_grasp::Head;
use armada_nets::sgd::{Sgd, SgdParams};
use armada_nets::{PushGraspNet, default_device};
use candle_core::{DType, Tensor};
use candle_nn::{VarBuilder, VarMap};
use std::sync::Arc;
use std::time::Instant;

/// Median of `reps` timed runs after one warm-up, in milliseconds.
fn median_ms(reps: usize, mut f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<f64> {
    f()?;
    let mut t = vec![];
    for _ in 0..reps.max(1) {
        let s = Instant::now();
        f()?;
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(f64::total_cmp);
    Ok(t[t.len() / 2])
}

fn scene(rows: usize, cols: usize) -> (Vec<u8>, Vec<f32>) {
    let mut colour = vec![0u8; rows * cols * 3];
    let mut depth = vec![0.0f32; rows * cols];
    for b in 0..6 {
        let (r0, c0) = (30 + 25 * b, 40 + 20 * b);
        for r in r0..(r0 + 20).min(rows) {
            for c in c0..(c0 + 20).min(cols) {
                depth[r * cols + c] = 0.025 + 0.01 * b as f32;
                colour[(r * cols + c) * 3 + b % 3] = 200;
            }
        }
    }
    (colour, depth)
}

pub fn bench(
    common: &CommonArgs,
    args: &BenchArgs,
    emit: &dyn Fn(&str, f64, &str),
) -> anyhow::Result<()> {
    let cfg = common.load_config()?;
    let sim = &cfg.sim.push_grasp;
    let (rows, cols) = sim.heightmap_shape();
    let rotations = sim.num_rotations as usize;
    let dev = default_device();
    let reps = ((5.0 * crate::smoke::bench_scale(args.scale)).round() as usize).max(1);
    let (colour, depth) = scene(rows, cols);
    let presets: Vec<NetPreset> = match args.net.as_deref() {
        None => vec![NetPreset::Compact, NetPreset::Reference],
        Some("compact") => vec![NetPreset::Compact],
        Some("reference") => vec![NetPreset::Reference],
        // Only the DenseNet-121 units of `deploy/peers/bench_vpg.py` (the reference
        // decision alone takes minutes on 2 cores).
        Some("densenet121") => vec![],
        Some(other) => {
            anyhow::bail!("--net {other}: expected compact, reference or densenet121")
        }
    };
    for preset in &presets {
        let ncfg = PushGraspNetConfig {
            preset: *preset,
            ..cfg.net.push_grasp.clone()
        };
        let spec = armada_nets::push_grasp::PushGraspNetSpec::from_config(&ncfg, rotations);
        let net = PushGraspNet::new(&spec, rows, cols, cfg.run.seed, &dev)?;
        let input = net.prepare(&colour, &depth);
        // The reference decision is 64 DenseNet-121 passes at 640 px: time it once.
        let r = if *preset == NetPreset::Reference {
            1
        } else {
            reps
        };
        let ms = median_ms(r, || {
            net.q_maps(&input)?;
            Ok(())
        })?;
        emit(&format!("{}_decision_ms", spec.name), ms, "ms");
        if *preset == NetPreset::Compact {
            let mut dqn = Dqn::new(
                &ncfg,
                &cfg.learner.push_grasp,
                cfg.sim.push_grasp.action_mask_params(),
                (rows, cols),
                rotations,
                cfg.run.seed,
                &dev,
            )?;
            let obs = Arc::new(Observation::PushGrasp(HeightmapObs::pack(
                rows as u16,
                cols as u16,
                &colour,
                &depth,
                true,
            )));
            let item = SampledItem {
                key: 1,
                probability: 1.0,
                weight: 1.0,
                behaviour_version: 0,
                transition: StoredTransition {
                    obs: obs.clone(),
                    action: Action::PushGrasp {
                        primitive: Primitive::Grasp,
                        rotation: 3,
                        row: 40,
                        col: 50,
                    },
                    reward: 1.0,
                    next_obs: obs,
                    done: false,
                    truncated: false,
                    change: true,
                    success: true,
                },
            };
            let ms = median_ms(reps, || {
                dqn.update(std::slice::from_ref(&item))?;
                Ok(())
            })?;
            emit("compact_train_step_ms", ms, "ms");
        }
    }
    if presets.contains(&NetPreset::Reference) || args.net.as_deref() == Some("densenet121") {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let spec = DenseNetSpec::densenet121();
        let mut trunk = DenseNet::new(&spec, vb.pp("features"))?;
        if args.unfused {
            trunk = trunk.unfused();
        }
        let head = Head::new(spec.out_channels(), 64, vb.pp("head"))?;
        let x = Tensor::randn(0f32, 1.0, (1, 3, 224, 224), &dev)?;
        let ms = median_ms(reps, || {
            trunk
                .forward(&x, NormStats::Running, false)?
                .flatten_all()?
                .sum_all()?
                .to_scalar::<f32>()?;
            Ok(())
        })?;
        emit("densenet121_forward_224_b1_ms", ms, "ms");
        let params = vm
            .data()
            .lock()
            .map_err(|_| anyhow::anyhow!("poisoned"))?
            .iter()
            .filter(|(k, _)| !k.contains("running_"))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        let mut opt = Sgd::new(
            params,
            SgdParams {
                lr: 1e-4,
                momentum: 0.9,
                weight_decay: 2e-5,
            },
        );
        let ms = median_ms(reps, || {
            let f = trunk.forward(&x, NormStats::PerImage, true)?;
            let out = head.forward(&f, NormStats::PerImage, true)?;
            let px = out.narrow(2, 3, 1)?.narrow(3, 3, 1)?.flatten_all()?;
            let loss = huber(&(px - 0.5)?, 1.0)?.sum_all()?;
            let mut grads = loss.backward()?;
            trunk.collect_grads(&mut grads)?;
            opt.step(&grads)?;
            Ok(())
        })?;
        emit("densenet121_train_step_224_b1_ms", ms, "ms");
    }
    Ok(())
}
