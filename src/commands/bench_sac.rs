//! `armada bench sac`: SAC update and inference times of the pick-place networks on
//! random batches (batch 256 and 64 with the configured extractor, 256 with
//! NatureCNN), and one action for one observation.

use crate::cli::CommonArgs;
use armada_learner::sac::{Sac, SacBatch};
use armada_nets::default_device;
use armada_nets::sac::{ExtractorKind, SacSpec, prepare_images};
use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

fn batch(spec: &SacSpec, n: usize, d: &Device, rng: &mut ChaCha8Rng) -> anyhow::Result<SacBatch> {
    let size = spec.image_size;
    let img: Vec<u8> = (0..n * size * size * 3).map(|_| rng.random()).collect();
    let mut f = |k: usize| -> Vec<f32> { (0..k).map(|_| rng.random_range(-1.0..1.0)).collect() };
    Ok(SacBatch {
        images: prepare_images(spec, &img, n, d)?,
        states: Tensor::from_vec(f(n * 26), (n, 26), d)?,
        actions: Tensor::from_vec(f(n * 7), (n, 7), d)?,
        rewards: Tensor::from_vec(f(n), n, d)?,
        next_images: prepare_images(spec, &img, n, d)?,
        next_states: Tensor::from_vec(f(n * 26), (n, 26), d)?,
        dones: Tensor::zeros(n, candle_core::DType::F32, d)?,
        demos: Tensor::zeros(n, candle_core::DType::F32, d)?,
    })
}

/// Mean milliseconds of an update at `batch_size`, after one warm-up update.
fn update_ms(
    spec: &SacSpec,
    cfg: &armada_core::config::SacConfig,
    batch_size: usize,
    reps: usize,
) -> anyhow::Result<f64> {
    let d = default_device();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut sac = Sac::new(spec, cfg, 7, &d)?;
    let b = batch(spec, batch_size, &d, &mut rng)?;
    sac.update(&b)?;
    let t0 = Instant::now();
    for _ in 0..reps {
        sac.update(&b)?;
    }
    Ok(t0.elapsed().as_secs_f64() * 1e3 / reps as f64)
}

pub fn bench(
    common: &CommonArgs,
    scale: f64,
    emit: &dyn Fn(&str, f64, &str),
) -> anyhow::Result<()> {
    let cfg = common.load_config()?;
    let spec =
        armada_nets::SacSpec::from_config(&cfg.net.pick_place, cfg.sim.pick_place.image_size);
    let sac = &cfg.learner.pick_place;
    let reps = ((5.0 * scale).round() as usize).max(1);
    emit(
        "sac_update_b256_ms",
        update_ms(&spec, sac, 256, reps)?,
        "ms",
    );
    emit("sac_update_b64_ms", update_ms(&spec, sac, 64, reps)?, "ms");
    let nature = SacSpec {
        extractor: ExtractorKind::NatureCnn,
        image_features: SacSpec::nature_cnn().image_features,
        ..spec.clone()
    };
    emit(
        "sac_naturecnn_update_b256_ms",
        update_ms(&nature, sac, 256, reps.div_ceil(2))?,
        "ms",
    );
    let d = default_device();
    let mut agent = Sac::new(&spec, sac, 7, &d)?;
    let img = vec![128u8; spec.image_size * spec.image_size * 3];
    let state = [0.1f32; 26];
    agent.act(&img, &state, false)?;
    let n = ((200.0 * scale).round() as usize).max(5);
    let t0 = Instant::now();
    for _ in 0..n {
        std::hint::black_box(agent.act(&img, &state, false)?);
    }
    emit(
        "sac_inference_ms",
        t0.elapsed().as_secs_f64() * 1e3 / n as f64,
        "ms",
    );
    Ok(())
}
