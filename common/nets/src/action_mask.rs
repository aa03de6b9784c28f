//! Which heightmap pixels a push-grasp action may target: a prior on the action space
//! that the reference does not use (docs/reference.md §8 takes the argmax over every pixel).
//!
//! - a **grasp** at rotation k and pixel p lies on an object (its height is above
//!   `grasp_min_height_m`) and, when `fingers` is set, leaves room for both fingers:
//!   the open fingers' footprints at ±(opening/2 … opening/2 + thickness) along the jaw
//!   axis d = (cos θ, sin θ), ± width/2 across it, each grown by a margin (the guarded
//!   descent stops a few millimetres before a contact), are nowhere higher than
//!   `clearance_m` above the fingertip's target (surface − grasp depth, at least the
//!   minimum fingertip height; docs/reference.md §4). A finger that would land on a block is
//!   the most common failed grasp without this check; and, with a [`FaceCheck`], where
//!   the block edges around p agree on one orientation, the jaw axis lies within its
//!   largest angle of a face normal ([`crate::face_orientation`]);
//! - a **push** pixel lies within `push_radius_cells` (Chebyshev distance) of a cell
//!   on an object, so a 10 cm push from it can reach one; with a [`PushEdge`] the push
//!   must also end `margin_cells` inside the map (the workspace), so that the block it
//!   moves stays inside (then the push mask is per rotation).
//!
//! Without the mask a network trained from scratch spends most of its early grasps on
//! the empty table, where the label is always 0 and nothing is learned about objects.
//! The same mask is used for acting (the actor's argmax) and for the target's
//! max Q(s′) (the learner), so the bootstrap never reads Q values of pixels the policy
//! cannot choose. With `enclosing` (off in the default configuration), when no grasp
//! *on* an object leaves room for the fingers, grasps at pixels off the objects that
//! enclose one between the open fingers are allowed: a ring, cup or frame grasped
//! across its hole, where the closing span meets an object on both sides of the pixel
//! and both footprints, without their margin, have room. When no grasp has room (at an
//! angle the face check allows) the grasp mask falls back to every cell on an object, and with [`BlockedGrasps::Push`]
//! (the default) the mask is *push-only*: the policy pushes, and the learner's max Q(s′) is the best push,
//! until a push makes room for a grasp. A primitive with no valid pixel at all falls
//! back to the whole map, and then does not compete with the other primitive in the
//! greedy action ([`QMaps::best_action`]) while that one is allowed somewhere.

use super::QMaps;

pub use armada_core::config::{
    ActionMaskParams, BlockedGrasps, FaceCheck, FingerCheck, PalmCheck, PartGrasps, PushChain,
    PushContact, PushEdge, SteepContact,
};

use crate::box_filter::{box_max, box_sum, clamped_at, median3};
use crate::face_orientation::FaceOrientation;

/// Valid pixels of each primitive: grasps per rotation (`rotations × rows × cols`),
/// pushes per rotation with a push edge, else the same for every rotation
/// (`rows × cols`).
#[derive(Debug, Clone, PartialEq)]
pub struct ActionMask {
    rotations: usize,
    rows: usize,
    cols: usize,
    grasp: Vec<bool>,
    push: Vec<bool>,
    any_grasp: bool,
    any_push: bool,
    /// No grasp left room for the fingers and the grasp mask fell back to the objects.
    blocked: bool,
    push_only: bool,
}

/// Sample offsets (along, across) of one finger's footprint, at most 2 cells apart.
fn footprint(f: &FingerCheck) -> Vec<(f32, f32)> {
    let steps = |lo: f32, hi: f32| -> Vec<f32> {
        let n = ((hi - lo) / 2.0).ceil().max(1.0) as usize;
        (0..=n)
            .map(|i| lo + (hi - lo) * i as f32 / n as f32)
            .collect()
    };
    let w = f.half_width_cells;
    let mut out = Vec::new();
    for a in steps(f.along_cells[0], f.along_cells[1]) {
        for c in steps(-w, w) {
            out.push((a, c));
        }
    }
    out
}

/// The maximum of `values` over the square of half-side `half` cells turned by each of
/// `thetas` (radians; rows along sin θ, columns along cos θ) around each cell: the cells
/// whose centres lie in it, cells off the map counting as 0. Each row of a turned square
/// is one run of columns, so each maximum is that of one running row maximum per row,
/// and the running maxima (by width) serve every turn.
pub fn turned_square_maxima(
    values: &[f32],
    rows: usize,
    cols: usize,
    half: f32,
    thetas: &[f32],
) -> Vec<Vec<f32>> {
    let reach = (half * std::f32::consts::SQRT_2).ceil() as isize;
    // Per turn, per row offset: the run of column offsets inside (convex: one run).
    let runs: Vec<Vec<(isize, isize, usize)>> = thetas
        .iter()
        .map(|th| {
            let (s, c) = th.sin_cos();
            let inside = |dr: isize, dc: isize| {
                let (dr, dc) = (dr as f32, dc as f32);
                (dr * s + dc * c).abs() <= half + 1e-4 && (dr * c - dc * s).abs() <= half + 1e-4
            };
            (-reach..=reach)
                .filter_map(|dr| {
                    let mut dcs = (-reach..=reach).filter(|&dc| inside(dr, dc));
                    let lo = dcs.next()?;
                    let hi = dcs.next_back().unwrap_or(lo);
                    Some((dr, lo, (hi - lo + 1) as usize))
                })
                .collect()
        })
        .collect();
    let widest = runs.iter().flatten().map(|r| r.2).max().unwrap_or(0);
    // running[w - 1][i]: the maximum of the w cells from i along its row (clipped).
    let mut running: Vec<Vec<f32>> = Vec::with_capacity(widest);
    for w in 1..=widest {
        let next: Vec<f32> = match running.last() {
            None => values.iter().map(|&v| v.max(0.0)).collect(),
            Some(prev) => (0..rows * cols)
                .map(|i| {
                    if i % cols + w - 1 < cols {
                        prev[i].max(values[i + w - 1])
                    } else {
                        prev[i]
                    }
                })
                .collect(),
        };
        running.push(next);
    }
    runs.iter()
        .map(|runs| {
            let mut out = vec![0f32; rows * cols];
            for r in 0..rows as isize {
                for col in 0..cols as isize {
                    let mut m = 0f32;
                    for &(dr, lo, w) in runs {
                        let rr = r + dr;
                        if rr < 0 || rr >= rows as isize {
                            continue;
                        }
                        let (mut start, mut w) = (col + lo, w as isize);
                        if start < 0 {
                            w += start;
                            start = 0;
                        }
                        if w <= 0 || start >= cols as isize {
                            continue;
                        }
                        m = m.max(running[w as usize - 1][rr as usize * cols + start as usize]);
                    }
                    out[(r as usize) * cols + col as usize] = m;
                }
            }
            out
        })
        .collect()
}

/// Does the surface at cell (r, c) face a finger closing along `dir` (row, col, unit)?
/// The face's normal is the height gradient there (a 3 × 3 Sobel); it must lie within
/// `max_angle_rad` of the closing direction. A finger meeting a face obliquely, past
/// the friction cone, slides along it: a wedge grasped across one corner, a finger on
/// its side face and the other on its back. A cell without a gradient passes.
fn faces_the_finger(
    height: &impl Fn(i64, i64) -> f32,
    r: i64,
    c: i64,
    dir: (f32, f32),
    max_angle_rad: f32,
) -> bool {
    let h = |dr: i64, dc: i64| height(r + dr, c + dc);
    let g_col = (h(-1, 1) + 2.0 * h(0, 1) + h(1, 1)) - (h(-1, -1) + 2.0 * h(0, -1) + h(1, -1));
    let g_row = (h(1, -1) + 2.0 * h(1, 0) + h(1, 1)) - (h(-1, -1) + 2.0 * h(-1, 0) + h(-1, 1));
    let norm = g_row.hypot(g_col);
    if !(norm.is_finite() && norm > 0.0) {
        return true;
    }
    // The surface rises into the block: the gradient points the way the finger closes.
    (g_row * dir.0 + g_col * dir.1) / norm >= max_angle_rad.cos()
}

/// Where a push's fingertip runs ([`PushContact`]). The window maximum around each cell
/// is the fingertip's height at a start cell (plus the clearance). Along the path's
/// centre line, the maximum over a smaller square window per rotation gives the highest
/// cell within the fingertip's half-width of the path: a square's reach across an
/// oblique path is its half-side times |cos θ| + |sin θ|, up to √2 at 45°, so at
/// oblique angles the square shrinks until its reach across the path is the window's
/// half-width again (5 cells: 4 at 22.5° and 45°). Oblique pushes had been allowed that
/// only grazed a block 7 cells off their line, and changed nothing: 55% of the tested
/// pushes at 45° against 19% of those along the axes (docs/results/push-grasp.md).
/// Every object widens by the square on both sides, so samples of the centre line one
/// half-side apart cannot step over one.
struct PushRuns {
    /// The fingertip's start height less the clearance per footprint turn (indexed by
    /// `start_of`): the window maximum, or the turned footprint's where that is higher,
    /// padded by `pad` cells of 0 on every side.
    start: Vec<Vec<f32>>,
    start_of: Vec<usize>,
    /// The maxima over each rotation's smaller square (indexed by `square_of`), padded
    /// the same way.
    reach: Vec<Vec<f32>>,
    square_of: Vec<usize>,
    pad: usize,
    padded_cols: usize,
    cols: usize,
    /// Per rotation: offsets along the centre line, one square half-side apart.
    path: Vec<Vec<isize>>,
    /// The clearance plus the rise: how much higher than a start's window maximum the
    /// path must reach.
    above_m: f32,
}

impl PushRuns {
    /// The half-side of rotation k's square: `reach_half_cells` across the path.
    fn square_half(p: &PushContact, k: usize, rotations: usize) -> usize {
        let th = k as f32 * std::f32::consts::TAU / rotations as f32;
        let across = th.sin().abs() + th.cos().abs();
        ((p.reach_half_cells as f32 / across).round() as usize).max(1)
    }

    /// `top`: the heights' maximum over the `p.window_half_cells` window ([`box_max`]);
    /// `heights`: the heights themselves.
    fn new(
        p: &PushContact,
        top: &[f32],
        heights: &[f32],
        rows: usize,
        cols: usize,
        rotations: usize,
    ) -> Self {
        let pad = p.length_cells.ceil() as usize + 1;
        let padded_cols = cols + 2 * pad;
        let padded = |v: &[f32]| {
            let mut out = vec![0f32; (rows + 2 * pad) * padded_cols];
            for r in 0..rows {
                let at = (r + pad) * padded_cols + pad;
                out[at..at + cols].copy_from_slice(&v[r * cols..(r + 1) * cols]);
            }
            out
        };
        let halves: Vec<usize> = (0..rotations)
            .map(|k| Self::square_half(p, k, rotations))
            .collect();
        let mut sizes = halves.clone();
        sizes.sort_unstable();
        sizes.dedup();
        let square_of = halves
            .iter()
            .map(|h| sizes.binary_search(h).unwrap_or(0))
            .collect();
        let reach = sizes
            .iter()
            .map(|&h| {
                if h == p.window_half_cells {
                    padded(top)
                } else {
                    padded(&box_max(heights, rows, cols, h))
                }
            })
            .collect();
        let path = (0..rotations)
            .map(|k| {
                let steps = (p.length_cells / halves[k] as f32).ceil().max(1.0) as usize;
                let th = k as f32 * std::f32::consts::TAU / rotations as f32;
                let (s, c) = th.sin_cos();
                let mut offsets: Vec<isize> = Vec::with_capacity(steps);
                for i in 1..=steps {
                    let a = p.length_cells * i as f32 / steps as f32;
                    // Along θ: (row, col) = (a sin θ, a cos θ).
                    let o =
                        (a * s).round() as isize * padded_cols as isize + (a * c).round() as isize;
                    if offsets.last() != Some(&o) {
                        offsets.push(o);
                    }
                }
                offsets
            })
            .collect();
        // The square footprint repeats every quarter turn. Unturned, a footprint no
        // wider than the window is inside it, and the window maximum is the start.
        let (start, start_of) = if p.footprint_half_cells > 0.0 {
            let quarter = |k: usize| (k * 4) % rotations;
            let mut turns: Vec<usize> = (0..rotations).map(quarter).collect();
            turns.sort_unstable();
            turns.dedup();
            let start_of = (0..rotations)
                .map(|k| turns.binary_search(&quarter(k)).unwrap_or(0))
                .collect();
            let own =
                |q: usize| q != 0 || p.footprint_half_cells.floor() as usize > p.window_half_cells;
            let thetas: Vec<f32> = turns
                .iter()
                .filter(|&&q| own(q))
                .map(|&q| q as f32 * std::f32::consts::TAU / (4 * rotations) as f32)
                .collect();
            let mut feet =
                turned_square_maxima(heights, rows, cols, p.footprint_half_cells, &thetas)
                    .into_iter();
            let start = turns
                .iter()
                .map(|&q| match own(q).then(|| feet.next()).flatten() {
                    Some(foot) => {
                        let higher: Vec<f32> =
                            top.iter().zip(&foot).map(|(a, b)| a.max(*b)).collect();
                        padded(&higher)
                    }
                    None => padded(top),
                })
                .collect();
            (start, start_of)
        } else {
            (vec![padded(top)], vec![0; rotations])
        };
        Self {
            start,
            start_of,
            reach,
            square_of,
            pad,
            padded_cols,
            cols,
            path,
            above_m: p.clearance_m + p.rise_m,
        }
    }

    /// Does the push at rotation k from cell i meet a cell `rise_m` above its fingertip?
    fn meets(&self, k: usize, i: usize) -> bool {
        let at = (i / self.cols + self.pad) * self.padded_cols + i % self.cols + self.pad;
        let limit = self.start[self.start_of[k]][at] + self.above_m;
        let reach = &self.reach[self.square_of[k]];
        self.path[k]
            .iter()
            .any(|&o| reach[(at as isize + o) as usize] > limit)
    }
}

/// What a push drives ahead of it ([`PushChain`]).
struct DrivenObjects {
    /// Cells an object occupies (widened by the fingertip's window), padded by `pad`
    /// free cells on every side.
    occupied: Vec<bool>,
    pad: usize,
    padded_cols: usize,
    rows: usize,
    cols: usize,
    /// Per rotation: the push's path, a cell apart, as offsets into `occupied`; and the
    /// offset of its end cell.
    path: Vec<Vec<isize>>,
    end: Vec<isize>,
    /// Per rotation: the unit direction (row, col).
    dir: Vec<(f32, f32)>,
    /// Sampling step of the objects ahead (cells).
    stride: i32,
    /// Per rotation: offsets of the cells 1, 2, … steps ahead along the direction, as
    /// far as the map reaches.
    ahead: Vec<Vec<isize>>,
}

impl DrivenObjects {
    fn new(
        occupied: &[bool],
        rows: usize,
        cols: usize,
        length_cells: f32,
        rotations: usize,
        window_half_cells: usize,
    ) -> Self {
        let pad = length_cells.ceil() as usize + 2;
        let padded_cols = cols + 2 * pad;
        let mut padded = vec![false; (rows + 2 * pad) * padded_cols];
        for r in 0..rows {
            let at = (r + pad) * padded_cols + pad;
            padded[at..at + cols].copy_from_slice(&occupied[r * cols..(r + 1) * cols]);
        }
        let offset = |a: f32, s: f32, c: f32| {
            (a * s).round() as isize * padded_cols as isize + (a * c).round() as isize
        };
        let dir: Vec<(f32, f32)> = (0..rotations)
            .map(|k| (k as f32 * std::f32::consts::TAU / rotations as f32).sin_cos())
            .collect();
        let steps = length_cells.round() as usize;
        Self {
            occupied: padded,
            pad,
            padded_cols,
            rows,
            cols,
            path: dir
                .iter()
                .map(|&(s, c)| (0..=steps).map(|a| offset(a as f32, s, c)).collect())
                .collect(),
            end: dir
                .iter()
                .map(|&(s, c)| offset(length_cells, s, c))
                .collect(),
            ahead: dir
                .iter()
                .map(|&(s, c)| (1..=rows + cols).map(|a| offset(a as f32, s, c)).collect())
                .collect(),
            dir,
            stride: window_half_cells.max(1) as i32,
        }
    }

    /// Do the objects on the path of the push at rotation k from cell i, and those
    /// touching them ahead of its end, fit between its end and the map's edge?
    fn fit(&self, k: usize, i: usize) -> bool {
        let at = (i / self.cols + self.pad) * self.padded_cols + i % self.cols + self.pad;
        let end = (at as isize + self.end[k]) as usize;
        let (er, ec) = (end / self.padded_cols, end % self.padded_cols);
        let inside = |r: usize, c: usize| {
            (self.pad..self.pad + self.rows).contains(&r)
                && (self.pad..self.pad + self.cols).contains(&c)
        };
        if !inside(er, ec) {
            return false;
        }
        let slack = self.slack_after(k, er, ec);
        // The path holds at most its own length of objects.
        if slack >= self.path[k].len() as i32 {
            return true;
        }
        if slack < 0 {
            return false;
        }
        let mut on_path = 0;
        for &o in &self.path[k] {
            on_path += i32::from(self.occupied[(at as isize + o) as usize]);
            if on_path > slack {
                return false;
            }
        }
        true
    }

    /// From the end cell (padded row, col) along rotation k: the cells between the
    /// objects touching the end ahead and the edge, free or not (the objects on the path
    /// pack into them); -1 when those objects reach the edge.
    fn slack_after(&self, k: usize, er: usize, ec: usize) -> i32 {
        let (s, c) = self.dir[k];
        let (r0, c0) = ((er - self.pad) as f32, (ec - self.pad) as f32);
        // Steps a ≥ 1 whose rounded cell stays inside, along each axis.
        let steps = |x0: f32, d: f32, n: usize| -> i32 {
            if d > 1e-6 {
                ((n as f32 - 0.5 - x0) / d - 1e-4).floor() as i32
            } else if d < -1e-6 {
                ((x0 + 0.5) / -d - 1e-4).floor() as i32
            } else {
                i32::MAX
            }
        };
        let room = steps(r0, s, self.rows).min(steps(c0, c, self.cols)).max(0);
        // The objects ahead, sampled `stride` cells apart: the occupancy is widened by
        // the fingertip's window, so a gap it shows is at least twice that wide.
        let end = (er * self.padded_cols + ec) as isize;
        let mut chain = 0i32;
        while chain < room {
            let a = (chain + self.stride).min(room);
            if !self.occupied[(end + self.ahead[k][a as usize - 1]) as usize] {
                break;
            }
            chain = a;
        }
        if chain > 0 && chain == room {
            -1
        } else {
            room - chain
        }
    }
}

/// The finger check's cell offsets per rotation.
struct FingerRoom {
    /// Per rotation: both fingers' footprint samples, (row, col) offsets.
    fingers: Vec<Vec<(i64, i64)>>,
    /// Per rotation: samples of the closing span between the fingertips' inner edges,
    /// on either side of the grasp point.
    between: Vec<[Vec<(i64, i64)>; 2]>,
    /// The span's half length (cells, rounded up).
    span: usize,
    depth_m: f32,
    min_tip_m: f32,
    clearance_m: f32,
    /// Per rotation: the palm's footprint samples (empty without a palm check), and the
    /// palm's reach (Chebyshev cells) and height above the fingertips.
    palm: Vec<Vec<(i64, i64)>>,
    palm_reach: usize,
    finger_length_m: f32,
    /// Per rotation and finger: the line from that finger's outer edge to the grasp
    /// point, for the steep-contact check, and its direction (row, col).
    closing: Vec<[Vec<(i64, i64)>; 2]>,
    closing_dirs: Vec<[(f32, f32); 2]>,
    steep: Option<SteepContact>,
}

impl FingerRoom {
    fn new(f: &FingerCheck, rotations: usize) -> Self {
        let points = footprint(f);
        let inner = f.along_cells[0];
        let steps = (inner.ceil() as i64).max(1);
        let mut fingers = Vec::with_capacity(rotations);
        let mut between = Vec::with_capacity(rotations);
        let mut palm = Vec::with_capacity(rotations);
        let mut closing = Vec::with_capacity(rotations);
        let mut closing_dirs = Vec::with_capacity(rotations);
        for k in 0..rotations {
            let th = k as f32 * std::f32::consts::TAU / rotations as f32;
            let (s, c) = th.sin_cos();
            // (along, across) → (row, col) = (y, x) cell offsets.
            let cell = |a: f32, w: f32| {
                (
                    (a * s + w * c).round() as i64,
                    (a * c - w * s).round() as i64,
                )
            };
            // Both fingers: ±along.
            fingers.push(
                points
                    .iter()
                    .flat_map(|&(a, w)| [cell(a, w), cell(-a, w)])
                    .collect(),
            );
            let side = |sign: f32| -> Vec<(i64, i64)> {
                (1..=steps)
                    .map(|i| cell(sign * inner * i as f32 / steps as f32, 0.0))
                    .collect()
            };
            let (plus, minus) = (side(1.0), side(-1.0));
            // Each finger's closing line: from its footprint's outer edge to the grasp
            // point, a cell apart at most.
            let outer = f.along_cells[1];
            let n_line = (outer.ceil() as usize).max(1);
            let line = |sign: f32| -> Vec<(i64, i64)> {
                (0..=n_line)
                    .map(|i| cell(sign * outer * (n_line - i) as f32 / n_line as f32, 0.0))
                    .collect()
            };
            closing.push([line(1.0), line(-1.0)]);
            // The line from +along closes towards -along, and the other way round.
            closing_dirs.push([(-s, -c), (s, c)]);
            between.push([plus, minus]);
            // The palm, sampled 3 cells apart: anything tall enough to reach it is a
            // block at least 25 mm (12 cells) wide.
            palm.push(match f.palm {
                None => vec![],
                Some(p) => {
                    let grid = |h: f32| -> Vec<f32> {
                        let n = (2.0 * h / 3.0).ceil().max(1.0) as usize;
                        (0..=n)
                            .map(|i| -h + 2.0 * h * i as f32 / n as f32)
                            .collect()
                    };
                    let across = grid(p.half_cells[1]);
                    grid(p.half_cells[0])
                        .into_iter()
                        .flat_map(|a| across.iter().map(move |&w| (a, w)))
                        .map(|(a, w)| cell(a, w))
                        .collect()
                }
            });
        }
        let (palm_reach, finger_length_m) = f.palm.map_or((0, 0.0), |p| {
            (
                p.half_cells[0].hypot(p.half_cells[1]).ceil() as usize,
                p.finger_length_m,
            )
        });
        Self {
            fingers,
            between,
            span: inner.ceil() as usize,
            depth_m: f.depth_m,
            min_tip_m: f.min_tip_m,
            clearance_m: f.clearance_m,
            palm,
            palm_reach,
            finger_length_m,
            closing,
            closing_dirs,
            steep: f.steep_contact,
        }
    }

    /// Does each finger of a grasp at rotation k, cell (r, c) and this fingertip target
    /// meet a steep face ([`SteepContact`]) as the jaw closes?
    fn meets_faces(
        &self,
        height: &impl Fn(i64, i64) -> f32,
        k: usize,
        r: i64,
        c: i64,
        tip: f32,
    ) -> bool {
        let Some(steep) = self.steep else {
            return true;
        };
        self.closing[k]
            .iter()
            .zip(&self.closing_dirs[k])
            .all(|(line, &dir)| {
                let mut cells = line.iter().map(|&(dr, dc)| (r + dr, c + dc));
                // Nothing stands above the fingertips: the jaw closes on nothing.
                cells
                    .by_ref()
                    .find(|&(rr, cc)| height(rr, cc) > tip + steep.touch_m)
                    .is_none_or(|(fr, fc)| {
                        let first = height(fr, fc);
                        // A face from the fingertips up, or a slope that climbs `rise_m` from
                        // where the finger first touches within `run_cells` of it. The run
                        // is a distance, not a count of line samples: on an oblique line
                        // the rounded cells step up to √2 apart, and a 46° face climbed
                        // 5 mm in two such steps.
                        let within_run = |&(rr, cc): &(i64, i64)| {
                            ((rr - fr) as f32).hypot((cc - fc) as f32) <= steep.run_cells + 1e-3
                        };
                        let steep_enough = first >= tip + steep.face_m
                            || cells
                                .take_while(within_run)
                                .any(|(rr, cc)| height(rr, cc) >= first + steep.rise_m);
                        steep_enough
                            && steep
                                .max_normal_angle_rad
                                .is_none_or(|a| faces_the_finger(height, fr, fc, dir, a))
                    })
            })
    }

    /// Do both fingers' footprints at rotation k around cell (r, c) stay at or below
    /// `limit` (metres)?
    fn fingers_below(
        &self,
        height: &impl Fn(i64, i64) -> f32,
        k: usize,
        r: i64,
        c: i64,
        limit: f32,
    ) -> bool {
        self.fingers[k]
            .iter()
            .all(|&(dr, dc)| height(r + dr, c + dc) <= limit)
    }

    /// The fingertips' target height for a grasp at a cell of this height.
    fn tip(&self, h: f32) -> f32 {
        (h - self.depth_m).max(self.min_tip_m)
    }

    /// Per rotation and cell (`rotations × rows × cols`): `candidate(k, cell)` and no
    /// footprint cell higher than the clearance above the fingertips' target.
    fn grasps(
        &self,
        height: &impl Fn(i64, i64) -> f32,
        rows: usize,
        cols: usize,
        candidate: impl Fn(usize, usize) -> bool,
    ) -> Vec<bool> {
        let n = rows * cols;
        // Cells that can reach the palm of the lowest grasp, and the pixels within the
        // palm's reach of one: only those check the palm.
        let palm_floor = self.min_tip_m + self.finger_length_m;
        let tall: Vec<f32> = if self.palm[0].is_empty() {
            vec![]
        } else {
            (0..n)
                .map(|i| {
                    let h = height((i / cols) as i64, (i % cols) as i64);
                    // The part tier reads depth shadows as infinitely high, for the fingers.
                    (h.is_finite() && h > palm_floor) as u8 as f32
                })
                .collect()
        };
        let any_tall = tall.iter().any(|&t| t > 0.0);
        let near_tall = if any_tall {
            box_sum(&tall, rows, cols, 2 * self.palm_reach + 1)
        } else {
            vec![0.0; n]
        };
        let heights: Vec<f32> = if any_tall || self.steep.is_some() {
            (0..n)
                .map(|i| height((i / cols) as i64, (i % cols) as i64))
                .collect()
        } else {
            vec![]
        };
        // The palm's samples lie up to 3 cells apart: each reads the highest cell within
        // one cell of it, so a narrow peak between them (a tilted block's corner or
        // ridge) still stops the palm.
        let palm_top = if any_tall {
            box_max(&heights, rows, cols, 1)
        } else {
            vec![]
        };
        let palm_height = |r: i64, c: i64| clamped_at(&palm_top, rows, cols, r, c);
        // The steep-contact check reads the 3×3 median of the heights: a slope is told
        // from a face by a few millimetres over a few cells, which one millimetre of depth
        // noise per cell would otherwise decide (a prism's 46° faces passed by chance).
        // A median keeps a step a step, where a mean would turn it into a steep slope.
        let face_heights = if self.steep.is_some() {
            median3(&heights, rows, cols)
        } else {
            vec![]
        };
        let face_height = |r: i64, c: i64| clamped_at(&face_heights, rows, cols, r, c);
        let mut out = vec![false; self.fingers.len() * n];
        for k in 0..self.fingers.len() {
            for i in (0..n).filter(|&i| candidate(k, i)) {
                let (r, c) = ((i / cols) as i64, (i % cols) as i64);
                let tip = self.tip(height(r, c));
                out[k * n + i] = self.fingers_below(height, k, r, c, tip + self.clearance_m)
                    && self.meets_faces(&face_height, k, r, c, tip)
                    && (near_tall[i] < 0.5
                        || self.palm[k].iter().all(|&(dr, dc)| {
                            let h = palm_height(r + dr, c + dc);
                            !h.is_finite() || h < tip + self.finger_length_m
                        }));
            }
        }
        out
    }

    /// Does a grasp at rotation k and this cell enclose an object: does the closing
    /// span cross an object that stands above the fingertips' target on *both* sides of
    /// the grasp point (the walls of a ring or cup around a hollow pixel), so that both
    /// closing fingers would meet it? A span that grazes one block's corner does not.
    fn encloses(
        &self,
        k: usize,
        i: usize,
        rows: usize,
        cols: usize,
        on_object: &[bool],
        height: &impl Fn(i64, i64) -> f32,
    ) -> bool {
        let (r, c) = ((i / cols) as i64, (i % cols) as i64);
        let tip = self.tip(height(r, c));
        let meets = |&(dr, dc): &(i64, i64)| {
            let (rr, cc) = (r + dr, c + dc);
            rr >= 0
                && cc >= 0
                && (rr as usize) < rows
                && (cc as usize) < cols
                && on_object[rr as usize * cols + cc as usize]
                && height(rr, cc) > tip + self.clearance_m
        };
        self.between[k].iter().all(|side| side.iter().any(meets))
    }
}

/// The face check: per cell, the faces' orientation, and the largest jaw angle from it.
struct SquareToFaces {
    faces: FaceOrientation,
    check: FaceCheck,
    rotations: usize,
}

impl SquareToFaces {
    fn new(
        check: &FaceCheck,
        height: &impl Fn(i64, i64) -> f32,
        rows: usize,
        cols: usize,
        rotations: usize,
    ) -> Self {
        Self {
            faces: FaceOrientation::new(height, rows, cols, check.window_cells, check.edge_step_m),
            check: *check,
            rotations,
        }
    }

    /// May a grasp at rotation k close at cell i? The jaw axis at θ_k runs along
    /// (cos θ, sin θ) in (column, row) cells, as the finger footprints do.
    fn allows(&self, k: usize, i: usize) -> bool {
        self.allows_within(k, i, self.check.max_angle_rad)
    }

    /// The same with another largest angle (radians).
    fn allows_within(&self, k: usize, i: usize, max_angle_rad: f32) -> bool {
        let theta = k as f32 * std::f32::consts::TAU / self.rotations as f32;
        self.faces.coherence[i] < self.check.min_coherence
            || self.faces.jaw_offset(i, theta) <= max_angle_rad.min(self.check.max_angle_rad)
    }
}

impl ActionMask {
    /// The mask of a depth heightmap (metres, `rows × cols`; non-finite = empty).
    pub fn new(depth: &[f32], rows: usize, cols: usize, p: &ActionMaskParams) -> Self {
        assert_eq!(depth.len(), rows * cols, "depth heightmap size");
        let n = rows * cols;
        let rotations = p.rotations.max(1);
        // Beyond the map's edge the nearest edge cell continues: a block that lies across
        // the edge goes on under a finger placed past it.
        let height = |r: i64, c: i64| -> f32 {
            if n == 0 {
                return 0.0;
            }
            let v = clamped_at(depth, rows, cols, r, c);
            if v.is_finite() { v } else { 0.0 }
        };
        let on_object: Vec<bool> = depth
            .iter()
            .map(|&v| v.is_finite() && v > p.grasp_min_height_m)
            .collect();
        let occupied: Vec<f32> = on_object.iter().map(|&g| g as u8 as f32).collect();
        let inside_by = |inset: usize| -> Vec<bool> {
            if inset == 0 {
                return on_object.clone();
            }
            let k = 2 * inset + 1;
            let full = (k * k) as f32 - 0.5;
            let counts = box_sum(&occupied, rows, cols, k);
            (0..n).map(|i| on_object[i] && counts[i] > full).collect()
        };
        let inside = inside_by(p.grasp_inset_cells);
        let mut blocked = false;
        let square = p
            .faces
            .map(|f| SquareToFaces::new(&f, &height, rows, cols, rotations));
        let square_to_faces = |k: usize, i: usize| square.as_ref().is_none_or(|s| s.allows(k, i));
        let grasp = match &p.fingers {
            None => (0..rotations * n)
                .map(|j| inside[j % n] && square_to_faces(j / n, j % n))
                .collect(),
            Some(f) => {
                let room = FingerRoom::new(f, rotations);
                let mut grasp = room.grasps(&height, rows, cols, |k, i| {
                    inside[i] && square_to_faces(k, i)
                });
                if let Some(part) = p.part_grasps.filter(|_| !grasp.iter().any(|&g| g)) {
                    // No room with the full margin and inset: grasps of one part of an
                    // object (a ring's bar with a finger in its hole, a cup's wall).
                    // With the small margin a finger fits in a depth shadow (cells the
                    // camera does not see, read as the table): its footprint must land
                    // where the camera sees, or next to such a cell (a lone unseen cell
                    // is a sampling gap, not a shadow).
                    let finite: Vec<f32> =
                        depth.iter().map(|v| v.is_finite() as u8 as f32).collect();
                    let seen = box_sum(&finite, rows, cols, 3);
                    let plain_height = &height;
                    let height = |r: i64, c: i64| -> f32 {
                        let inside_map = r >= 0 && c >= 0 && r < rows as i64 && c < cols as i64;
                        if inside_map && seen[r as usize * cols + c as usize] < 0.5 {
                            f32::INFINITY
                        } else {
                            height(r, c)
                        }
                    };
                    let inside = inside_by(part.inset_cells);
                    let full_room = room;
                    let room = FingerRoom::new(&f.with_margin(part.margin_cells), rotations);
                    let square = |k: usize, i: usize| {
                        square
                            .as_ref()
                            .is_none_or(|s| s.allows_within(k, i, part.max_angle_rad))
                    };
                    // A taller neighbour keeps the full margin.
                    let clear = |k: usize, i: usize| {
                        part.taller_step_m.is_none_or(|step| {
                            let (r, c) = ((i / cols) as i64, (i % cols) as i64);
                            full_room.fingers_below(
                                plain_height,
                                k,
                                r,
                                c,
                                plain_height(r, c) + step,
                            )
                        })
                    };
                    grasp = room.grasps(&height, rows, cols, |k, i| {
                        inside[i] && square(k, i) && clear(k, i)
                    });
                }
                if p.enclosing && !grasp.iter().any(|&g| g) {
                    // Nothing to grasp *on* with room for the fingers: grasps at a pixel
                    // off the objects that enclose one between the open fingers (a ring
                    // or cup across its hole). The fingers land beside the object, not
                    // on it: no margin.
                    let room = FingerRoom::new(&f.without_margin(), rotations);
                    let near = box_sum(&occupied, rows, cols, 2 * room.span + 1);
                    grasp = room.grasps(&height, rows, cols, |k, i| {
                        near[i] > 0.5
                            && !on_object[i]
                            && room.encloses(k, i, rows, cols, &on_object, &height)
                    });
                }
                if !grasp.iter().any(|&g| g) {
                    // Tight clutter: no grasp leaves room, fall back to the objects.
                    blocked = true;
                    grasp = on_object.repeat(rotations);
                }
                grasp
            }
        };
        let near = box_sum(&occupied, rows, cols, 2 * p.push_radius_cells + 1);
        let near: Vec<bool> = near.iter().map(|&n| n > 0.5).collect();
        let push = match &p.push_edge {
            None => near,
            Some(edge) => {
                // Per rotation: the push's end stays `margin` inside the map.
                let mut push = vec![false; rotations * n];
                let (lo_r, hi_r) = (edge.margin_cells, rows as f32 - 1.0 - edge.margin_cells);
                let (lo_c, hi_c) = (edge.margin_cells, cols as f32 - 1.0 - edge.margin_cells);
                for k in 0..rotations {
                    let th = k as f32 * std::f32::consts::TAU / rotations as f32;
                    let (s, c) = th.sin_cos();
                    let (dr, dc) = (edge.length_cells * s, edge.length_cells * c);
                    for (i, _) in near.iter().enumerate().filter(|(_, v)| **v) {
                        let (r, col) = ((i / cols) as f32 + dr, (i % cols) as f32 + dc);
                        push[k * n + i] =
                            (lo_r..=hi_r).contains(&r) && (lo_c..=hi_c).contains(&col);
                    }
                }
                push
            }
        };
        // The push-contact and driven-objects rules both read the valid heights' window
        // maximum; with the same window it is computed once.
        let chain = p
            .push_edge
            .and_then(|e| e.chain.map(|c| (e.length_cells, c)));
        let heights = (p.push_contact.is_some() || chain.is_some())
            .then(|| armada_core::wire::valid_depth(depth));
        let contact_top = p
            .push_contact
            .zip(heights.as_ref())
            .map(|(c, h)| box_max(h, rows, cols, c.window_half_cells));
        let push = match (&p.push_contact, &contact_top, &heights) {
            (Some(contact), Some(top), Some(heights)) => {
                let per_rotation = push.len() == rotations * n;
                let runs = PushRuns::new(contact, top, heights, rows, cols, rotations);
                (0..rotations * n)
                    .map(|j| push[if per_rotation { j } else { j % n }] && runs.meets(j / n, j % n))
                    .collect()
            }
            _ => push,
        };
        let push = match chain.zip(heights.as_ref()) {
            None => push,
            Some(((length_cells, chain), heights)) => {
                let per_rotation = push.len() == rotations * n;
                let same_window = p
                    .push_contact
                    .is_some_and(|c| c.window_half_cells == chain.window_half_cells);
                let own_top;
                let top = match &contact_top {
                    Some(top) if same_window => top,
                    _ => {
                        own_top = box_max(heights, rows, cols, chain.window_half_cells);
                        &own_top
                    }
                };
                let occupied: Vec<bool> = top.iter().map(|&h| h > chain.min_height_m).collect();
                let driven = DrivenObjects::new(
                    &occupied,
                    rows,
                    cols,
                    length_cells,
                    rotations,
                    chain.window_half_cells,
                );
                (0..rotations * n)
                    .map(|j| push[if per_rotation { j } else { j % n }] && driven.fit(j / n, j % n))
                    .collect()
            }
        };
        let any_push = push.iter().any(|&g| g);
        Self {
            rotations,
            rows,
            cols,
            any_grasp: grasp.iter().any(|&g| g),
            any_push,
            blocked,
            push_only: blocked && any_push && p.blocked == BlockedGrasps::Push,
            grasp,
            push,
        }
    }

    /// Is (rotation, row, col) a valid pixel for the primitive (true = grasp)? Always
    /// true for a primitive without any valid pixel.
    pub fn allows(&self, grasp: bool, rotation: usize, row: usize, col: usize) -> bool {
        let (valid, any) = self.of(grasp);
        let (n, cell) = (self.rows * self.cols, row * self.cols + col);
        !any || if valid.len() == n {
            valid[cell]
        } else {
            valid[(rotation % self.rotations) * n + cell]
        }
    }

    /// A (rotation, row, col) drawn uniformly among those the mask allows for the
    /// primitive (true = grasp; a push's rotation is drawn uniformly, its mask being the
    /// same at every rotation); None when it allows none.
    pub fn sample(&self, grasp: bool, rng: &mut impl rand::Rng) -> Option<(usize, usize, usize)> {
        let (valid, any) = self.of(grasp);
        if !any {
            return None;
        }
        let count = valid.iter().filter(|&&v| v).count();
        let pick = rng.random_range(0..count);
        let (i, _) = valid.iter().enumerate().filter(|(_, v)| **v).nth(pick)?;
        let n = self.rows * self.cols;
        let (rotation, cell) = if valid.len() == n {
            (rng.random_range(0..self.rotations), i)
        } else {
            (i / n, i % n)
        };
        Some((rotation, cell / self.cols, cell % self.cols))
    }

    fn of(&self, grasp: bool) -> (&[bool], bool) {
        if grasp {
            (&self.grasp, self.any_grasp)
        } else {
            (&self.push, self.any_push)
        }
    }

    /// No grasp leaves room for the fingers and the policy should push
    /// ([`BlockedGrasps::Push`]): greedy and explored actions are pushes, and the
    /// target's max Q(s′) is the best push. The grasp mask still holds every cell on an
    /// object, for policies that only grasp.
    pub fn push_only(&self) -> bool {
        self.push_only
    }

    /// Separate places a grasp has room: the 8-connected regions of the cells where a
    /// grasp at some rotation leaves room for the fingers (one per graspable block,
    /// roughly; 0 when no grasp has room and the grasp mask fell back to the objects).
    pub fn grasp_regions(&self) -> usize {
        if self.blocked || !self.any_grasp {
            return 0;
        }
        let n = self.rows * self.cols;
        let mut open: Vec<bool> = vec![false; n];
        for (j, &g) in self.grasp.iter().enumerate() {
            open[j % n] |= g;
        }
        let mut regions = 0;
        let mut stack = Vec::new();
        for start in 0..n {
            if !open[start] {
                continue;
            }
            regions += 1;
            open[start] = false;
            stack.push(start);
            while let Some(i) = stack.pop() {
                let (r, c) = ((i / self.cols) as i64, (i % self.cols) as i64);
                // The 3 × 3 block around i; i itself is already closed.
                for nr in (r - 1).max(0)..=(r + 1).min(self.rows as i64 - 1) {
                    for nc in (c - 1).max(0)..=(c + 1).min(self.cols as i64 - 1) {
                        let k = nr as usize * self.cols + nc as usize;
                        if open[k] {
                            open[k] = false;
                            stack.push(k);
                        }
                    }
                }
            }
        }
        regions
    }

    /// Valid grasp actions, summed over rotations (for pictures and tests).
    pub fn grasp_cells(&self) -> usize {
        self.grasp.iter().filter(|&&g| g).count()
    }

    /// Valid push pixels, summed over rotations if pushes are per rotation (for pictures
    /// and tests).
    pub fn push_cells(&self) -> usize {
        self.push.iter().filter(|&&g| g).count()
    }
}

impl QMaps {
    /// (value, rotation, row, col) of the largest entry of one primitive's map (true =
    /// grasp) among the pixels `mask` allows (all pixels without a mask).
    pub fn best(&self, grasp: bool, mask: Option<&ActionMask>) -> (f32, usize, usize, usize) {
        let map = if grasp { &self.grasp } else { &self.push };
        let n = self.rows * self.cols;
        // Grasp masks are per rotation, push masks the same for every rotation.
        let valid = match mask.map(|m| m.of(grasp)) {
            Some((v, true)) if v.len() == map.len() || v.len() == n => Some(v),
            _ => None,
        };
        let Some(valid) = valid else {
            return Self::argmax(map, self.rows, self.cols);
        };
        let stride = if valid.len() == n { n } else { map.len() };
        let (mut bi, mut bv) = (0, f32::NEG_INFINITY);
        for (i, &v) in map.iter().enumerate() {
            if valid[i % stride] && v > bv {
                (bi, bv) = (i, v);
            }
        }
        (bv, bi / n, (bi / self.cols) % self.rows, bi % self.cols)
    }

    /// The greedy action: push where the mask is push-only or the best push beats the
    /// best grasp, else grasp; with its (value, rotation, row, col) among the allowed.
    /// A primitive the mask allows nowhere (its map falls back to every pixel) does not
    /// compete with one it allows somewhere: its values off the objects were never
    /// trained, and a push from one of them changes nothing (a block half out of the
    /// map that no allowed push can move, then the argmax push over the whole map).
    pub fn best_action(&self, mask: Option<&ActionMask>) -> (bool, (f32, usize, usize, usize)) {
        if let Some(m) = mask {
            if m.any_grasp && !m.any_push {
                return (true, self.best(true, mask));
            }
            if m.any_push && !m.any_grasp {
                return (false, self.best(false, mask));
            }
        }
        let push = self.best(false, mask);
        if mask.is_some_and(ActionMask::push_only) {
            return (false, push);
        }
        let grasp = self.best(true, mask);
        if push.0 > grasp.0 {
            (false, push)
        } else {
            (true, grasp)
        }
    }

    /// The value of the greedy action: the max Q(s′) of the target.
    pub fn best_value(&self, mask: Option<&ActionMask>) -> f32 {
        self.best_action(mask).1.0
    }

    /// This map's value at the greedy action of `chooser`: double DQN's future term,
    /// with `chooser` the current weights' maps and `self` the target network's. Both
    /// maps must have one shape.
    pub fn value_of_choice(&self, chooser: &QMaps, mask: Option<&ActionMask>) -> f32 {
        let (grasp, (_, k, r, c)) = chooser.best_action(mask);
        let map = if grasp { &self.grasp } else { &self.push };
        map[(k * self.rows + r) * self.cols + c]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: ActionMaskParams = ActionMaskParams {
        grasp_min_height_m: 0.01,
        grasp_inset_cells: 0,
        push_radius_cells: 2,
        rotations: 2,
        fingers: None,
        blocked: BlockedGrasps::Objects,
        push_edge: None,
        push_contact: None,
        enclosing: true,
        part_grasps: None,
        faces: None,
    };

    /// Fingers 2 cells thick, 3 cells wide, landing 4–6 cells from the grasp point.
    const F: FingerCheck = FingerCheck {
        along_cells: [4.0, 6.0],
        half_width_cells: 1.5,
        depth_m: 0.04,
        min_tip_m: 0.005,
        clearance_m: 0.01,
        margin_cells: 0.0,
        palm: None,
        steep_contact: None,
    };

    /// A `rows × cols` map of table with boxes of the given rows, columns and height.
    fn boxes(
        rows: usize,
        cols: usize,
        parts: &[(std::ops::Range<usize>, std::ops::Range<usize>, f32)],
    ) -> Vec<f32> {
        let mut d = vec![0f32; rows * cols];
        for (rs, cs, h) in parts {
            for r in rs.clone() {
                d[r * cols + cs.start..r * cols + cs.end].fill(*h);
            }
        }
        d
    }

    /// A 2 × 2 block at rows 4–5, cols 6–7 of a 10 × 12 map.
    fn block() -> Vec<f32> {
        let mut d = vec![0f32; 10 * 12];
        for r in 4..6 {
            for c in 6..8 {
                d[r * 12 + c] = 0.03;
            }
        }
        d[0] = f32::NAN;
        d
    }

    #[test]
    fn grasps_on_objects_pushes_near_them() {
        let m = ActionMask::new(&block(), 10, 12, &P);
        // The block dilated by 2 cells each way: 6 × 6.
        assert_eq!(m.push_cells(), 36);
        assert_eq!(m.grasp_cells(), 2 * 4);
        assert!(m.allows(true, 0, 4, 6) && m.allows(true, 1, 4, 6) && !m.allows(true, 0, 3, 6));
        assert!(m.allows(false, 0, 2, 4) && m.allows(false, 1, 7, 9));
        assert!(!m.allows(false, 0, 1, 6) && !m.allows(false, 1, 4, 10));
    }

    /// With a push contact a push must run into the block: one that starts beside it
    /// (its window reaches the block, so the fingertip rides at the block's top) or
    /// heads away from it does not.
    #[test]
    fn pushes_must_run_into_an_object_with_a_push_contact() {
        let p = ActionMaskParams {
            rotations: 4,
            push_radius_cells: 4,
            push_contact: Some(PushContact {
                window_half_cells: 1,
                reach_half_cells: 1,
                clearance_m: 0.004,
                length_cells: 4.0,
                rise_m: 0.01,
                footprint_half_cells: 0.0,
            }),
            ..P
        };
        let m = ActionMask::new(&block(), 10, 12, &p);
        // θ = 0 is +x (towards higher columns), θ = π/2 is +y (higher rows).
        assert!(
            m.allows(false, 0, 4, 3),
            "from 3 cells left of the block, towards it"
        );
        assert!(!m.allows(false, 2, 4, 3), "the same cell, away from it");
        assert!(
            !m.allows(false, 0, 4, 5),
            "from beside it: the fingertip rides over it"
        );
        assert!(m.allows(false, 1, 1, 7), "from above it, towards +y");
        assert!(!m.allows(false, 1, 6, 7), "below it, away from it");
        // Without the contact check every rotation of a near pixel is allowed.
        let open = ActionMask::new(
            &block(),
            10,
            12,
            &ActionMaskParams {
                push_contact: None,
                ..p
            },
        );
        assert!(open.allows(false, 2, 4, 3) && open.allows(false, 0, 4, 5));
        assert!(m.push_cells() < 4 * open.push_cells());
    }

    /// A push at 45° meets a block only within the fingertip's half-width (5 cells) of
    /// its line: one passing 4.2 cells from the block's corner meets it, one passing
    /// 6.4 cells off does not, though a 5-cell square around its line reaches 7.1 cells
    /// across it.
    #[test]
    fn an_oblique_push_meets_only_what_lies_within_its_width() {
        let (rows, cols) = (40, 40);
        let d = boxes(rows, cols, &[(20..23, 20..23, 0.03)]);
        let p = ActionMaskParams {
            rotations: 8,
            push_radius_cells: 20,
            push_contact: Some(PushContact {
                window_half_cells: 5,
                reach_half_cells: 5,
                clearance_m: 0.004,
                length_cells: 20.0,
                rise_m: 0.01,
                footprint_half_cells: 0.0,
            }),
            ..P
        };
        let m = ActionMask::new(&d, rows, cols, &p);
        // k = 1: along (row, col) = (1, 1)/√2. From (8, 16) the line r − c = −8 passes the
        // corner (20, 22) 4.2 cells off; from (8, 19), r − c = −11, 6.4 cells off.
        assert!(m.allows(false, 1, 8, 16));
        assert!(!m.allows(false, 1, 8, 19));
        // Straight at it.
        assert!(m.allows(false, 1, 10, 10));
    }

    /// The finger check of `F` with an 18 × 4-cell palm, 50 mm above the fingertips.
    fn with_palm(rotations: usize) -> ActionMaskParams {
        ActionMaskParams {
            rotations,
            fingers: Some(FingerCheck {
                palm: Some(PalmCheck {
                    half_cells: [9.0, 2.0],
                    finger_length_m: 0.05,
                }),
                ..F
            }),
            ..P
        }
    }

    /// A tall block beside a grasp stops the palm: with the palm check, the grasps whose
    /// palm footprint covers it go; the fingers' footprints alone allow them.
    #[test]
    fn the_palm_must_clear_a_tall_neighbour() {
        let (rows, cols) = (24, 24);
        // The block to grasp, and a standing long block 6 cells to its right.
        let d = boxes(
            rows,
            cols,
            &[(10..14, 10..14, 0.03), (10..14, 20..24, 0.10)],
        );
        let fingers_only = ActionMaskParams {
            rotations: 4,
            fingers: Some(F),
            ..P
        };
        let open = ActionMask::new(&d, rows, cols, &fingers_only);
        let m = ActionMask::new(&d, rows, cols, &with_palm(4));
        // Jaw along x (k = 0): the fingers land at cols 16–18 and 6–8, between the
        // blocks, but the palm reaches col 21.
        assert!(open.allows(true, 0, 12, 12) && !m.allows(true, 0, 12, 12));
        // Jaw along y (k = 1): the palm spans cols 10–14, clear of the tall block.
        assert!(m.allows(true, 1, 12, 12));
        // The tall block itself is grasped: its own palm clears it.
        assert!(m.allows(true, 1, 12, 21));
    }

    /// The palm reads the highest cell within one cell of each of its samples (3 cells
    /// apart): a one-cell ridge between two samples (a tilted block's edge pointing up)
    /// stops it too.
    #[test]
    fn a_narrow_ridge_between_the_palm_samples_stops_the_palm() {
        let (rows, cols) = (24, 28);
        // The block to grasp, and the ridge between the palm samples at cols 18 and 21.
        let d = boxes(rows, cols, &[(10..14, 10..14, 0.03), (8..16, 20..21, 0.10)]);
        let m = ActionMask::new(&d, rows, cols, &with_palm(4));
        // Jaw along x (k = 0): the fingers land at cols 16–18 and 6–8, the palm spans
        // cols 3–21.
        assert!(!m.allows(true, 0, 12, 12));
        // Jaw along y (k = 1): the palm spans cols 10–14, clear of the ridge.
        assert!(m.allows(true, 1, 12, 12));
    }

    /// A finger closing square onto a face meets it within the angle; one closing at 60°
    /// to its normal, or away from it, does not; a cell without a gradient passes.
    #[test]
    fn a_finger_must_close_onto_a_face_not_along_it() {
        // A 30 mm step whose face normal runs along +col: the block covers col ≥ 10.
        let step = |_: i64, c: i64| if c >= 10 { 0.03f32 } else { 0.0 };
        let max = 45f32.to_radians();
        let at = |deg: f32| {
            let a = deg.to_radians();
            (a.sin(), a.cos())
        };
        assert!(faces_the_finger(&step, 5, 10, at(0.0), max));
        assert!(faces_the_finger(&step, 5, 10, at(30.0), max));
        assert!(!faces_the_finger(&step, 5, 10, at(60.0), max));
        assert!(!faces_the_finger(&step, 5, 10, at(180.0), max));
        let flat = |_: i64, _: i64| 0.02f32;
        assert!(faces_the_finger(&flat, 5, 10, at(90.0), max));
    }

    #[test]
    fn turned_square_maxima_are_the_window_along_the_axes_and_a_diamond_at_45() {
        let (rows, cols) = (9, 11);
        let mut v: Vec<f32> = (0..rows * cols).map(|i| ((i * 7919) % 13) as f32).collect();
        v[4 * cols + 5] = 100.0;
        for half in [1usize, 2] {
            let quarter = turned_square_maxima(&v, rows, cols, half as f32, &[0.0]).remove(0);
            assert_eq!(quarter, box_max(&v, rows, cols, half), "half {half}");
            let turned =
                turned_square_maxima(&v, rows, cols, half as f32, &[std::f32::consts::FRAC_PI_2])
                    .remove(0);
            assert_eq!(turned, quarter, "a quarter turn is the same square");
        }
        let mut spike = vec![0f32; rows * cols];
        spike[4 * cols + 5] = 1.0;
        let d =
            turned_square_maxima(&spike, rows, cols, 2.2, &[std::f32::consts::FRAC_PI_4]).remove(0);
        for r in 0..rows {
            for c in 0..cols {
                // Turned 45°, the square of half-side 2.2 is the diamond |dr| + |dc| <= 3.1.
                let l1 = (r as i32 - 4).abs() + (c as i32 - 5).abs();
                assert_eq!(
                    d[r * cols + c],
                    if l1 <= 3 { 1.0 } else { 0.0 },
                    "({r}, {c})"
                );
            }
        }
    }

    /// A narrower contact band keeps the oblique pushes that run into a block and drops
    /// the one that would only graze its corner with the fingers' edge.
    #[test]
    fn an_oblique_push_grazing_a_corner_is_masked_with_a_narrow_contact_band() {
        let (rows, cols) = (40, 40);
        let d = boxes(rows, cols, &[(20..23, 20..23, 0.03)]);
        let with = |reach_half_cells| ActionMaskParams {
            rotations: 8,
            push_radius_cells: 20,
            push_contact: Some(PushContact {
                window_half_cells: 5,
                reach_half_cells,
                clearance_m: 0.004,
                length_cells: 20.0,
                rise_m: 0.01,
                footprint_half_cells: 0.0,
            }),
            ..P
        };
        let wide = ActionMask::new(&d, rows, cols, &with(5));
        let narrow = ActionMask::new(&d, rows, cols, &with(3));
        // k = 1, along (1, 1)/√2: from (8, 16) the line passes the corner (20, 22) 4.2
        // cells off, from (8, 13) 2.1 cells off.
        assert!(wide.allows(false, 1, 8, 16) && wide.allows(false, 1, 8, 13));
        assert!(!narrow.allows(false, 1, 8, 16));
        assert!(narrow.allows(false, 1, 8, 13));
        assert!(narrow.allows(false, 1, 10, 10), "straight at it");
    }

    /// A push whose pixel is clear of a block by the window but whose turned finger
    /// footprint reaches it: the guarded descent stops on the block, and the push rides
    /// over it.
    #[test]
    fn an_oblique_push_whose_fingers_land_on_a_block_is_masked() {
        let (rows, cols) = (24, 24);
        let d = boxes(rows, cols, &[(11..15, 2..22, 0.05)]);
        let with = |footprint_half_cells| ActionMaskParams {
            rotations: 8,
            push_radius_cells: 6,
            push_contact: Some(PushContact {
                window_half_cells: 2,
                reach_half_cells: 2,
                clearance_m: 0.004,
                length_cells: 6.0,
                rise_m: 0.01,
                footprint_half_cells,
            }),
            ..P
        };
        let window_only = ActionMask::new(&d, rows, cols, &with(0.0));
        let fingers = ActionMask::new(&d, rows, cols, &with(2.2));
        // θ = 45° (rotation 1 of 8) from 3 rows above the block: the window (rows 6–10)
        // misses it, the turned square's corner reaches row 11.
        assert!(window_only.allows(false, 1, 8, 9));
        assert!(!fingers.allows(false, 1, 8, 9));
        // Along the axes the footprint is the window's square: θ = 90° from 4 rows above.
        assert!(window_only.allows(false, 2, 7, 9) && fingers.allows(false, 2, 7, 9));
    }

    /// With a push edge a push must end inside the map: from a pixel near the left
    /// border pushes towards −x (θ = π) are out, towards +x in.
    #[test]
    fn pushes_must_end_inside_the_map_with_a_push_edge() {
        let p = ActionMaskParams {
            rotations: 4,
            push_edge: Some(PushEdge {
                length_cells: 3.0,
                margin_cells: 1.0,
                chain: None,
            }),
            ..P
        };
        let m = ActionMask::new(&block(), 10, 12, &p);
        // (row 4, col 4): +x ends at col 7, −x at col 1 (inside by 1), +y at row 7,
        // −y at row 1.
        assert!(m.allows(false, 0, 4, 4) && m.allows(false, 2, 4, 4));
        // (row 4, col 9): +x ends at col 12, off the map; −x at col 6.
        assert!(!m.allows(false, 0, 4, 9) && m.allows(false, 2, 4, 9));
        // (row 2, col 6): −y ends at row −1, +y at row 5.
        assert!(!m.allows(false, 3, 2, 6) && m.allows(false, 1, 2, 6));
        // Off the block's neighbourhood nothing is allowed at any rotation.
        assert!((0..4).all(|k| !m.allows(false, k, 9, 0)));
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..100 {
            let (k, r, c) = m.sample(false, &mut rng).unwrap();
            assert!(m.allows(false, k, r, c));
        }
    }

    /// Three 3-cell blocks in a row along x (cols 28–36 of 40) and a push towards +x
    /// from col 26 that ends at col 32, inside the margin: it drives 9 cells of blocks,
    /// and only 7 are left between its end and the edge. A lone block fits.
    #[test]
    fn a_push_keeps_the_row_it_drives_inside() {
        let (rows, cols) = (10, 40);
        let row_of = |blocks: usize| boxes(rows, cols, &[(4..6, 28..28 + 3 * blocks, 0.03)]);
        let with = |chain| ActionMaskParams {
            rotations: 4,
            push_edge: Some(PushEdge {
                length_cells: 6.0,
                margin_cells: 2.0,
                chain,
            }),
            ..P
        };
        let chain = Some(PushChain {
            window_half_cells: 0,
            min_height_m: 0.01,
        });
        let three = row_of(3);
        assert!(!ActionMask::new(&three, rows, cols, &with(chain)).allows(false, 0, 4, 26));
        assert!(ActionMask::new(&three, rows, cols, &with(None)).allows(false, 0, 4, 26));
        assert!(ActionMask::new(&row_of(1), rows, cols, &with(chain)).allows(false, 0, 4, 26));
        // Towards −x, away from the edge, the row stays.
        assert!(ActionMask::new(&three, rows, cols, &with(chain)).allows(false, 2, 4, 38));
    }

    #[test]
    fn an_empty_map_allows_everything() {
        let m = ActionMask::new(&vec![0.0; 10 * 12], 10, 12, &P);
        assert!(m.allows(true, 1, 0, 0) && m.allows(false, 0, 9, 11));
    }

    /// A 4 cm tall bar 2 cells wide (cols 14–15) and 12 long (rows 6–17), and a 3 cm
    /// block 5 cells to its right at rows 6–8: with 4 rotations the jaws close across
    /// the bar at k = 0 and 2 (along the columns), along it at k = 1 and 3.
    #[test]
    fn grasps_need_room_for_both_fingers() {
        let (rows, cols) = (24, 30);
        let d = boxes(rows, cols, &[(6..18, 14..16, 0.04), (6..9, 20..23, 0.03)]);
        let p = ActionMaskParams {
            rotations: 4,
            fingers: Some(F),
            ..P
        };
        let m = ActionMask::new(&d, rows, cols, &p);
        // Across the bar, away from the block: both fingers land on the table.
        assert!(m.allows(true, 0, 14, 14) && m.allows(true, 2, 14, 15));
        // Across the bar next to the block: the right finger lands on it.
        assert!(!m.allows(true, 0, 7, 14) && !m.allows(true, 2, 7, 15));
        // Along the bar's middle: both fingers land on the bar itself.
        assert!(!m.allows(true, 1, 12, 14) && !m.allows(true, 3, 12, 14));
        // The block, across the columns: the left finger lands on the bar.
        assert!(!m.allows(true, 0, 7, 21));
        // ... along the rows: room above and below it.
        assert!(m.allows(true, 1, 7, 21));
        // Off the objects nothing is allowed; pushes ignore the fingers.
        assert!(!m.allows(true, 0, 14, 5) && m.allows(false, 0, 14, 12));
        // A block whose top is 5 cm above a 4 cm neighbour's: the fingertip goes to
        // 9 − 4 = 5 cm, so the neighbour is 1 cm below it and leaves room.
        let mut tall = d.clone();
        for r in 6..9 {
            for c in 20..23 {
                tall[r * cols + c] = 0.09;
            }
        }
        assert!(ActionMask::new(&tall, rows, cols, &p).allows(true, 2, 7, 21));
    }

    /// The steep-contact rule of the defaults (a face 5 mm up, or 5 mm in 2 cells),
    /// without the normal check.
    const STEEP: SteepContact = SteepContact {
        run_cells: 2.0,
        touch_m: 0.001,
        rise_m: 0.005,
        face_m: 0.005,
        max_normal_angle_rad: None,
    };

    /// Fingers landing 22–24 cells from the grasp point, at 4 rotations.
    fn wide_jaw(steep_contact: Option<SteepContact>) -> ActionMaskParams {
        ActionMaskParams {
            rotations: 4,
            fingers: Some(FingerCheck {
                along_cells: [22.0, 24.0],
                steep_contact,
                ..F
            }),
            ..P
        }
    }

    /// A ramp on rows 6–13 rising 1 mm per cell from `raised` + 1 mm at col 10 to
    /// `raised` + 40 mm at col 49, and table elsewhere.
    fn ramp(rows: usize, cols: usize, raised: f32) -> Vec<f32> {
        let mut d = vec![0f32; rows * cols];
        for r in 6..14 {
            for c in 10..50 {
                d[r * cols + c] = raised + 0.001 * (c as f32 - 9.0);
            }
        }
        d
    }

    /// A wedge (rows 6–13, cols 10–49) whose top rises 1 mm per cell (26.6° at 2 mm
    /// cells) to a 40 mm end face, and fingers 44 cells apart, so that both land on the
    /// table at col 30: a jaw along the ramp there (21 mm high, fingertips at 5 mm) meets the
    /// ramp on one side, where the surface climbs too slowly; across it both fingers
    /// meet the wedge's vertical sides.
    #[test]
    fn fingers_must_meet_faces_not_ramps() {
        let (rows, cols) = (40, 60);
        let d = ramp(rows, cols, 0.0);
        // k = 0 and 2: the jaw along the columns; 1 and 3: along the rows.
        let m = ActionMask::new(&d, rows, cols, &wide_jaw(Some(STEEP)));
        let open = ActionMask::new(&d, rows, cols, &wide_jaw(None));
        assert!(!m.allows(true, 0, 10, 30) && !m.allows(true, 2, 10, 30));
        // At col 40 one finger's footprint (cols 16–18, 7–9 mm) lies on the ramp's low
        // end, within the footprint clearance: it meets the ramp there.
        assert!(!m.allows(true, 0, 10, 40) && open.allows(true, 0, 10, 40));
        assert!(m.allows(true, 1, 10, 30) && m.allows(true, 3, 10, 30));
        assert!(open.allows(true, 0, 10, 30) && open.allows(true, 1, 10, 30));
    }

    /// A ramp raised 10 mm at its low end (rows 6–13, 11 mm at col 10 rising 1 mm per
    /// cell to 50 mm at col 49), as a block lying on another: along the ramp the low
    /// finger meets a 6 mm step and then the ramp. Counted as a face from the
    /// fingertips up (`face_m` 5 mm) the grasp passes; with 10 mm it must climb like a
    /// slope and fails. Across the ramp both fingers meet its sides, 31 mm high.
    #[test]
    fn a_low_step_under_a_ramp_is_not_a_face() {
        let (rows, cols) = (40, 60);
        let d = ramp(rows, cols, 0.010);
        let with = |face_m| wide_jaw(Some(SteepContact { face_m, ..STEEP }));
        let low = ActionMask::new(&d, rows, cols, &with(0.005));
        let m = ActionMask::new(&d, rows, cols, &with(0.01));
        assert!(low.allows(true, 0, 10, 30) && low.allows(true, 2, 10, 30));
        assert!(!m.allows(true, 0, 10, 30) && !m.allows(true, 2, 10, 30));
        assert!(m.allows(true, 1, 10, 30) && m.allows(true, 3, 10, 30));
    }

    /// A roof-shaped prism (rows 10–34, ridge along the rows at col 30, 48 mm high) with
    /// faces of `slope` metres per cell, and fingers 44 cells apart that land on the
    /// table: a jaw across the ridge (k = 0) meets the faces, a jaw along it (k = 1) the
    /// vertical ends. A slope of 2.09 mm per 2 mm cell (46°, the training prism's faces)
    /// is too flat for the 5 mm in 2 cells (1.25 = 1/friction), even though, measured
    /// from 1 mm above the fingertips (8 mm), it climbs 5 mm above them in 2 cells; a 60°
    /// face (3.46 mm per cell) is steep enough.
    #[test]
    fn fingers_across_a_prism_need_faces_steeper_than_the_friction_cone() {
        let (rows, cols) = (48, 60);
        let roof = |slope: f32| {
            let mut d = vec![0f32; rows * cols];
            for r in 10..35 {
                for c in 0..cols {
                    let h = 0.048 - slope * (c as f32 - 30.0).abs();
                    d[r * cols + c] = h.max(0.0);
                }
            }
            d
        };
        let p = wide_jaw(Some(STEEP));
        let flat = ActionMask::new(&roof(0.00209), rows, cols, &p);
        assert!(!flat.allows(true, 0, 22, 30) && !flat.allows(true, 2, 22, 30));
        assert!(flat.allows(true, 1, 22, 30) && flat.allows(true, 3, 22, 30));
        let steep = ActionMask::new(&roof(0.00346), rows, cols, &p);
        assert!(steep.allows(true, 0, 22, 30) && steep.allows(true, 2, 22, 30));
    }

    /// The training prism (0.093 base, 0.05 long, 0.0486 high: 46° faces) alone on a
    /// 224 × 224 map of 2 mm cells, its ridge turned 30° off the columns, with Gaussian
    /// depth noise of `noise_m` per cell (seeded): the cells of the default mask's grasps
    /// at rotation k, among those on the prism.
    fn turned_prism_grasps(noise_m: f32) -> Vec<usize> {
        use rand::SeedableRng;
        let (rows, cols) = (224, 224);
        let (half_base, half_len, top) = (0.0467f32, 0.025f32, 0.0486f32);
        let yaw = 30f32.to_radians();
        let (s, c) = yaw.sin_cos();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut d = vec![0f32; rows * cols];
        for r in 0..rows {
            for col in 0..cols {
                let (x, y) = ((col as f32 - 112.0) * 0.002, (r as f32 - 112.0) * 0.002);
                // The prism's frame: u across the ridge (the base), v along it.
                let (u, v) = (x * c + y * s, -x * s + y * c);
                let h = if u.abs() <= half_base && v.abs() <= half_len {
                    top * (1.0 - u.abs() / half_base)
                } else {
                    0.0
                };
                let gauss = armada_core::sampling::standard_normal(&mut rng);
                d[r * cols + col] = (h + noise_m * gauss).max(0.0);
            }
        }
        let p = armada_core::config::Config::default()
            .sim
            .push_grasp
            .action_mask_params()
            .expect("the default mask is on");
        let m = ActionMask::new(&d, rows, cols, &p);
        (0..p.rotations)
            .map(|k| {
                (0..rows * cols)
                    .filter(|&i| d[i] > 0.01 && m.allows(true, k, i / cols, i % cols))
                    .count()
            })
            .collect()
    }

    /// A jaw across the ridge (rotations 1 and 9 of 16, 7.5° off the base) closes its
    /// fingers on the 46° faces, flatter than the friction cone: the default mask forbids
    /// it with or without 1 mm of depth noise, and allows the jaw along the ridge
    /// (rotations 5 and 13), whose fingers meet the vertical ends. Before the run was a
    /// distance and the check read median heights, the oblique line's √2 steps and
    /// the noise let across-ridge grasps through.
    #[test]
    fn a_turned_prism_is_grasped_by_its_ends_even_with_depth_noise() {
        for noise in [0.0, 0.001] {
            let n = turned_prism_grasps(noise);
            for k in [0, 1, 2, 8, 9, 10] {
                assert_eq!(
                    n[k], 0,
                    "noise {noise}: across the ridge at rotation {k}: {n:?}"
                );
            }
            assert!(
                n[5] > 0 && n[13] > 0,
                "noise {noise}: along the ridge: {n:?}"
            );
        }
    }

    /// A bar that runs off the map's bottom edge (rows 21–23 of 24, cols 14–15): a jaw
    /// along the rows would put a finger past the edge, where the bar goes on; across
    /// it both fingers land on the table.
    #[test]
    fn a_block_across_the_map_edge_goes_on_past_it() {
        let (rows, cols) = (24, 30);
        let d = boxes(rows, cols, &[(21..24, 14..16, 0.04)]);
        let p = ActionMaskParams {
            rotations: 4,
            fingers: Some(F),
            ..P
        };
        let m = ActionMask::new(&d, rows, cols, &p);
        assert!(m.allows(true, 0, 22, 14) && m.allows(true, 2, 22, 15));
        assert!(!m.allows(true, 1, 22, 14) && !m.allows(true, 3, 22, 15));
    }

    /// Each block with room for the fingers is one grasp region; a mask that fell back
    /// to the objects has none.
    #[test]
    fn grasp_regions_count_the_blocks_a_grasp_has_room_for() {
        let (rows, cols) = (30, 60);
        let p = ActionMaskParams {
            rotations: 4,
            fingers: Some(F),
            ..P
        };
        let one = boxes(rows, cols, &[(13..17, 10..14, 0.04)]);
        assert_eq!(ActionMask::new(&one, rows, cols, &p).grasp_regions(), 1);
        let two = boxes(
            rows,
            cols,
            &[(13..17, 10..14, 0.04), (13..17, 40..44, 0.04)],
        );
        assert_eq!(ActionMask::new(&two, rows, cols, &p).grasp_regions(), 2);
        let packed = vec![0.03f32; 12 * 12];
        assert_eq!(ActionMask::new(&packed, 12, 12, &p).grasp_regions(), 0);
    }

    /// No grasp with room for the fingers: the mask falls back to the object cells.
    #[test]
    fn tight_clutter_falls_back_to_the_objects() {
        let (rows, cols) = (12, 12);
        let d = vec![0.03f32; rows * cols];
        let p = ActionMaskParams {
            rotations: 4,
            fingers: Some(F),
            ..P
        };
        let m = ActionMask::new(&d, rows, cols, &p);
        assert_eq!(m.grasp_cells(), 4 * rows * cols);
        assert!(!m.push_only());
    }

    /// With `BlockedGrasps::Push` the same scene is push-only: the grasp cells stay
    /// (for grasp-only policies) but the target's max Q(s′) ignores them. A scene with
    /// one grasp that has room is not push-only.
    #[test]
    fn tight_clutter_is_push_only_when_blocked_grasps_push() {
        let (rows, cols) = (12, 12);
        let p = ActionMaskParams {
            rotations: 4,
            fingers: Some(F),
            blocked: BlockedGrasps::Push,
            push_edge: None,
            push_contact: None,
            enclosing: true,
            part_grasps: None,
            faces: None,
            ..P
        };
        let m = ActionMask::new(&vec![0.03f32; rows * cols], rows, cols, &p);
        assert!(m.push_only());
        assert_eq!(m.grasp_cells(), 4 * rows * cols);
        let n = 4 * rows * cols;
        let mut maps = QMaps {
            rotations: 4,
            rows,
            cols,
            push: vec![0.2; n],
            grasp: vec![0.9; n],
        };
        assert_eq!(maps.best_value(Some(&m)), 0.2);
        maps.push[5] = 0.4;
        assert_eq!(maps.best_value(Some(&m)), 0.4);
        // The 2 × 2 block alone, with fingers 4–6 cells out: room on the table.
        let (h, w) = (16, 16);
        let mut d = vec![0f32; h * w];
        for r in 7..9 {
            for c in 7..9 {
                d[r * w + c] = 0.03;
            }
        }
        assert!(!ActionMask::new(&d, h, w, &p).push_only());
    }

    /// A thin square ring (walls one cell wide, too thin for a grasp pixel inside an
    /// object): no grasp *on* it has room, but a grasp at its hollow centre encloses
    /// it between the open fingers, which land on the table outside. That grasp is
    /// allowed and the scene is not push-only; across a wall, where one finger would
    /// land on the far wall, it is not.
    #[test]
    fn a_hollow_object_is_grasped_across_its_middle() {
        let (rows, cols) = (20, 20);
        let mut d = vec![0f32; rows * cols];
        for r in 5..12 {
            for c in 5..12 {
                if r == 5 || r == 11 || c == 5 || c == 11 {
                    d[r * cols + c] = 0.03;
                }
            }
        }
        let p = ActionMaskParams {
            rotations: 4,
            grasp_inset_cells: 1,
            fingers: Some(F),
            blocked: BlockedGrasps::Push,
            ..P
        };
        let m = ActionMask::new(&d, rows, cols, &p);
        assert!(!m.push_only());
        let off = ActionMaskParams {
            enclosing: false,
            part_grasps: None,
            faces: None,
            ..p
        };
        assert!(ActionMask::new(&d, rows, cols, &off).push_only());
        // The centre (8, 8), jaws along x (rotation 0) and along y (rotation 1).
        assert!(m.allows(true, 0, 8, 8) && m.allows(true, 1, 8, 8));
        // On the left wall, jaws across it: the inner finger lands on the right wall.
        assert!(!m.allows(true, 0, 8, 5));
        // Far from the ring nothing encloses it; right of it, where the span meets
        // the right wall on one side of the grasp point only, nothing does either.
        assert!(!m.allows(true, 0, 18, 18));
        assert!(!m.allows(true, 0, 8, 14));
        // A solid 11 × 11 block, wider than the fingers open: nothing has room and the
        // scene is push-only.
        let solid: Vec<f32> = (0..rows * cols)
            .map(|i| {
                if (4..15).contains(&(i / cols)) && (4..15).contains(&(i % cols)) {
                    0.03
                } else {
                    0.0
                }
            })
            .collect();
        assert!(ActionMask::new(&solid, rows, cols, &p).push_only());
        // Two long blocks side by side, one cell apart: the gap has a block on both
        // sides, but the fingers would land on them; still push-only.
        let pair: Vec<f32> = (0..rows * cols)
            .map(|i| {
                let (r, c) = (i / cols, i % cols);
                let block = (4..9).contains(&c) || (10..15).contains(&c);
                if (2..18).contains(&r) && block {
                    0.03
                } else {
                    0.0
                }
            })
            .collect();
        assert!(ActionMask::new(&pair, rows, cols, &p).push_only());
    }

    /// A square ring 0.03 m high on a `rows × cols` table: bars 3 cells wide around a
    /// 12 × 4-cell hole (rows 3–20, cols 8–17).
    fn ring_map(rows: usize, cols: usize) -> Vec<f32> {
        let mut d = vec![0f32; rows * cols];
        for r in 3..21 {
            for c in 8..18 {
                if !(6..18).contains(&r) || !(11..15).contains(&c) {
                    d[r * cols + c] = 0.03;
                }
            }
        }
        d
    }

    /// A ring of bars 3 cells thick around a hole 4 cells wide (cols 8–17, rows 3–20):
    /// with a 1-cell margin no grasp has room, since a finger in the hole would touch
    /// the far bar; the part-grasp tier (no margin, no inset) allows a grasp at the
    /// bar's outer edge with one finger in the hole, and only while nothing else has
    /// room with the full margin.
    #[test]
    fn part_grasps_fit_a_finger_in_a_ring_when_nothing_else_has_room() {
        let (rows, cols) = (24, 34);
        let mut d = ring_map(rows, cols);
        let strict = ActionMaskParams {
            rotations: 4,
            fingers: Some(F.with_margin(1.0)),
            blocked: BlockedGrasps::Push,
            enclosing: false,
            ..P
        };
        assert!(ActionMask::new(&d, rows, cols, &strict).push_only());
        let parts = ActionMaskParams {
            part_grasps: Some(PartGrasps {
                margin_cells: 0.0,
                inset_cells: 0,
                max_angle_rad: 0.2,
                taller_step_m: None,
            }),
            ..strict
        };
        let m = ActionMask::new(&d, rows, cols, &parts);
        assert!(!m.push_only());
        // The left bar's outer edge, jaws along x: the inner finger lands at cols
        // 12–14, in the hole. One cell further in it would land on the right bar.
        assert!(m.allows(true, 0, 11, 8) && !m.allows(true, 0, 11, 9));
        // The hole in a depth shadow (unseen, NaN): what is there is unknown, and no
        // finger goes into it; a lone unseen cell on the table is a sampling gap.
        let mut shadowed = d.clone();
        for r in 6..18 {
            for c in 11..15 {
                shadowed[r * cols + c] = f32::NAN;
            }
        }
        shadowed[11 * cols + 3] = f32::NAN;
        assert!(ActionMask::new(&shadowed, rows, cols, &parts).push_only());
        let mut speckled = d.clone();
        speckled[11 * cols + 3] = f32::NAN;
        speckled[11 * cols + 13] = f32::NAN;
        assert!(ActionMask::new(&speckled, rows, cols, &parts).allows(true, 0, 11, 8));
        // A block with room for the fingers elsewhere: the strict mask has a grasp,
        // and the ring's part grasps are not allowed.
        for (r, c) in [(10, 28), (10, 29), (11, 28), (11, 29)] {
            d[r * cols + c] = 0.03;
        }
        let m = ActionMask::new(&d, rows, cols, &parts);
        assert!(m.allows(true, 0, 10, 28) && !m.allows(true, 0, 11, 8));
    }

    /// A part grasp's finger may come nearer than the full margin to the grasped part's
    /// own height, not to a taller neighbour.
    #[test]
    fn part_grasps_keep_the_full_margin_from_a_taller_neighbour() {
        let (rows, cols) = (24, 34);
        // The ring of the test above, and a wall along the map's left edge (cols 0–1)
        // that neither it nor the ring leave strict room beside.
        let scene = |wall: f32| {
            let mut d = ring_map(rows, cols);
            for r in 0..rows {
                for c in 0..2 {
                    d[r * cols + c] = wall;
                }
            }
            d
        };
        let parts = |taller_step_m| ActionMaskParams {
            rotations: 4,
            fingers: Some(F.with_margin(1.0)),
            blocked: BlockedGrasps::Push,
            enclosing: false,
            part_grasps: Some(PartGrasps {
                margin_cells: 0.0,
                inset_cells: 0,
                max_angle_rad: 0.2,
                taller_step_m,
            }),
            ..P
        };
        // The left bar's outer edge, jaws along x: the outer finger lands at cols 2–4,
        // the wall within the full margin (cols 1–5) but outside the small one.
        let allows = |wall: f32, step: Option<f32>| {
            ActionMask::new(&scene(wall), rows, cols, &parts(step)).allows(true, 0, 11, 8)
        };
        assert!(allows(0.05, None), "without the rule");
        assert!(!allows(0.05, Some(0.01)), "a wall 2 cm above the bar");
        assert!(allows(0.035, Some(0.01)), "a wall 5 mm above the bar");
    }

    /// With the face check a packed 2 × 2 group of cubes laid square keeps the grasps
    /// square to its faces and loses those at 45°; a round block keeps every angle.
    #[test]
    fn the_face_check_masks_diagonal_grasps_of_square_blocks_only() {
        let (rows, cols) = (40, 40);
        let group: Vec<f32> = (0..rows * cols)
            .map(|i| {
                let (r, c) = (i / cols, i % cols);
                if (12..28).contains(&r) && (12..28).contains(&c) {
                    0.05
                } else {
                    0.0
                }
            })
            .collect();
        let disc: Vec<f32> = (0..rows * cols)
            .map(|i| {
                let (y, x) = ((i / cols) as f32 - 20.0, (i % cols) as f32 - 20.0);
                if x.hypot(y) < 9.0 { 0.05 } else { 0.0 }
            })
            .collect();
        let p = ActionMaskParams {
            rotations: 8,
            faces: Some(FaceCheck {
                max_angle_rad: 30f32.to_radians(),
                min_coherence: 0.5,
                window_cells: 15,
                edge_step_m: 0.005,
            }),
            ..P
        };
        let m = ActionMask::new(&group, rows, cols, &p);
        // The centre of the top-left cube, rotations of 45°.
        for k in 0..8 {
            assert_eq!(m.allows(true, k, 16, 16), k % 2 == 0, "rotation {k}");
        }
        let m = ActionMask::new(&disc, rows, cols, &p);
        assert!((0..8).all(|k| m.allows(true, k, 20, 20)));
        // Off, every angle on the group.
        let m = ActionMask::new(&group, rows, cols, &ActionMaskParams { faces: None, ..p });
        assert!((0..8).all(|k| m.allows(true, k, 16, 16)));
    }

    /// The masked argmax skips a larger Q on the empty table, at every rotation.
    #[test]
    fn best_honours_the_mask() {
        let (r, h, w) = (2, 10, 12);
        let mut grasp = vec![0.0; r * h * w];
        grasp[(h + 1) * w + 1] = 5.0; // rotation 1, empty table
        grasp[(h + 5) * w + 7] = 1.0; // rotation 1, on the block
        let maps = QMaps {
            rotations: r,
            rows: h,
            cols: w,
            push: vec![0.0; r * h * w],
            grasp,
        };
        let m = ActionMask::new(&block(), h, w, &P);
        assert_eq!(maps.best(true, None), (5.0, 1, 1, 1));
        assert_eq!(maps.best(true, Some(&m)), (1.0, 1, 5, 7));
        assert_eq!(maps.best_value(Some(&m)), 1.0);
        assert_eq!(maps.best_value(None), 5.0);
    }

    /// No push ends inside the map (a push longer than the map): the push mask falls
    /// back to every pixel, and the greedy action is the best allowed grasp however
    /// high the pushes' values are.
    #[test]
    fn a_primitive_the_mask_allows_nowhere_does_not_compete() {
        let (r, h, w) = (2, 10, 12);
        let mut grasp = vec![0.0; r * h * w];
        grasp[(h + 5) * w + 7] = 1.0; // rotation 1, on the block
        let maps = QMaps {
            rotations: r,
            rows: h,
            cols: w,
            push: vec![9.0; r * h * w],
            grasp,
        };
        let long = ActionMaskParams {
            push_edge: Some(PushEdge {
                length_cells: 20.0,
                margin_cells: 1.0,
                chain: None,
            }),
            ..P
        };
        let m = ActionMask::new(&block(), h, w, &long);
        assert_eq!(m.push_cells(), 0);
        assert!(
            m.allows(false, 0, 0, 0),
            "the push mask falls back to the map"
        );
        assert_eq!(maps.best_action(Some(&m)), (true, (1.0, 1, 5, 7)));
        assert_eq!(maps.best_value(Some(&m)), 1.0);
        // With pushes allowed near the block, the higher push wins as before.
        let m = ActionMask::new(&block(), h, w, &P);
        assert!(!maps.best_action(Some(&m)).0);
        assert_eq!(maps.best_value(Some(&m)), 9.0);
    }

    /// A per-rotation grasp mask: the larger Q at rotation 0 is not allowed there.
    #[test]
    fn best_honours_a_per_rotation_mask() {
        let (h, w) = (24, 30);
        let mut d = vec![0f32; h * w];
        for r in 6..18 {
            for c in 14..16 {
                d[r * w + c] = 0.04;
            }
        }
        let p = ActionMaskParams {
            rotations: 4,
            fingers: Some(F),
            ..P
        };
        let m = ActionMask::new(&d, h, w, &p);
        let mut grasp = vec![0.0; 4 * h * w];
        grasp[(12 * w + 14) + h * w] = 3.0; // rotation 1: along the bar
        grasp[12 * w + 14] = 1.0; // rotation 0: across it
        let maps = QMaps {
            rotations: 4,
            rows: h,
            cols: w,
            push: vec![0.0; 4 * h * w],
            grasp,
        };
        assert_eq!(maps.best(true, Some(&m)), (1.0, 0, 12, 14));
    }
}
