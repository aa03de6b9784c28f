//! `armada detector train`: the pick-place centre-point detector
//! ([`armada_nets::detector`]) trained from scratch on a folder written by `armada sim
//! dataset`, top to bottom:
//!
//! 1. load the train and val splits (colour, depth, YOLO pose labels);
//! 2. for each epoch, Adam steps on shuffled batches, each image mirrored left–right
//!    with probability ½, a progress line every tenth of the epoch;
//! 3. after each epoch, mAP@0.5 and the anchor error on the val split, the weights
//!    (`detector.safetensors`), `training.json` and `detector-curve.png` rewritten.

use crate::cli::{CommonArgs, DetectorArgs, DetectorCommand, DetectorTrainArgs};
use crate::plots::{Series, line_chart};
use anyhow::{Context, bail};
use armada_nets::adam::{Adam, AdamParams};
use armada_nets::detector::{
    BoxLabel, CentreNet, Detected, FrameRef, average_precision, input, loss, map_size,
    match_to_truth, targets,
};
use armada_nets::seeded_init::seeded_builder;
use candle_core::{DType, Device};
use candle_nn::VarMap;
use plotters::style::RGBColor;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Score above which a detection counts for the anchor error (AP uses every peak
/// above [`AP_THRESHOLD`]).
const DETECT_THRESHOLD: f32 = 0.3;
const AP_THRESHOLD: f32 = 0.05;
/// Most labels one image may carry (a label file with more is refused).
const MAX_LABELS: usize = 64;

pub fn run(common: &CommonArgs, args: &DetectorArgs) -> anyhow::Result<()> {
    match &args.command {
        DetectorCommand::Train(a) => train(common, a),
        DetectorCommand::Eval(a) => crate::commands::detector_eval::run(common, a),
    }
}

/// One labelled RGB-D image.
struct Sample {
    width: usize,
    height: usize,
    colour: Vec<u8>,
    /// z-depth, metres.
    depth: Vec<f32>,
    labels: Vec<BoxLabel>,
}

impl Sample {
    fn frame(&self) -> FrameRef<'_> {
        FrameRef {
            width: self.width,
            height: self.height,
            colour: &self.colour,
            depth: &self.depth,
        }
    }

    /// The sample mirrored left–right (u → width − u).
    fn mirrored(&self) -> Sample {
        let (w, h) = (self.width, self.height);
        let mut colour = vec![0u8; self.colour.len()];
        let mut depth = vec![0f32; self.depth.len()];
        for v in 0..h {
            for u in 0..w {
                let (from, to) = (v * w + u, v * w + (w - 1 - u));
                depth[to] = self.depth[from];
                colour[3 * to..3 * to + 3].copy_from_slice(&self.colour[3 * from..3 * from + 3]);
            }
        }
        let wf = w as f32;
        let labels = self
            .labels
            .iter()
            .map(|l| BoxLabel {
                anchor: [wf - l.anchor[0], l.anchor[1]],
                bbox: [wf - l.bbox[2], l.bbox[1], wf - l.bbox[0], l.bbox[3]],
            })
            .collect();
        Sample {
            width: w,
            height: h,
            colour,
            depth,
            labels,
        }
    }
}

/// One YOLO pose line `0 cx cy w h kx ky v` (normalised) as pixels: the anchor is the
/// keypoint unless it lies outside the image (v = 0), then the box centre.
fn parse_label(line: &str, w: f32, h: f32) -> anyhow::Result<BoxLabel> {
    let v: Vec<f32> = line
        .split_whitespace()
        .map(|t| {
            t.parse::<f32>()
                .with_context(|| format!("{t:?} is not a number"))
        })
        .collect::<anyhow::Result<_>>()?;
    if v.len() != 8 {
        bail!(
            "expected 8 fields (class cx cy w h kx ky v), got {}",
            v.len()
        );
    }
    if v.iter().any(|x| !x.is_finite()) || v[1..7].iter().any(|x| !(-0.5..=1.5).contains(x)) {
        bail!("coordinates must be finite and normalised to the image");
    }
    let (cx, cy, bw, bh) = (v[1] * w, v[2] * h, v[3] * w, v[4] * h);
    let bbox = [cx - bw / 2.0, cy - bh / 2.0, cx + bw / 2.0, cy + bh / 2.0];
    let anchor = if v[7] > 0.0 {
        [v[5] * w, v[6] * h]
    } else {
        [cx, cy]
    };
    Ok(BoxLabel { anchor, bbox })
}

/// The images of one split, sorted by name, at most `max` (0: all).
fn load_split(data: &Path, split: &str, max: usize) -> anyhow::Result<Vec<Sample>> {
    let dir = data.join("images").join(split);
    let mut names: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| {
            format!(
                "cannot read {} (is {} a folder written by `armada sim dataset`?)",
                dir.display(),
                data.display()
            )
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    names.sort();
    if max > 0 {
        names.truncate(max);
    }
    let mut out = Vec::with_capacity(names.len());
    for path in names {
        let Some(stem) = path.file_stem().map(|s| s.to_string_lossy().to_string()) else {
            continue;
        };
        let colour = image::open(&path)
            .with_context(|| format!("cannot read {}", path.display()))?
            .to_rgb8();
        let (w, h) = colour.dimensions();
        let depth_path = data.join("depth").join(split).join(format!("{stem}.png"));
        let depth = image::open(&depth_path)
            .with_context(|| format!("cannot read {}", depth_path.display()))?
            .into_luma16();
        if depth.dimensions() != (w, h) {
            bail!(
                "{} is {:?}, its colour image {}×{h}",
                depth_path.display(),
                depth.dimensions(),
                w
            );
        }
        let label_path = data.join("labels").join(split).join(format!("{stem}.txt"));
        let text = std::fs::read_to_string(&label_path)
            .with_context(|| format!("cannot read {}", label_path.display()))?;
        let labels = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| {
                parse_label(l, w as f32, h as f32)
                    .with_context(|| format!("{} line {}", label_path.display(), i + 1))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        if labels.len() > MAX_LABELS {
            bail!(
                "{} has {} labels (at most {MAX_LABELS})",
                label_path.display(),
                labels.len()
            );
        }
        out.push(Sample {
            width: w as usize,
            height: h as usize,
            colour: colour.into_raw(),
            depth: depth.into_raw().iter().map(|&d| d as f32 * 1e-4).collect(),
            labels,
        });
    }
    if let Some(first) = out.first() {
        let (w, h) = (first.width, first.height);
        if let Some(i) = out.iter().position(|s| (s.width, s.height) != (w, h)) {
            bail!("{split} image {i} is not {w}×{h} like the first");
        }
    }
    Ok(out)
}

/// Val-split figures after one epoch.
#[derive(Debug, Clone, Serialize)]
struct EpochRecord {
    epoch: usize,
    train_loss: f64,
    train_score_loss: f64,
    train_box_loss: f64,
    val_map50: f64,
    /// Mean pixel distance between the anchors of detections above the detection
    /// threshold and of the true boxes they overlap by IoU ≥ 0.5.
    val_anchor_error_px: f64,
    /// Share of true objects found above the detection threshold.
    val_recall: f64,
    seconds: f64,
}

/// mAP@0.5, mean anchor error (px) and recall at [`DETECT_THRESHOLD`] on `samples`.
fn evaluate(net: &CentreNet, samples: &[Sample]) -> anyhow::Result<(f64, f64, f64)> {
    let mut all: Vec<Vec<Detected>> = vec![];
    let (mut err, mut matched, mut truths) = (0.0f64, 0usize, 0usize);
    for s in samples {
        let dets = net.detect(s.frame(), AP_THRESHOLD)?;
        let confident: Vec<Detected> = dets
            .iter()
            .filter(|d| d.score >= DETECT_THRESHOLD)
            .copied()
            .collect();
        for (d, j) in confident
            .iter()
            .zip(match_to_truth(&confident, &s.labels, 0.5))
        {
            if let Some(j) = j {
                let l = &s.labels[j];
                err +=
                    ((d.anchor[0] - l.anchor[0]) as f64).hypot((d.anchor[1] - l.anchor[1]) as f64);
                matched += 1;
            }
        }
        truths += s.labels.len();
        all.push(dets);
    }
    let truth: Vec<Vec<BoxLabel>> = samples.iter().map(|s| s.labels.clone()).collect();
    let map = average_precision(&all, &truth, 0.5);
    let mean_err = if matched > 0 {
        err / matched as f64
    } else {
        f64::NAN
    };
    let recall = matched as f64 / truths.max(1) as f64;
    Ok((map, mean_err, recall))
}

fn save_weights(vars: &VarMap, path: &Path) -> anyhow::Result<()> {
    let tensors = armada_nets::sac::snapshot(vars)?;
    let bytes = armada_nets::checkpoint::to_bytes(&tensors)?;
    let tmp = path.with_extension("safetensors.tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

fn write_records(out: &Path, records: &[EpochRecord]) -> anyhow::Result<()> {
    let p = out.join("training.json");
    std::fs::write(&p, serde_json::to_string_pretty(records)?)
        .with_context(|| format!("cannot write {}", p.display()))?;
    let x = |f: fn(&EpochRecord) -> f64| -> Vec<(f64, f64)> {
        records.iter().map(|r| (r.epoch as f64, f(r))).collect()
    };
    let max_loss = records.iter().map(|r| r.train_loss).fold(1.0f64, f64::max);
    line_chart(
        &out.join("detector-curve.png"),
        "pick-place detector: training loss (scaled to the first epoch's) and val mAP@0.5",
        "epoch",
        "",
        (0.0, 1.05),
        &[
            Series {
                name: "training loss / max",
                points: x(|r| r.train_loss)
                    .iter()
                    .map(|&(e, l)| (e, l / max_loss))
                    .collect(),
                colour: RGBColor(200, 60, 40),
            },
            Series {
                name: "val mAP@0.5",
                points: x(|r| r.val_map50),
                colour: RGBColor(40, 90, 200),
            },
            Series {
                name: "val recall at score 0.3",
                points: x(|r| r.val_recall),
                colour: RGBColor(60, 160, 60),
            },
        ],
    )
}

fn train(common: &CommonArgs, args: &DetectorTrainArgs) -> anyhow::Result<()> {
    if args.epochs == 0 || args.batch == 0 {
        bail!("--epochs and --batch must be at least 1");
    }
    if !(args.lr > 0.0 && args.lr.is_finite()) {
        bail!("--lr must be a positive number");
    }
    let cfg = common.load_config()?;
    let train_set = load_split(&args.data, "train", args.max_images)?;
    let val_set = load_split(&args.data, "val", 0)?;
    let Some(first) = train_set.first() else {
        bail!("{} has no training images", args.data.display());
    };
    let (w, h) = (first.width, first.height);
    if let Some(v) = val_set.first()
        && (v.width, v.height) != (w, h)
    {
        bail!(
            "the val images are {}×{}, the training images {w}×{h}",
            v.width,
            v.height
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let (rows, cols) = map_size(w, h);
    let dev = Device::Cpu;
    let vars = VarMap::new();
    let net = CentreNet::new(seeded_builder(&vars, cfg.run.seed, DType::F32, &dev))?;
    let mut opt = Adam::new(
        armada_nets::sac::named_vars(&vars),
        AdamParams::with_lr(args.lr),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed ^ 0xde7e_c702);
    let steps_per_epoch = train_set.len().div_ceil(args.batch);
    eprintln!(
        "training the detector on {} images ({} objects), validating on {} ({} objects); \
         {} epochs of {steps_per_epoch} steps",
        train_set.len(),
        train_set.iter().map(|s| s.labels.len()).sum::<usize>(),
        val_set.len(),
        val_set.iter().map(|s| s.labels.len()).sum::<usize>(),
        args.epochs
    );
    let started = Instant::now();
    let weights = args.out.join("detector.safetensors");
    let mut records: Vec<EpochRecord> = vec![];
    let mut order: Vec<usize> = (0..train_set.len()).collect();
    for epoch in 1..=args.epochs {
        if epoch > args.epochs * 3 / 4 {
            opt.hp.lr = args.lr / 10.0;
        }
        order.shuffle(&mut rng);
        let (mut sum, mut sum_score, mut sum_box, mut seen) = (0.0f64, 0.0f64, 0.0f64, 0usize);
        for (step, chunk) in order.chunks(args.batch).enumerate() {
            if crate::smoke::expired() {
                break;
            }
            let mirrored: Vec<Option<Sample>> = chunk
                .iter()
                .map(|&i| rng.random_bool(0.5).then(|| train_set[i].mirrored()))
                .collect();
            let batch: Vec<&Sample> = chunk
                .iter()
                .zip(&mirrored)
                .map(|(&i, m)| m.as_ref().unwrap_or(&train_set[i]))
                .collect();
            let frames: Vec<FrameRef> = batch.iter().map(|s| s.frame()).collect();
            let labels: Vec<Vec<BoxLabel>> = batch.iter().map(|s| s.labels.clone()).collect();
            let x = input(&frames, &dev)?;
            let t = targets(&labels, rows, cols, &dev)?;
            let (l, score, boxes) = loss(&net.forward(&x)?, &t)?;
            let total = l.to_scalar::<f32>()?;
            if !total.is_finite() {
                bail!("the loss is {total} at epoch {epoch} step {step}: lower --lr");
            }
            opt.step(&l.backward()?)?;
            sum += total as f64 * chunk.len() as f64;
            sum_score += score as f64 * chunk.len() as f64;
            sum_box += boxes as f64 * chunk.len() as f64;
            seen += chunk.len();
            if (step + 1) % (steps_per_epoch / 10).max(1) == 0 || step + 1 == steps_per_epoch {
                eprintln!(
                    "[epoch {epoch}/{}, step {}/{steps_per_epoch}] loss {:.4} (score {:.4}, box \
                     {:.4})  {:.1} images/s",
                    args.epochs,
                    step + 1,
                    sum / seen as f64,
                    sum_score / seen as f64,
                    sum_box / seen as f64,
                    ((epoch - 1) * train_set.len() + seen) as f64
                        / started.elapsed().as_secs_f64().max(1e-9)
                );
            }
        }
        if seen == 0 {
            eprintln!("stopping at the {} bound", crate::smoke::VAR);
            break;
        }
        let (map, err, recall) = if val_set.is_empty() {
            (f64::NAN, f64::NAN, f64::NAN)
        } else {
            evaluate(&net, &val_set)?
        };
        let r = EpochRecord {
            epoch,
            train_loss: sum / seen as f64,
            train_score_loss: sum_score / seen as f64,
            train_box_loss: sum_box / seen as f64,
            val_map50: map,
            val_anchor_error_px: err,
            val_recall: recall,
            seconds: started.elapsed().as_secs_f64(),
        };
        eprintln!(
            "epoch {epoch}: val mAP@0.5 {map:.3}, recall {recall:.3}, anchor error {err:.2} px \
             ({:.0} s)",
            r.seconds
        );
        records.push(r);
        save_weights(&vars, &weights)?;
        write_records(&args.out, &records)?;
        if crate::smoke::expired() {
            break;
        }
    }
    let last = records.last();
    println!(
        "detector: {} (val mAP@0.5 {:.3}, anchor error {:.2} px) in {:.0} s; curve {}",
        weights.display(),
        last.map_or(f64::NAN, |r| r.val_map50),
        last.map_or(f64::NAN, |r| r.val_anchor_error_px),
        started.elapsed().as_secs_f64(),
        args.out.join("detector-curve.png").display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_lines_become_pixels_and_bad_ones_are_refused() {
        let l = parse_label("0 0.5 0.25 0.1 0.2 0.52 0.27 2", 320.0, 240.0).unwrap();
        assert_eq!(l.bbox, [144.0, 36.0, 176.0, 84.0]);
        assert!((l.anchor[0] - 166.4).abs() < 1e-3 && (l.anchor[1] - 64.8).abs() < 1e-3);
        // A keypoint outside the image: the box centre is the anchor.
        let o = parse_label("0 0.5 0.25 0.1 0.2 0 0 0", 320.0, 240.0).unwrap();
        assert_eq!(o.anchor, [160.0, 60.0]);
        for bad in [
            "0 0.5 0.25",
            "0 a 0.2 0.1 0.1 0.1 0.1 2",
            "0 NaN 0 0 0 0 0 2",
            "0 9 0 0 0 0 0 2",
        ] {
            assert!(parse_label(bad, 320.0, 240.0).is_err(), "{bad}");
        }
    }

    #[test]
    fn mirroring_twice_gives_back_the_sample() {
        let s = Sample {
            width: 4,
            height: 2,
            colour: (0..24).map(|i| i as u8).collect(),
            depth: (0..8).map(|i| i as f32).collect(),
            labels: vec![BoxLabel {
                anchor: [1.0, 0.5],
                bbox: [0.5, 0.0, 2.0, 1.0],
            }],
        };
        let m = s.mirrored();
        assert_eq!(m.depth[..4], [3.0, 2.0, 1.0, 0.0]);
        assert_eq!(m.labels[0].bbox, [2.0, 0.0, 3.5, 1.0]);
        let back = m.mirrored();
        assert_eq!((back.colour, back.depth), (s.colour, s.depth));
        assert_eq!(back.labels, s.labels);
    }
}
