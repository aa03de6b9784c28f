//! `armada sim snapshot --task pick-place` (both stereo views with detections, matches
//! and triangulated points; the 64×64 policy image) and `armada bench sim --task
//! pick-place` (environment steps/s without images, with the policy image, and with
//! stereo perception every step).

use anyhow::{Context, bail};
use armada_actor::tasks::pick_place::calibration::project;
use armada_actor::tasks::pick_place::{ObjectEstimate, PickPlaceEnv};
use armada_core::config::{ObjectSource, PickPlaceSimConfig};
use nalgebra::Vector3;
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::time::Instant;

/// Upscaling of the 64×64 policy image for people.
const POLICY_ZOOM: u32 = 4;

fn check(cfg: &PickPlaceSimConfig) -> anyhow::Result<()> {
    if cfg.num_objects == 0 {
        bail!("sim.pick-place.num_objects must be at least 1");
    }
    Ok(())
}

/// Writes `stereo.png` (both views: detections as dots, matched pairs as numbered
/// rings, triangulated points reprojected as crosses, ground truth as small squares),
/// `policy_image.png` (64×64) and `policy_image_x4.png`, and prints the 3-D errors.
pub fn snapshot(cfg: &PickPlaceSimConfig, seed: u64, out: &Path) -> anyhow::Result<()> {
    check(cfg)?;
    let mut env = armada_actor::detector::pick_place_env(cfg, seed).map_err(anyhow::Error::msg)?;
    let obs = env.reset(seed);
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let frame = env.stereo.perceive(&env.scene, &mut rng);
    let truths: Vec<ObjectEstimate> = env
        .scene
        .objects
        .iter()
        .filter_map(|o| ObjectEstimate::ground_truth(&env.scene, o.id))
        .collect();

    let (w, h) = (frame.frames[0].width, frame.frames[0].height);
    let gap = 8u32;
    let header = 24u32;
    let (tw, th) = (2 * w + gap, h + header);
    let mut buf = vec![255u8; (tw * th * 3) as usize];
    for (view, f) in frame.frames.iter().enumerate() {
        let x0 = view as u32 * (w + gap);
        for y in 0..h {
            for x in 0..w {
                let s = ((y * w + x) * 3) as usize;
                let d = (((y + header) * tw + x0 + x) * 3) as usize;
                buf[d..d + 3].copy_from_slice(&f.colour[s..s + 3]);
            }
        }
    }
    {
        crate::plots::register_font();
        let root = BitMapBackend::with_buffer(&mut buf, (tw, th)).into_drawing_area();
        let err = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("{e}");
        let text = ("sans-serif", 14).into_font().color(&BLACK);
        root.draw(&Text::new(
            format!(
                "seed {seed}: {} objects, {} + {} detections, {} matches (dot: detection, ring: match, x: triangulated, square: truth)",
                truths.len(),
                frame.detections[0].len(),
                frame.detections[1].len(),
                frame.matches.len()
            ),
            (4, 4),
            text.clone(),
        ))
        .map_err(err)?;
        for view in 0..2 {
            let x0 = (view as u32 * (w + gap)) as i32;
            let at = |u: f64, v: f64| (x0 + u.round() as i32, header as i32 + v.round() as i32);
            for d in &frame.detections[view] {
                root.draw(&Circle::new(at(d.point.x, d.point.y), 2, BLACK.filled()))
                    .map_err(err)?;
            }
            let Some(cal) = &env.stereo.calibration[view] else {
                continue;
            };
            for (k, m) in frame.matches.iter().enumerate() {
                let d = if view == 0 {
                    &frame.detections[0][m.left]
                } else {
                    &frame.detections[1][m.right]
                };
                let p = at(d.point.x, d.point.y);
                root.draw(&Circle::new(p, 6, WHITE.stroke_width(2)))
                    .map_err(err)?;
                root.draw(&Text::new(format!("{k}"), (p.0 + 7, p.1 - 7), text.clone()))
                    .map_err(err)?;
                if let Some(q) = project(&cal.p, &m.top) {
                    let c = at(q.x, q.y);
                    root.draw(&PathElement::new(
                        vec![(c.0 - 4, c.1 - 4), (c.0 + 4, c.1 + 4)],
                        RED.stroke_width(2),
                    ))
                    .map_err(err)?;
                    root.draw(&PathElement::new(
                        vec![(c.0 - 4, c.1 + 4), (c.0 + 4, c.1 - 4)],
                        RED.stroke_width(2),
                    ))
                    .map_err(err)?;
                }
            }
            for t in &truths {
                let top = t.centre + Vector3::new(0.0, 0.0, t.half_height);
                if let Some(q) = project(&cal.p, &top) {
                    let c = at(q.x, q.y);
                    root.draw(&Rectangle::new(
                        [(c.0 - 2, c.1 - 2), (c.0 + 2, c.1 + 2)],
                        BLUE.filled(),
                    ))
                    .map_err(err)?;
                }
            }
        }
        root.present().map_err(err)?;
    }
    save_rgb(&out.join("stereo.png"), tw, th, &buf)?;
    let s = cfg.image_size;
    save_rgb(&out.join("policy_image.png"), s, s, &obs.image)?;
    let img: image::RgbImage =
        image::ImageBuffer::from_raw(s, s, obs.image.clone()).context("policy image size")?;
    let big = image::imageops::resize(
        &img,
        s * POLICY_ZOOM,
        s * POLICY_ZOOM,
        image::imageops::FilterType::Nearest,
    );
    big.save(out.join("policy_image_x4.png"))
        .with_context(|| format!("cannot write {}", out.display()))?;
    for t in &truths {
        let e = frame
            .estimates
            .iter()
            .map(|e| (e.centre - t.centre).norm())
            .fold(f64::INFINITY, f64::min);
        println!(
            "object at ({:.3}, {:.3}, {:.3}): 3-D error {:.2} mm",
            t.centre.x,
            t.centre.y,
            t.centre.z,
            e * 1e3
        );
    }
    for (k, c) in env.stereo.calibration.iter().enumerate() {
        match c {
            Some(c) => println!(
                "camera {k}: calibrated from {} markers, reprojection RMS {:.3} px",
                c.points, c.rms_px
            ),
            None => println!("camera {k}: calibration failed (too few markers visible)"),
        }
    }
    println!(
        "wrote stereo.png, policy_image.png, policy_image_x4.png to {}",
        out.display()
    );
    Ok(())
}

fn save_rgb(path: &Path, w: u32, h: u32, data: &[u8]) -> anyhow::Result<()> {
    let img: image::RgbImage =
        image::ImageBuffer::from_raw(w, h, data.to_vec()).context("image size mismatch")?;
    img.save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Control steps per second with uniform random actions (pure mode), resets included.
fn steps_per_s(cfg: &PickPlaceSimConfig, image: bool, steps: usize, seed: u64) -> f64 {
    steps_per_s_of(PickPlaceEnv::new(cfg, seed), image, steps, seed)
}

/// [`steps_per_s`] of a built environment.
fn steps_per_s_of(mut env: PickPlaceEnv, image: bool, steps: usize, seed: u64) -> f64 {
    env.render_image = image;
    env.reset(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t0 = Instant::now();
    let mut episode = 0;
    for _ in 0..steps {
        let a: [f32; 7] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        if env.step(&a).done {
            episode += 1;
            env.reset(seed + episode);
        }
    }
    steps as f64 / t0.elapsed().as_secs_f64()
}

/// `armada bench sim --task pick-place`.
pub fn bench(
    cfg: &PickPlaceSimConfig,
    seed: u64,
    scale: f64,
    emit: &dyn Fn(&str, f64, &str),
) -> anyhow::Result<()> {
    check(cfg)?;
    let n = ((400.0 * scale).round() as usize).max(10);
    let pure = PickPlaceSimConfig {
        mode: armada_core::config::PickPlaceMode::Pure,
        object_source: ObjectSource::GroundTruth,
        ..cfg.clone()
    };
    emit(
        "pp_steps_per_s",
        steps_per_s(&pure, false, n, seed),
        "steps/s",
    );
    emit(
        "pp_steps_image_per_s",
        steps_per_s(&pure, true, n, seed),
        "steps/s",
    );
    let stereo = PickPlaceSimConfig {
        object_source: ObjectSource::Stereo,
        perception_every: 1,
        ..pure.clone()
    };
    emit(
        "pp_steps_stereo_per_s",
        steps_per_s(&stereo, true, (n / 4).max(5), seed),
        "steps/s",
    );
    emit("pp_detect_ms", detect_ms(cfg, seed, (n / 4).max(5))?, "ms");
    // The learned detector at the configured perception cadence: trained weights, since
    // untrained ones find nothing and perception would then run every step.
    let detector = PickPlaceSimConfig {
        object_source: ObjectSource::Detector,
        appearance: armada_core::config::ObjectAppearance::Mixed,
        ..pure
    };
    match armada_actor::detector::pick_place_env(&detector, seed) {
        Ok(env) => emit(
            "pp_steps_detector_per_s",
            steps_per_s_of(env, true, (n / 4).max(5), seed),
            "steps/s",
        ),
        Err(e) => eprintln!("pp_steps_detector_per_s: not measured: {e}"),
    }
    Ok(())
}

/// The centre-point detector on one stereo frame pair (both views in one batch, score
/// map decoded), milliseconds, the median of `reps` passes (one pass of another
/// process on the same core would move a mean by a whole pass): fresh weights, since
/// the cost does not depend on them.
fn detect_ms(cfg: &PickPlaceSimConfig, seed: u64, reps: usize) -> anyhow::Result<f64> {
    use armada_nets::detector::{CentreNet, FrameRef, decode, input};
    let mut env = PickPlaceEnv::new(cfg, seed);
    env.reset(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let frames: Vec<_> = env
        .stereo
        .cameras
        .iter()
        .map(|c| c.render(&env.scene, 0.0, &mut rng))
        .collect();
    let refs: Vec<FrameRef> = frames
        .iter()
        .map(armada_actor::detector::frame_ref)
        .collect();
    let vars = candle_nn::VarMap::new();
    let dev = candle_core::Device::Cpu;
    let net = CentreNet::new(armada_nets::seeded_init::seeded_builder(
        &vars,
        seed,
        candle_core::DType::F32,
        &dev,
    ))?;
    let pass = || -> anyhow::Result<usize> {
        let y = net.forward(&input(&refs, &dev)?)?;
        Ok(decode(&y.get(0)?, 0.3)?.len() + decode(&y.get(1)?, 0.3)?.len())
    };
    pass()?;
    let mut ms = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t0 = Instant::now();
        pass()?;
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    Ok(ms[ms.len() / 2])
}
