//! Rotation of the network input and output by precomputed gather indices, replacing
//! the reference's `affine_grid` + `grid_sample` (docs/reference.md §6), which candle lacks.
//!
//! Conventions (docs/reference.md §6): coordinates are normalised with `align_corners = False`
//! (x = column, y = row); output pixel p of the rotated input samples the input at
//! R(θ)·p with nearest sampling and zero fill, R(θ) = [[cos θ, −sin θ], [sin θ, cos θ]].
//! So "to the right" in the rotated image is direction (cos θ, sin θ) in the heightmap:
//! the push direction. The head output is mapped back with R(−θ), again nearest, then
//! upsampled bilinearly and cropped back onto the heightmap.

/// Where a padded, rotated input pixel takes its value from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// This heightmap cell (row-major index).
    Cell(u32),
    /// The zero padding around the heightmap (the normalised value of a zero input).
    Pad,
    /// Outside the rotated image: zero (grid_sample's zero fill).
    Outside,
}

/// One of four bilinear taps of an output pixel: a cell of the rotated head output (or
/// `None` for the zero fill) and its weight.
pub type Tap = (Option<u32>, f32);

/// All index tables for one heightmap size, input scale, padded side and network stride.
#[derive(Debug, Clone)]
pub struct RotationTables {
    pub rotations: usize,
    pub rows: usize,
    pub cols: usize,
    /// Side of the padded network input.
    pub side: usize,
    /// Side of the head's output grid (side / stride).
    pub grid: usize,
    /// Per rotation: `side × side` input sources.
    input: Vec<Vec<Source>>,
    /// Per rotation: `grid × grid` cells of the rotated output that each upright cell
    /// reads (None = zero fill).
    back: Vec<Vec<Option<u32>>>,
    /// Per heightmap pixel: four bilinear taps into the upright grid.
    bilinear: Vec<[(u32, f32); 4]>,
}

/// grid_sample's pixel ↔ normalised maps (align_corners = False).
fn to_norm(i: usize, n: usize) -> f64 {
    (2 * i + 1) as f64 / n as f64 - 1.0
}
fn from_norm(v: f64, n: usize) -> f64 {
    ((v + 1.0) * n as f64 - 1.0) / 2.0
}

/// Nearest pixel of normalised (x, y) in an n×n image, if inside. Rounds half to even
/// as PyTorch's `nearbyint`.
fn nearest(x: f64, y: f64, n: usize) -> Option<(usize, usize)> {
    let (c, r) = (
        from_norm(x, n).round_ties_even(),
        from_norm(y, n).round_ties_even(),
    );
    if c < 0.0 || r < 0.0 || c >= n as f64 || r >= n as f64 {
        None
    } else {
        Some((r as usize, c as usize))
    }
}

impl RotationTables {
    /// `scale`: nearest resampling of the heightmap before padding (reference: 2, the
    /// compact network 0.5); `stride`: the trunk's output stride. The padded side is the
    /// smallest multiple of `stride` that covers the diagonal of the scaled heightmap
    /// (reference: 640).
    pub fn new(rows: usize, cols: usize, scale: f64, stride: usize, rotations: usize) -> Self {
        Self::with_output_stride(rows, cols, scale, stride, stride, rotations)
    }

    /// As [`RotationTables::new`] for a head whose output has stride `out_stride`
    /// (dividing `stride`, the trunk's, which still fixes the padded side).
    pub fn with_output_stride(
        rows: usize,
        cols: usize,
        scale: f64,
        stride: usize,
        out_stride: usize,
        rotations: usize,
    ) -> Self {
        debug_assert!(out_stride > 0 && stride.is_multiple_of(out_stride));
        let (sr, sc) = (
            (rows as f64 * scale).round() as usize,
            (cols as f64 * scale).round() as usize,
        );
        let diag = ((sr * sr + sc * sc) as f64).sqrt();
        let side = (diag / stride as f64).ceil() as usize * stride;
        let grid = side / out_stride;
        let (pad_r, pad_c) = ((side - sr) / 2, (side - sc) / 2);
        let mut input = Vec::with_capacity(rotations);
        let mut back = Vec::with_capacity(rotations);
        for k in 0..rotations {
            let th = k as f64 * std::f64::consts::TAU / rotations as f64;
            let (s, c) = th.sin_cos();
            let mut src = Vec::with_capacity(side * side);
            for r in 0..side {
                for q in 0..side {
                    let (x, y) = (to_norm(q, side), to_norm(r, side));
                    let v = match nearest(c * x - s * y, s * x + c * y, side) {
                        None => Source::Outside,
                        Some((pr, pc)) => {
                            let (hr, hc) = (pr as i64 - pad_r as i64, pc as i64 - pad_c as i64);
                            if hr < 0 || hc < 0 || hr >= sr as i64 || hc >= sc as i64 {
                                Source::Pad
                            } else {
                                // Nearest: the heightmap cell under the scaled pixel's centre.
                                let near = |p: i64, n: usize| {
                                    (((p as f64 + 0.5) / scale) as usize).min(n - 1)
                                };
                                let (hr, hc) = (near(hr, rows), near(hc, cols));
                                Source::Cell((hr * cols + hc) as u32)
                            }
                        }
                    };
                    src.push(v);
                }
            }
            input.push(src);
            let mut b = Vec::with_capacity(grid * grid);
            for r in 0..grid {
                for q in 0..grid {
                    let (x, y) = (to_norm(q, grid), to_norm(r, grid));
                    b.push(
                        nearest(c * x + s * y, -s * x + c * y, grid)
                            .map(|(pr, pc)| (pr * grid + pc) as u32),
                    );
                }
            }
            back.push(b);
        }
        // Bilinear ×(stride/scale) upsampling (align_corners = False), then the crop that
        // puts heightmap pixel (r, c) at (r + crop_r, c + crop_c) of the upsampled map.
        let factor = out_stride as f64 / scale;
        let (crop_r, crop_c) = (pad_r as f64 / scale, pad_c as f64 / scale);
        let axis = |u: f64| -> (usize, usize, f32) {
            let src = ((u + 0.5) / factor - 0.5).max(0.0);
            let i0 = (src.floor() as usize).min(grid - 1);
            let i1 = (i0 + 1).min(grid - 1);
            (i0, i1, (src - i0 as f64).clamp(0.0, 1.0) as f32)
        };
        let mut bilinear = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            let (r0, r1, lr) = axis(r as f64 + crop_r);
            for q in 0..cols {
                let (c0, c1, lc) = axis(q as f64 + crop_c);
                let cell = |a: usize, b: usize| (a * grid + b) as u32;
                bilinear.push([
                    (cell(r0, c0), (1.0 - lr) * (1.0 - lc)),
                    (cell(r0, c1), (1.0 - lr) * lc),
                    (cell(r1, c0), lr * (1.0 - lc)),
                    (cell(r1, c1), lr * lc),
                ]);
            }
        }
        Self {
            rotations,
            rows,
            cols,
            side,
            grid,
            input,
            back,
            bilinear,
        }
    }

    /// Builds the rotated, padded input of one channel-planar image: `planes` holds
    /// `channels` planes of `rows × cols`; `pad[c]` is channel c's value for padding.
    pub fn rotate_input(
        &self,
        planes: &[f32],
        channels: usize,
        pad: &[f32],
        k: usize,
        out: &mut Vec<f32>,
    ) {
        let n = self.rows * self.cols;
        debug_assert_eq!(planes.len(), channels * n);
        for ch in 0..channels {
            let plane = &planes[ch * n..(ch + 1) * n];
            out.extend(self.input[k].iter().map(|s| match *s {
                Source::Cell(i) => plane[i as usize],
                Source::Pad => pad[ch],
                Source::Outside => 0.0,
            }));
        }
    }

    /// The four taps of heightmap pixel (row, col) in the *rotated* output grid of
    /// rotation k: the pixel's value is Σ weight · rotated[cell].
    pub fn taps(&self, k: usize, row: usize, col: usize) -> [Tap; 4] {
        let b = &self.bilinear[row * self.cols + col];
        b.map(|(cell, w)| (self.back[k][cell as usize], w))
    }

    /// Maps one rotated `grid × grid` head output back onto the heightmap
    /// (`rows × cols`, appended to `out`).
    pub fn output_to_heightmap(&self, rotated: &[f32], k: usize, out: &mut Vec<f32>) {
        let upright: Vec<f32> = self.back[k]
            .iter()
            .map(|c| c.map_or(0.0, |i| rotated[i as usize]))
            .collect();
        out.extend(
            self.bilinear
                .iter()
                .map(|t| t.iter().map(|&(c, w)| w * upright[c as usize]).sum::<f32>()),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_geometry() {
        let t = RotationTables::new(224, 224, 2.0, 32, 16);
        assert_eq!(t.side, 640);
        assert_eq!(t.grid, 20);
        let c = RotationTables::new(224, 224, 0.5, 8, 16);
        assert_eq!(c.side, 160);
        assert_eq!(c.grid, 20);
        // The fine head: the trunk still fixes the side, the head's stride the grid.
        let f = RotationTables::with_output_stride(224, 224, 0.5, 8, 2, 16);
        assert_eq!(f.side, 160);
        assert_eq!(f.grid, 80);
    }

    /// A bright cell at distance d along (cos θ, sin θ) from the centre appears to the
    /// right of the centre in the rotated input: "right" is the push direction.
    #[test]
    fn rotated_right_is_the_push_direction() {
        let n = 64;
        let t = RotationTables::new(n, n, 1.0, 8, 16);
        for k in [0usize, 2, 4, 5, 8, 12] {
            let th = k as f64 * std::f64::consts::TAU / 16.0;
            let d = 20.0;
            let (r, c) = (
                (n as f64 / 2.0 - 0.5 + d * th.sin()).round() as usize,
                (n as f64 / 2.0 - 0.5 + d * th.cos()).round() as usize,
            );
            let mut img = vec![0.0f32; n * n];
            img[r * n + c] = 1.0;
            let mut out = vec![];
            t.rotate_input(&img, 1, &[0.0], k, &mut out);
            let (best, _) = out
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .unwrap();
            let (br, bc) = (best / t.side, best % t.side);
            let centre = t.side as f64 / 2.0 - 0.5;
            assert!((br as f64 - centre).abs() <= 1.5, "k={k}: row {br}");
            assert!((bc as f64 - centre - d).abs() <= 1.5, "k={k}: col {bc}");
        }
    }

    /// Rotating a map forward and mapping it back returns it (nearest sampling loses
    /// only a few cells at the borders of cells), and the taps agree with the full map.
    #[test]
    fn output_round_trip() {
        let t = RotationTables::new(40, 40, 1.0, 1, 16);
        let n = 40;
        // A smooth field on the heightmap.
        let field: Vec<f32> = (0..n * n)
            .map(|i| ((i / n) as f32 * 0.1).sin() + ((i % n) as f32 * 0.07).cos())
            .collect();
        for k in 0..16 {
            // Rotate it as the network input; with stride 1 the grid is the input.
            let mut rotated = vec![];
            t.rotate_input(&field, 1, &[0.0], k, &mut rotated);
            let mut back = vec![];
            t.output_to_heightmap(&rotated, k, &mut back);
            let mut bad = 0;
            for r in 0..n {
                for c in 0..n {
                    let want = field[r * n + c];
                    if (back[r * n + c] - want).abs() > 0.25 {
                        bad += 1;
                    }
                }
            }
            assert!(bad <= n * n / 50, "k={k}: {bad} cells off");
            // Taps reproduce the mapped-back value.
            for &(r, c) in &[(0usize, 0usize), (13, 27), (39, 39)] {
                let v: f32 = t
                    .taps(k, r, c)
                    .iter()
                    .map(|&(cell, w)| cell.map_or(0.0, |i| w * rotated[i as usize]))
                    .sum();
                assert!((v - back[r * n + c]).abs() < 1e-5);
            }
        }
    }
}
