//! A centre-point object detector for the pick-place stereo cameras ("Objects as
//! Points", Zhou et al. 2019, sized for one CPU core): five 3×3 convolutions take an
//! RGB-D frame, averaged to half its resolution, to a map at 1/16 of it, and a 1×1 head predicts per cell
//! the score that an object's anchor point (its top-face centre) lies in the cell,
//! that point's offset inside the cell, and the object's box as distances from the
//! point. Colour is one input among four: objects of one colour, random colours or
//! stripes are told apart by shape and depth.
//!
//! Training ([`targets`], [`loss`]): Gaussian score targets around each anchor
//! cell and CenterNet's penalty-reduced focal loss; L1 on the offset and the log box
//! distances at the anchor cells and their neighbours. Inference
//! ([`CentreNet::detect`]): the cells above a score threshold, one per predicted
//! anchor. [`average_precision`] is the VOC all-point AP
//! at an IoU threshold (mAP@0.5 with one class).

use super::layers::Conv;
use candle_core::{Device, Result, Tensor};
use candle_nn::{Init, VarBuilder};

/// The input is the frame averaged over blocks of this many pixels square: the
/// network sees 160 × 120 of a 320 × 240 camera (the top face that locates an object
/// is then found at full resolution, from depth: see the pick-place perception).
pub const INPUT_POOL: usize = 2;
/// Output stride in frame pixels: one score cell per 16 × 16 (8 × 8 of the input).
pub const STRIDE: usize = 16;
/// Input planes: red, green, blue, depth.
pub const IN_CHANNELS: usize = 4;
/// Output planes: score logit, offset (x, y), log box distances (left, top, right, bottom).
pub const OUT_CHANNELS: usize = 7;
/// The trunk's 3×3 convolutions: (output channels, stride). Receptive field 47 input
/// pixels (94 frame pixels).
const TRUNK: [(usize, usize); 5] = [(16, 2), (32, 2), (48, 2), (48, 1), (48, 1)];
/// Depth the input's depth plane is centred on, metres (the cameras look at the trays
/// from about 0.8 m), and its scale.
const DEPTH_CENTRE: f32 = 0.8;
const DEPTH_SCALE: f32 = 0.2;
/// The input value of a pixel whose ray hits nothing.
const NO_DEPTH: f32 = 3.0;
/// Detections whose anchors lie closer than this are one object, frame pixels (two
/// objects' top-face centres lie farther apart in any view of the trays).
const MIN_SEPARATION: f32 = 10.0;
/// Weight of the box-distance loss against the score and offset losses.
const BOX_WEIGHT: f64 = 0.5;
/// Score probabilities are kept inside [ε, 1 − ε] in the loss.
const PROB_EPS: f64 = 1e-4;

/// One rendered camera frame, borrowed: `colour` RGB rows, `depth` z-depth in metres
/// (0 where nothing is hit).
#[derive(Debug, Clone, Copy)]
pub struct FrameRef<'a> {
    pub width: usize,
    pub height: usize,
    pub colour: &'a [u8],
    pub depth: &'a [f32],
}

/// One object in a frame: its anchor point (top-face centre, or the box centre when
/// that point is outside the image) and its pixel box `[u0, v0, u1, v1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxLabel {
    pub anchor: [f32; 2],
    pub bbox: [f32; 4],
}

/// One detection: anchor point, box and score in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detected {
    pub anchor: [f32; 2],
    pub bbox: [f32; 4],
    pub score: f32,
}

/// The network.
pub struct CentreNet {
    trunk: Vec<(Conv, Tensor)>,
    head: Tensor,
    score_bias: Tensor,
    box_bias: Tensor,
}

impl CentreNet {
    /// The network with fresh (Kaiming) or loaded weights under `vb`.
    pub fn new(vb: VarBuilder) -> Result<Self> {
        let mut trunk = vec![];
        let mut c_in = IN_CHANNELS;
        for (i, &(c_out, stride)) in TRUNK.iter().enumerate() {
            let vb = vb.pp(format!("trunk.{i}"));
            let conv = Conv::new(c_in, c_out, 3, stride, 1, vb.clone())?;
            let bias = vb.get_with_hints(c_out, "bias", Init::Const(0.0))?;
            trunk.push((conv, bias));
            c_in = c_out;
        }
        let head = vb.get_with_hints(
            (OUT_CHANNELS, c_in),
            "head.weight",
            Init::Randn {
                mean: 0.0,
                stdev: 0.01,
            },
        )?;
        // The score's bias starts at logit(0.01): almost every cell is background
        // (CenterNet's prior); the regression biases at 0.
        let score_bias = vb.get_with_hints(1, "head.score_bias", Init::Const(-4.6))?;
        let box_bias = vb.get_with_hints(OUT_CHANNELS - 1, "head.box_bias", Init::Const(0.0))?;
        Ok(Self {
            trunk,
            head,
            score_bias,
            box_bias,
        })
    }

    /// The [`input`] of frames (N, IN_CHANNELS, H/2, W/2) → (N, OUT_CHANNELS, …) at
    /// one cell per [`STRIDE`] frame pixels ([`map_size`]).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for (conv, bias) in &self.trunk {
            h = conv
                .forward(&h)?
                .broadcast_add(&bias.reshape((1, (), 1, 1))?)?
                .relu()?;
        }
        let (n, c, rows, cols) = h.dims4()?;
        // Concatenated on every call: the optimizer updates the variables in place.
        let head_bias = Tensor::cat(&[&self.score_bias, &self.box_bias], 0)?;
        let y = self
            .head
            .broadcast_matmul(&h.reshape((n, c, rows * cols))?)?
            .broadcast_add(&head_bias.reshape((1, (), 1))?)?;
        y.reshape((n, OUT_CHANNELS, rows, cols))
    }

    /// The objects in `frame`, as [`decode`] finds them above `threshold`.
    pub fn detect(&self, frame: FrameRef, threshold: f32) -> Result<Vec<Detected>> {
        let x = input(&[frame], &self.head.device().clone())?;
        let y = self.forward(&x)?;
        decode(&y.get(0)?, threshold)
    }
}

/// The network with the weights of a `detector.safetensors` file's bytes; `origin`
/// names the file in errors (a missing or misshapen tensor is an error, not a panic).
pub fn load(
    bytes: &[u8],
    origin: &str,
) -> std::result::Result<CentreNet, crate::checkpoint::CheckpointError> {
    let corrupt = |reason: String| crate::checkpoint::CheckpointError::Corrupt {
        origin: origin.into(),
        reason,
    };
    let tensors: std::collections::HashMap<String, Tensor> =
        crate::checkpoint::from_bytes(bytes, origin)?
            .into_iter()
            .collect();
    let vb = VarBuilder::from_tensors(tensors, candle_core::DType::F32, &Device::Cpu);
    CentreNet::new(vb).map_err(|e| corrupt(format!("not a detector's weights: {e}")))
}

/// The network's input for a batch of frames of one size, each 2 × 2 block of pixels
/// averaged into one ([`INPUT_POOL`]): colour scaled to [−0.5, 0.5], depth centred on
/// 0.8 m in units of 0.2 m, misses at 3. (An odd last row or column is dropped.)
pub fn input(frames: &[FrameRef], device: &Device) -> Result<Tensor> {
    let Some(first) = frames.first() else {
        return Err(candle_core::Error::Msg("no frames".into()));
    };
    let (w, h) = (first.width, first.height);
    let (pw, ph) = (w / INPUT_POOL, h / INPUT_POOL);
    if pw == 0 || ph == 0 {
        return Err(candle_core::Error::Msg(format!(
            "a {w}×{h} frame is too small"
        )));
    }
    let plane = pw * ph;
    let mut data = vec![0f32; frames.len() * IN_CHANNELS * plane];
    let share = 1.0 / (INPUT_POOL * INPUT_POOL) as f32;
    for (n, f) in frames.iter().enumerate() {
        if f.width != w || f.height != h || f.colour.len() != 3 * w * h || f.depth.len() != w * h {
            return Err(candle_core::Error::Msg(format!(
                "frame {n} is not a {w}×{h} RGB-D frame like the first"
            )));
        }
        let depth_value = |d: f32| {
            if d > 0.0 {
                ((d - DEPTH_CENTRE) / DEPTH_SCALE).clamp(-NO_DEPTH, NO_DEPTH)
            } else {
                NO_DEPTH
            }
        };
        let planes = &mut data[n * IN_CHANNELS * plane..(n + 1) * IN_CHANNELS * plane];
        let (colour_planes, depth_plane) = planes.split_at_mut(3 * plane);
        let (red, rest) = colour_planes.split_at_mut(plane);
        let (green, blue) = rest.split_at_mut(plane);
        // One output row at a time: the INPUT_POOL frame rows it averages, summed.
        for y in 0..ph {
            let row = y * pw..(y + 1) * pw;
            let (r, g, b, d) = (
                &mut red[row.clone()],
                &mut green[row.clone()],
                &mut blue[row.clone()],
                &mut depth_plane[row],
            );
            for v in y * INPUT_POOL..(y + 1) * INPUT_POOL {
                let colour = &f.colour[3 * v * w..3 * (v * w + pw * INPUT_POOL)];
                let depth = &f.depth[v * w..v * w + pw * INPUT_POOL];
                for x in 0..pw {
                    for u in x * INPUT_POOL..(x + 1) * INPUT_POOL {
                        r[x] += colour[3 * u] as f32;
                        g[x] += colour[3 * u + 1] as f32;
                        b[x] += colour[3 * u + 2] as f32;
                        d[x] += depth_value(depth[u]);
                    }
                }
            }
            // Colour sums to means in [−0.5, 0.5]; depth sums to means.
            for c in [r, g, b] {
                for v in c.iter_mut() {
                    *v = *v * (share / 255.0) - 0.5;
                }
            }
            for v in d.iter_mut() {
                *v *= share;
            }
        }
    }
    Tensor::from_vec(data, (frames.len(), IN_CHANNELS, ph, pw), device)
}

/// Output map size of a `width × height` frame: (rows, cols).
pub fn map_size(width: usize, height: usize) -> (usize, usize) {
    let side = |n: usize| {
        TRUNK
            .iter()
            .fold(n / INPUT_POOL, |n, &(_, s)| (n.max(1) - 1) / s + 1)
    };
    (side(height), side(width))
}

/// Training targets of a batch, (N, 1, rows, cols) each but `regression` (N, 6, …).
pub struct Targets {
    /// Gaussian score targets, 1 at each anchor cell.
    pub score: Tensor,
    /// 1 at the anchor cells, else 0.
    pub anchors: Tensor,
    /// 1 where the regression is trained: each anchor cell and its 8 neighbours (a
    /// cell two objects share goes to the one whose anchor is nearer).
    pub regressed: Tensor,
    /// Offset from the cell (2) and log box distances (4) where `regressed`.
    pub regression: Tensor,
    /// Number of anchors in the batch (at least 1, the score loss's normaliser).
    pub count: f64,
    /// Number of regressed cells (at least 1).
    pub regressed_count: f64,
}

/// Where a label falls in the map: (row, col) of its anchor cell.
fn cell(label: &BoxLabel, rows: usize, cols: usize) -> (usize, usize) {
    let s = STRIDE as f32;
    let c = (label.anchor[0] / s).floor().clamp(0.0, cols as f32 - 1.0) as usize;
    let r = (label.anchor[1] / s).floor().clamp(0.0, rows as f32 - 1.0) as usize;
    (r, c)
}

/// The targets of a batch whose maps are `rows × cols`.
pub fn targets(
    labels: &[Vec<BoxLabel>],
    rows: usize,
    cols: usize,
    dev: &Device,
) -> Result<Targets> {
    let n = labels.len();
    let plane = rows * cols;
    let mut score = vec![0f32; n * plane];
    let mut anchors = vec![0f32; n * plane];
    let mut regressed = vec![0f32; n * plane];
    // Distance from each regressed cell's centre to the anchor it was given, pixels.
    let mut owner = vec![f32::MAX; n * plane];
    let mut reg = vec![0f32; n * 6 * plane];
    let mut count = 0usize;
    let s = STRIDE as f32;
    for (b, ls) in labels.iter().enumerate() {
        for l in ls {
            let (r, c) = cell(l, rows, cols);
            // CenterNet's radius rule of thumb for small boxes: a third of the smaller
            // side, in cells, at least one.
            let side = (l.bbox[2] - l.bbox[0]).min(l.bbox[3] - l.bbox[1]) / s;
            let radius = (side / 3.0).max(1.0);
            let sigma = (2.0 * radius + 1.0) / 6.0;
            let reach = radius.ceil() as i64;
            for dr in -reach..=reach {
                for dc in -reach..=reach {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if rr < 0 || cc < 0 || rr >= rows as i64 || cc >= cols as i64 {
                        continue;
                    }
                    let g = (-((dr * dr + dc * dc) as f32) / (2.0 * sigma * sigma)).exp();
                    let i = b * plane + rr as usize * cols + cc as usize;
                    score[i] = score[i].max(g);
                }
            }
            let i = r * cols + c;
            if anchors[b * plane + i] == 0.0 {
                count += 1;
            }
            anchors[b * plane + i] = 1.0;
            score[b * plane + i] = 1.0;
            let dist = [
                l.anchor[0] - l.bbox[0],
                l.anchor[1] - l.bbox[1],
                l.bbox[2] - l.anchor[0],
                l.bbox[3] - l.anchor[1],
            ];
            for (dr, dc) in (-1i64..=1).flat_map(|dr| (-1i64..=1).map(move |dc| (dr, dc))) {
                let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                if rr < 0 || cc < 0 || rr >= rows as i64 || cc >= cols as i64 {
                    continue;
                }
                let (rr, cc) = (rr as usize, cc as usize);
                let j = rr * cols + cc;
                let centre = [(cc as f32 + 0.5) * s, (rr as f32 + 0.5) * s];
                let d = (centre[0] - l.anchor[0]).hypot(centre[1] - l.anchor[1]);
                if d >= owner[b * plane + j] {
                    continue;
                }
                owner[b * plane + j] = d;
                regressed[b * plane + j] = 1.0;
                let values = [
                    l.anchor[0] / s - cc as f32,
                    l.anchor[1] / s - rr as f32,
                    (dist[0].max(1.0) / s).ln(),
                    (dist[1].max(1.0) / s).ln(),
                    (dist[2].max(1.0) / s).ln(),
                    (dist[3].max(1.0) / s).ln(),
                ];
                for (k, v) in values.iter().enumerate() {
                    reg[(b * 6 + k) * plane + j] = *v;
                }
            }
        }
    }
    let regressed_count = regressed.iter().sum::<f32>().max(1.0) as f64;
    Ok(Targets {
        score: Tensor::from_vec(score, (n, 1, rows, cols), dev)?,
        anchors: Tensor::from_vec(anchors, (n, 1, rows, cols), dev)?,
        regressed: Tensor::from_vec(regressed, (n, 1, rows, cols), dev)?,
        regression: Tensor::from_vec(reg, (n, 6, rows, cols), dev)?,
        count: count.max(1) as f64,
        regressed_count,
    })
}

/// The loss of one batch's output `y` (N, 7, rows, cols): (total, score part, box part).
/// Score: CenterNet's focal loss (α = 2, β = 4) per anchor; box: L1 on the offset and
/// the log distances at the regressed cells (per cell), the distances weighted by 0.5.
pub fn loss(y: &Tensor, t: &Targets) -> Result<(Tensor, f32, f32)> {
    let logit = y.narrow(1, 0, 1)?;
    let p = candle_nn::ops::sigmoid(&logit)?.clamp(PROB_EPS, 1.0 - PROB_EPS)?;
    let one = p.ones_like()?;
    let pos = &t.anchors;
    let neg = (&one - pos)?;
    // Positives: −(1 − p)² log p; negatives: −(1 − y)⁴ p² log(1 − p).
    let pos_term = ((&one - &p)?.sqr()? * p.log()?)?.broadcast_mul(pos)?;
    let reduce = (&one - &t.score)?.sqr()?.sqr()?;
    let neg_term = ((p.sqr()? * (&one - &p)?.log()?)? * reduce)?.broadcast_mul(&neg)?;
    let score = ((pos_term + neg_term)?.sum_all()? / -t.count)?;
    let pred = y.narrow(1, 1, 6)?;
    let diff = (pred - &t.regression)?.abs()?.broadcast_mul(&t.regressed)?;
    let offset = diff.narrow(1, 0, 2)?.sum_all()?;
    let dist = diff.narrow(1, 2, 4)?.sum_all()?;
    let boxes = ((offset + (dist * BOX_WEIGHT)?)? / t.regressed_count)?;
    let total = (&score + &boxes)?;
    Ok((total, score.to_scalar::<f32>()?, boxes.to_scalar::<f32>()?))
}

/// The detections in one frame's output `y` (7, rows, cols), strongest first: every
/// cell whose score is above `threshold`, unless a stronger one already put its
/// anchor within [`MIN_SEPARATION`] of this one's (neighbouring cells of one object
/// predict the same anchor; two objects in neighbouring cells do not).
pub fn decode(y: &Tensor, threshold: f32) -> Result<Vec<Detected>> {
    let (_, rows, cols) = y.dims3()?;
    let v: Vec<Vec<f32>> = y.flatten_from(1)?.to_vec2()?;
    let s = STRIDE as f32;
    let mut cells: Vec<(usize, f32)> = (0..rows * cols)
        .map(|i| (i, 1.0 / (1.0 + (-v[0][i]).exp())))
        .filter(|&(_, p)| p >= threshold)
        .collect();
    cells.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut out: Vec<Detected> = vec![];
    for (i, p) in cells {
        let (r, c) = (i / cols, i % cols);
        let anchor = [(c as f32 + v[1][i]) * s, (r as f32 + v[2][i]) * s];
        let taken = out
            .iter()
            .any(|d| (d.anchor[0] - anchor[0]).hypot(d.anchor[1] - anchor[1]) < MIN_SEPARATION);
        if taken {
            continue;
        }
        let d = |k: usize| v[k][i].clamp(-8.0, 8.0).exp() * s;
        out.push(Detected {
            anchor,
            bbox: [
                anchor[0] - d(3),
                anchor[1] - d(4),
                anchor[0] + d(5),
                anchor[1] + d(6),
            ],
            score: p,
        });
    }
    Ok(out)
}

/// Intersection over union of two `[u0, v0, u1, v1]` boxes.
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |x: &[f32; 4]| (x[2] - x[0]).max(0.0) * (x[3] - x[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// The true box each of `detections` (taken in their order: strongest first) claims:
/// the unclaimed one it overlaps most, if by at least `min_iou`.
pub fn match_to_truth(
    detections: &[Detected],
    truths: &[BoxLabel],
    min_iou: f32,
) -> Vec<Option<usize>> {
    let mut claimed = vec![false; truths.len()];
    detections
        .iter()
        .map(|d| {
            let (j, o) = truths
                .iter()
                .enumerate()
                .filter(|(j, _)| !claimed[*j])
                .map(|(j, t)| (j, iou(&d.bbox, &t.bbox)))
                .max_by(|a, b| a.1.total_cmp(&b.1))?;
            (o >= min_iou).then(|| {
                claimed[j] = true;
                j
            })
        })
        .collect()
}

/// VOC all-point average precision of `detections[i]` against `truths[i]` (one class),
/// a detection counting as true when its box overlaps an unclaimed true box by at
/// least `min_iou`. 1 when there is nothing to find and nothing was found.
pub fn average_precision(
    detections: &[Vec<Detected>],
    truths: &[Vec<BoxLabel>],
    min_iou: f32,
) -> f64 {
    let total: usize = truths.iter().map(Vec::len).sum();
    let mut scored: Vec<(f32, bool)> = vec![];
    for (dets, ts) in detections.iter().zip(truths) {
        let mut dets = dets.clone();
        dets.sort_by(|a, b| b.score.total_cmp(&a.score));
        for (d, hit) in dets.iter().zip(match_to_truth(&dets, ts, min_iou)) {
            scored.push((d.score, hit.is_some()));
        }
    }
    if total == 0 {
        return if scored.is_empty() { 1.0 } else { 0.0 };
    }
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    // Precision/recall at each rank, then the area under the monotone envelope.
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut points = vec![(0.0f64, 1.0f64)];
    for (_, hit) in &scored {
        if *hit {
            tp += 1;
        } else {
            fp += 1;
        }
        points.push((tp as f64 / total as f64, tp as f64 / (tp + fp) as f64));
    }
    let mut ap = 0.0;
    let mut best = 0.0f64;
    for i in (1..points.len()).rev() {
        best = best.max(points[i].1);
        ap += (points[i].0 - points[i - 1].0) * best;
    }
    ap
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeded_init::seeded_builder;
    use candle_nn::VarMap;

    fn label(u: f32, v: f32, half: f32) -> BoxLabel {
        BoxLabel {
            anchor: [u, v],
            bbox: [u - half, v - half, u + half, v + half],
        }
    }

    /// An output map that holds exactly the targets, every regressed cell scoring
    /// high (logit +10 there, −10 elsewhere): one detection per object must remain.
    fn perfect_output(t: &Targets) -> Tensor {
        let logit = ((t.regressed.clone() * 20.0).unwrap() - 10.0).unwrap();
        Tensor::cat(&[&logit, &t.regression], 1).unwrap()
    }

    /// Each input value is the mean of its 2 × 2 block: colour in [−0.5, 0.5], depth
    /// centred and scaled, a miss (0 m) counted as NO_DEPTH; an odd last column dropped.
    #[test]
    fn the_input_averages_blocks_of_pixels() {
        let (w, h) = (5, 2);
        let colour: Vec<u8> = (0..3 * w * h).map(|i| (i * 17 % 256) as u8).collect();
        let depth: Vec<f32> = (0..w * h)
            .map(|i| if i == 3 { 0.0 } else { 0.7 + 0.01 * i as f32 })
            .collect();
        let frame = FrameRef {
            width: w,
            height: h,
            colour: &colour,
            depth: &depth,
        };
        let x = input(&[frame, frame], &Device::Cpu).unwrap();
        assert_eq!(x.dims(), &[2, IN_CHANNELS, 1, 2]);
        let got: Vec<f32> = x.get(1).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let depth_value = |d: f32| {
            if d > 0.0 {
                ((d - DEPTH_CENTRE) / DEPTH_SCALE).clamp(-NO_DEPTH, NO_DEPTH)
            } else {
                NO_DEPTH
            }
        };
        for cell in 0..2 {
            let pixels = [2 * cell, 2 * cell + 1, w + 2 * cell, w + 2 * cell + 1];
            for c in 0..3 {
                let mean = pixels
                    .iter()
                    .map(|&p| colour[3 * p + c] as f32)
                    .sum::<f32>()
                    / 4.0;
                let want = mean / 255.0 - 0.5;
                assert!(
                    (got[c * 2 + cell] - want).abs() < 1e-5,
                    "colour {c} cell {cell}"
                );
            }
            let want = pixels.iter().map(|&p| depth_value(depth[p])).sum::<f32>() / 4.0;
            assert!((got[3 * 2 + cell] - want).abs() < 1e-5, "depth cell {cell}");
        }
    }

    #[test]
    fn decoding_the_targets_gives_back_the_labels() {
        let (rows, cols) = map_size(320, 240);
        assert_eq!((rows, cols), (15, 20));
        // The first two in neighbouring cells, 18 px apart.
        let ls = vec![
            label(100.3, 60.7, 8.0),
            label(118.3, 60.7, 8.0),
            label(210.0, 180.5, 20.0),
        ];
        let t = targets(std::slice::from_ref(&ls), rows, cols, &Device::Cpu).unwrap();
        assert_eq!(t.count, 3.0);
        let y = perfect_output(&t);
        let found = decode(&y.get(0).unwrap(), 0.5).unwrap();
        assert_eq!(found.len(), 3, "{found:?}");
        for l in &ls {
            let d = found
                .iter()
                .find(|d| (d.anchor[0] - l.anchor[0]).abs() < 1e-3)
                .expect("the label's detection");
            assert!((d.anchor[1] - l.anchor[1]).abs() < 1e-3);
            for k in 0..4 {
                assert!((d.bbox[k] - l.bbox[k]).abs() < 1e-2, "{d:?} against {l:?}");
            }
        }
        // The perfect output costs (almost) nothing; a blank one costs more.
        let exact = Tensor::cat(
            &[
                &((t.anchors.clone() * 20.0).unwrap() - 10.0).unwrap(),
                &t.regression,
            ],
            1,
        )
        .unwrap();
        let (_, score, boxes) = loss(&exact, &t).unwrap();
        assert!(score < 1e-3 && boxes < 1e-4, "{score} {boxes}");
        let (_, blank, _) = loss(&y.zeros_like().unwrap(), &t).unwrap();
        assert!(blank > 1.0, "{blank}");
    }

    #[test]
    fn average_precision_counts_misses_and_false_alarms() {
        let truth = vec![vec![label(50.0, 50.0, 10.0), label(150.0, 50.0, 10.0)]];
        let hit = |l: &BoxLabel, score| Detected {
            anchor: l.anchor,
            bbox: l.bbox,
            score,
        };
        let all = vec![truth[0].iter().map(|l| hit(l, 0.9)).collect::<Vec<_>>()];
        assert!((average_precision(&all, &truth, 0.5) - 1.0).abs() < 1e-9);
        // One found, one missed: AP 0.5.
        let half = vec![vec![hit(&truth[0][0], 0.9)]];
        assert!((average_precision(&half, &truth, 0.5) - 0.5).abs() < 1e-9);
        // A false alarm ranked above both: precision 1/2 and 2/3 at the two hits, and
        // the envelope (the best precision at any recall at least as high) is 2/3.
        let mut noisy = all.clone();
        noisy[0].push(hit(&label(250.0, 150.0, 10.0), 0.95));
        let ap = average_precision(&noisy, &truth, 0.5);
        assert!((ap - 2.0 / 3.0).abs() < 1e-9, "{ap}");
        // A box shifted by more than half its size misses.
        let shifted = vec![vec![Detected {
            bbox: [62.0, 40.0, 82.0, 60.0],
            ..hit(&truth[0][0], 0.9)
        }]];
        assert_eq!(average_precision(&shifted, &truth, 0.5), 0.0);
    }

    #[test]
    fn a_few_adam_steps_learn_where_a_square_is() {
        // A 64 × 48 frame with one bright square: the loss falls and the detection
        // moves onto it.
        let (w, h) = (64usize, 48usize);
        let mut colour = vec![40u8; w * h * 3];
        let mut depth = vec![0.8f32; w * h];
        for v in 16..32 {
            for u in 24..40 {
                colour[(v * w + u) * 3..(v * w + u) * 3 + 3].copy_from_slice(&[200, 60, 60]);
                depth[v * w + u] = 0.75;
            }
        }
        let frame = FrameRef {
            width: w,
            height: h,
            colour: &colour,
            depth: &depth,
        };
        let vars = VarMap::new();
        let vb = seeded_builder(&vars, 3, candle_core::DType::F32, &Device::Cpu);
        let net = CentreNet::new(vb).unwrap();
        let mut opt = crate::adam::Adam::new(
            crate::sac::named_vars(&vars),
            crate::adam::AdamParams::with_lr(3e-3),
        );
        let x = input(&[frame], &Device::Cpu).unwrap();
        let (rows, cols) = map_size(w, h);
        let truth = vec![vec![BoxLabel {
            anchor: [32.0, 24.0],
            bbox: [24.0, 16.0, 40.0, 32.0],
        }]];
        let t = targets(&truth, rows, cols, &Device::Cpu).unwrap();
        let first = loss(&net.forward(&x).unwrap(), &t)
            .unwrap()
            .0
            .to_scalar::<f32>()
            .unwrap();
        for _ in 0..150 {
            let (l, _, _) = loss(&net.forward(&x).unwrap(), &t).unwrap();
            opt.step(&l.backward().unwrap()).unwrap();
        }
        let last = loss(&net.forward(&x).unwrap(), &t)
            .unwrap()
            .0
            .to_scalar::<f32>()
            .unwrap();
        assert!(last < first * 0.2, "loss {first} → {last}");
        let found = net.detect(frame, 0.3).unwrap();
        let best = found.first().expect("a detection");
        assert!(
            (best.anchor[0] - 32.0).abs() < 3.0 && (best.anchor[1] - 24.0).abs() < 3.0,
            "{best:?}"
        );
    }
}
