//! `armada detector eval`: stereo perception with the learned detector, and with the
//! colour blob detector beside it, on fresh pick-place scenes whose colours do not
//! identify objects. Per appearance:
//!
//! - mAP@0.5 of the learned detector in each camera (labels as `armada sim dataset`
//!   writes them);
//! - of the objects both cameras see, the share matched across the cameras: a match
//!   whose triangulated top-face centre lies within [`MATCH_RADIUS`] of the object's
//!   (each object and match counted once);
//! - the 3-D error of those matches' top-face centres (mean, p95);
//! - detections left unmatched, matches that are no object's;
//! - the learned detector's time per frame pair (both views, one core).

use crate::cli::{CommonArgs, DetectorEvalArgs};
use anyhow::bail;
use armada_actor::detector::LearnedDetector;
use armada_actor::tasks::pick_place::labels::{KeypointVisibility, labels};
use armada_actor::tasks::pick_place::perception::{Detector, PointDetector};
use armada_actor::tasks::pick_place::{ObjectEstimate, PickPlaceEnv};
use armada_core::config::{ObjectAppearance, ObjectSource, PickPlaceSimConfig};
use armada_nets::detector::{BoxLabel, Detected, average_precision};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// A match counts for an object when its top-face centre is this close, metres.
const MATCH_RADIUS: f64 = 0.015;
/// Scene seeds start here (plus --seed): away from `sim dataset`'s per-scene seeds,
/// which are random draws.
const SEED_BASE: u64 = 0x5eed_0e7a_0000;

/// One camera's detections and labels, image by image (for its mAP).
#[derive(Default)]
struct CameraRecord {
    detections: Vec<Vec<Detected>>,
    labels: Vec<Vec<BoxLabel>>,
}

/// One detector's stereo figures on one appearance.
#[derive(Debug, Default, Serialize)]
struct StereoFigures {
    /// Objects seen by both cameras.
    objects: usize,
    matched: usize,
    matched_share: f64,
    error_mm_mean: f64,
    error_mm_p95: f64,
    unmatched_detections: usize,
    wrong_matches: usize,
    #[serde(skip)]
    errors_mm: Vec<f64>,
}

impl StereoFigures {
    fn finish(&mut self) {
        self.matched_share = self.matched as f64 / self.objects.max(1) as f64;
        let mut e = self.errors_mm.clone();
        e.sort_by(f64::total_cmp);
        if !e.is_empty() {
            self.error_mm_mean = e.iter().sum::<f64>() / e.len() as f64;
            self.error_mm_p95 = e[((e.len() as f64 * 0.95).ceil() as usize).clamp(1, e.len()) - 1];
        } else {
            self.error_mm_mean = f64::NAN;
            self.error_mm_p95 = f64::NAN;
        }
    }
}

#[derive(Debug, Serialize)]
struct AppearanceFigures {
    appearance: ObjectAppearance,
    scenes: usize,
    map50_per_camera: [f64; 2],
    detect_ms_per_pair: f64,
    detector: StereoFigures,
    colour_blobs: StereoFigures,
}

pub fn run(common: &CommonArgs, args: &DetectorEvalArgs) -> anyhow::Result<()> {
    if args.scenes == 0 {
        bail!("--scenes must be at least 1");
    }
    if !(1..=5).contains(&args.objects) {
        bail!("--objects must be in 1..=5 (the source tray holds five)");
    }
    let cfg = common.load_config()?;
    let weights = args
        .weights
        .clone()
        .unwrap_or_else(|| PathBuf::from(&cfg.sim.pick_place.detector_weights));
    let model = Arc::new(LearnedDetector::load(&weights).map_err(anyhow::Error::msg)?);
    let mut out = vec![];
    for &appearance in &args.appearance {
        let sim = PickPlaceSimConfig {
            num_objects: args.objects,
            appearance,
            object_source: ObjectSource::GroundTruth,
            ..cfg.sim.pick_place.clone()
        };
        eprintln!(
            "{}: {} scenes of {} objects",
            serde_json::to_value(appearance)?.as_str().unwrap_or("?"),
            args.scenes,
            args.objects
        );
        out.push(one_appearance(&sim, cfg.run.seed, args.scenes, &model)?);
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "weights": weights, "appearances": out })
        );
        return Ok(());
    }
    println!(
        "{:<12} {:>14} {:>9} {:>22} {:>22}",
        "appearance", "mAP@0.5 (L/R)", "ms/pair", "detector: matched", "colour blobs: matched"
    );
    for a in &out {
        let fig = |s: &StereoFigures| match s.matched {
            0 => format!("0/{} –", s.objects),
            _ => format!(
                "{}/{} {:.1}/{:.1} mm",
                s.matched, s.objects, s.error_mm_mean, s.error_mm_p95
            ),
        };
        println!(
            "{:<12} {:>7.3}/{:<6.3} {:>9.2} {:>22} {:>22}",
            serde_json::to_value(a.appearance)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default(),
            a.map50_per_camera[0],
            a.map50_per_camera[1],
            a.detect_ms_per_pair,
            fig(&a.detector),
            fig(&a.colour_blobs)
        );
    }
    println!("(matched: objects seen by both cameras and located within 15 mm; error: mean/p95)");
    Ok(())
}

fn one_appearance(
    sim: &PickPlaceSimConfig,
    seed: u64,
    scenes: usize,
    model: &Arc<LearnedDetector>,
) -> anyhow::Result<AppearanceFigures> {
    let mut env = PickPlaceEnv::new(sim, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ SEED_BASE);
    let mut per_camera: [CameraRecord; 2] = Default::default();
    let mut figures = [StereoFigures::default(), StereoFigures::default()];
    let mut detect_s = 0.0;
    let mut done = 0;
    for s in 0..scenes {
        if s > 0 && crate::smoke::expired() {
            eprintln!(
                "stopping at the {} bound after {s} scenes",
                crate::smoke::VAR
            );
            break;
        }
        done = s + 1;
        env.reset(SEED_BASE + seed.wrapping_mul(1_000_003) + s as u64);
        let frames: Vec<_> = env
            .stereo
            .cameras
            .iter()
            .map(|c| c.render(&env.scene, sim.depth_noise_std as f32, &mut rng))
            .collect();
        let truth: Vec<_> = (0..2)
            .map(|c| labels(&frames[c], &env.stereo.cameras[c], &env.scene))
            .collect();
        let t0 = Instant::now();
        let points: Vec<_> = frames.iter().map(|f| model.points(f)).collect();
        detect_s += t0.elapsed().as_secs_f64();
        for c in 0..2 {
            per_camera[c].detections.push(
                points[c]
                    .iter()
                    .map(|p| Detected {
                        anchor: [p.point.x as f32, p.point.y as f32],
                        bbox: p.bbox.map(|x| x as f32),
                        score: p.score as f32,
                    })
                    .collect(),
            );
            per_camera[c].labels.push(
                truth[c]
                    .iter()
                    .map(|l| {
                        let b = l.bbox.map(|x| x as f32);
                        BoxLabel {
                            anchor: if l.visibility == KeypointVisibility::Outside {
                                [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0]
                            } else {
                                l.keypoint
                            },
                            bbox: b,
                        }
                    })
                    .collect(),
            );
        }
        // Objects both cameras see: their visible pixels in each view and true
        // top-face centres.
        let both: Vec<([usize; 2], nalgebra::Vector3<f64>)> = truth[0]
            .iter()
            .filter_map(|l| {
                let r = truth[1].iter().find(|r| r.id == l.id)?;
                let t = ObjectEstimate::ground_truth(&env.scene, l.id)?;
                Some((
                    [l.pixels, r.pixels],
                    t.centre + nalgebra::Vector3::new(0.0, 0.0, t.half_height),
                ))
            })
            .collect();
        for (k, kind) in [Detector::Learned, Detector::Blob].into_iter().enumerate() {
            env.stereo.detector = kind;
            // The learned detector's points from above: the network runs once a frame.
            let view = |c: usize| match kind {
                Detector::Learned => env.stereo.detections_at(c, &frames[c], &points[c]),
                _ => env.stereo.detect(c, &frames[c]),
            };
            let d = [view(0), view(1)];
            let matches = env.stereo.match_views(&d[0], &d[1]);
            let f = &mut figures[k];
            f.objects += both.len();
            f.unmatched_detections += d[0].len() + d[1].len() - 2 * matches.len();
            let mut used = vec![false; matches.len()];
            for (pixels, top) in &both {
                let best = matches
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| !used[*j])
                    .map(|(j, m)| (j, (m.top - top).norm()))
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                if let Some((j, e)) = best
                    && e <= MATCH_RADIUS
                {
                    used[j] = true;
                    f.matched += 1;
                    f.errors_mm.push(e * 1e3);
                } else {
                    tracing::debug!(
                        scene = s,
                        detector = ?kind,
                        "missed the object at {top:?} ({} and {} visible pixels)",
                        pixels[0],
                        pixels[1]
                    );
                }
            }
            f.wrong_matches += used.iter().filter(|u| !**u).count();
        }
        if (s + 1) % (scenes / 5).max(1) == 0 || s + 1 == scenes {
            eprintln!(
                "  [{}/{scenes}] detector matched {}/{}, colour blobs {}/{}",
                s + 1,
                figures[0].matched,
                figures[0].objects,
                figures[1].matched,
                figures[1].objects
            );
        }
    }
    for f in &mut figures {
        f.finish();
    }
    let [detector, colour_blobs] = figures;
    Ok(AppearanceFigures {
        appearance: sim.appearance,
        scenes: done,
        map50_per_camera: [0, 1]
            .map(|c| average_precision(&per_camera[c].detections, &per_camera[c].labels, 0.5)),
        detect_ms_per_pair: detect_s * 1e3 / done.max(1) as f64,
        detector,
        colour_blobs,
    })
}
