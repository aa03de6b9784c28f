//! The orientation of the block faces around each heightmap cell, for the action
//! mask's face check ([`crate::action_mask`]): a parallel-jaw grasp closed at 45° to a
//! block's faces meets its vertical edges, not its faces, and holds only if the block
//! can turn square to the jaws, which a touching neighbour prevents (test
//! `diagonal_grasps_of_packed_cubes` in armada-envs).
//!
//! Edge cells are those whose Sobel height step (of the heights blurred over 5 × 5
//! cells) is above a threshold; the direction φ of each edge's height gradient is a face
//! normal, weighted by the gradient's size. Box faces come in pairs at right
//! angles, so the normals agree modulo 90°: the window's mean of (cos 4φ, sin 4φ)
//! gives the faces' orientation (its angle / 4) and how much the edges agree on it
//! (its length, the *coherence*: 1 for one box or a packed group laid square, near 0
//! for a cylinder, whose normals point every way).

use crate::box_filter::box_sum;

/// Side of the blur before the gradients (cells).
const BLUR: usize = 5;

/// Face orientation and coherence per cell (`rows × cols`).
#[derive(Debug, Clone, PartialEq)]
pub struct FaceOrientation {
    /// Angle of the faces' normals modulo 90° (radians, in (−π/4, π/4]), in the
    /// heightmap's (x = column, y = row) frame.
    pub angle: Vec<f32>,
    /// Agreement of the window's edge normals on that angle, 0–1 (0 where the window
    /// holds less edge than one full step edge along its side).
    pub coherence: Vec<f32>,
}

impl FaceOrientation {
    /// The orientation of `height(row, col)` (metres; 0 outside the map) over a
    /// `window × window` box around each cell; cells with a height step above
    /// `edge_step_m` count as edges.
    pub fn new(
        height: &impl Fn(i64, i64) -> f32,
        rows: usize,
        cols: usize,
        window: usize,
        edge_step_m: f32,
    ) -> Self {
        let n = rows * cols;
        // Heights blurred over 5 × 5 cells first: the gradient of a raw step edge that is
        // not square to the grid is a staircase of 0° and 45° normals.
        let raw: Vec<f32> = (0..n)
            .map(|i| height((i / cols) as i64, (i % cols) as i64))
            .collect();
        let blurred: Vec<f32> = box_sum(&raw, rows, cols, BLUR)
            .iter()
            .map(|v| v / (BLUR * BLUR) as f32)
            .collect();
        let h = |r: i64, c: i64| -> f32 {
            if r < 0 || c < 0 || r >= rows as i64 || c >= cols as i64 {
                0.0
            } else {
                blurred[r as usize * cols + c as usize]
            }
        };
        // A step of height H blurred over BLUR cells reads 2H / BLUR in the Sobel below.
        let threshold = 2.0 * edge_step_m / BLUR as f32;
        let (mut cos4, mut sin4, mut weight) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
        for r in 0..rows as i64 {
            for c in 0..cols as i64 {
                let g = |dr: i64, dc: i64| h(r + dr, c + dc);
                let gx =
                    (g(-1, 1) + 2.0 * g(0, 1) + g(1, 1) - g(-1, -1) - 2.0 * g(0, -1) - g(1, -1))
                        / 4.0;
                let gy =
                    (g(1, -1) + 2.0 * g(1, 0) + g(1, 1) - g(-1, -1) - 2.0 * g(-1, 0) - g(-1, 1))
                        / 4.0;
                let m = gx.hypot(gy);
                if m > threshold {
                    let i = r as usize * cols + c as usize;
                    let phi = 4.0 * gy.atan2(gx);
                    (cos4[i], sin4[i], weight[i]) = (m * phi.cos(), m * phi.sin(), m);
                }
            }
        }
        let window = window.max(1) | 1;
        let (cs, ss, ws) = (
            box_sum(&cos4, rows, cols, window),
            box_sum(&sin4, rows, cols, window),
            box_sum(&weight, rows, cols, window),
        );
        // At least one window side of a full step edge.
        let min_weight = window as f32 * BLUR as f32 * threshold;
        let angle = (0..n).map(|i| ss[i].atan2(cs[i]) / 4.0).collect();
        let coherence = (0..n)
            .map(|i| {
                if ws[i] < min_weight {
                    0.0
                } else {
                    (cs[i].hypot(ss[i]) / ws[i]).min(1.0)
                }
            })
            .collect();
        Self { angle, coherence }
    }

    /// The angle between a jaw axis at `theta` (radians, same frame) and the nearest
    /// face normal at cell `i`, in [0, π/4].
    pub fn jaw_offset(&self, i: usize, theta: f32) -> f32 {
        let quarter = std::f32::consts::FRAC_PI_2;
        let d = theta - self.angle[i];
        (d - quarter * (d / quarter).round()).abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::PI;

    /// A `size`-cell square block 0.03 m high, turned by `turn` about the centre of a
    /// 40 × 40 map.
    fn square(turn: f32, size: f32) -> impl Fn(i64, i64) -> f32 {
        let (s, c) = turn.sin_cos();
        move |r, col| {
            let (x, y) = (col as f32 - 20.0, r as f32 - 20.0);
            let (u, v) = (x * c + y * s, -x * s + y * c);
            if u.abs() < size / 2.0 && v.abs() < size / 2.0 {
                0.03
            } else {
                0.0
            }
        }
    }

    #[test]
    fn a_square_block_reads_its_turn_and_a_disc_reads_no_orientation() {
        for turn_deg in [0.0f32, 10.0, 20.0, 30.0, 40.0] {
            let turn = turn_deg.to_radians();
            let f = FaceOrientation::new(&square(turn, 16.0), 40, 40, 25, 0.005);
            let i = 20 * 40 + 20;
            assert!(
                f.coherence[i] > 0.55,
                "{turn_deg}°: coherence {}",
                f.coherence[i]
            );
            assert!(
                f.jaw_offset(i, turn) < 4f32.to_radians(),
                "{turn_deg}°: read {}°",
                f.angle[i].to_degrees()
            );
            // Jaws at 45° to the faces are the farthest from them; at 90° square again.
            assert!(f.jaw_offset(i, turn + PI / 4.0) > 41f32.to_radians());
            assert!(f.jaw_offset(i, turn + PI / 2.0) < 4f32.to_radians());
        }
        let disc = |r: i64, c: i64| {
            let (x, y) = (c as f32 - 20.0, r as f32 - 20.0);
            if x.hypot(y) < 9.0 { 0.03 } else { 0.0 }
        };
        let f = FaceOrientation::new(&disc, 40, 40, 25, 0.005);
        assert!(
            f.coherence[20 * 40 + 20] < 0.3,
            "disc: {}",
            f.coherence[20 * 40 + 20]
        );
        // A flat table has no edges at all.
        let f = FaceOrientation::new(&|_, _| 0.0, 40, 40, 25, 0.005);
        assert!(f.coherence.iter().all(|&c| c == 0.0));
    }
}
