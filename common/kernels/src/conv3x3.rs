//! A 3×3, stride-1, zero-padded convolution as nine shifted matmuls, without a patch
//! matrix: the dense layers' second convolution.
//!
//! Each image is copied once into a zero-bordered plane per channel, (H+2)×(W+2). On
//! that grid the input seen by kernel tap (ky, kx) at output position q is the plane
//! shifted by a constant offset, so each tap is one matmul of the weight's tap slice
//! (O×C) with a shifted view of the padded input (C × H·(W+2)) into an output that
//! also has the two border columns (their values are dropped). Backward the same
//! views give the weight gradient, and the input gradient is nine accumulations into
//! shifted windows of a padded gradient plane. The patch-matrix form
//! ([`super::conv_nchw`]) writes and reads nine copies of the input instead, which cost
//! DenseNet-121's train step about a tenth of its time.

use super::op_threads::for_each_part;
use super::sgemm::{MatRef, sgemm_rows};
use candle_core::{Result, bail};
use std::ops::Range;

/// The geometry of one convolution: C input channels, O outputs, H×W images.
#[derive(Debug, Clone, Copy)]
pub struct Conv3x3 {
    pub c: usize,
    pub o: usize,
    pub h: usize,
    pub w: usize,
}

impl Conv3x3 {
    /// Width of the padded grid.
    fn wp(&self) -> usize {
        self.w + 2
    }

    /// Elements of one padded channel plane.
    fn plane(&self) -> usize {
        (self.h + 2) * self.wp()
    }

    /// Outputs computed per channel: the H interior rows of the padded grid.
    fn span(&self) -> usize {
        self.h * self.wp()
    }

    /// Length of a padded image buffer: the planes and one guard element each side.
    fn padded_len(&self) -> usize {
        self.c * self.plane() + 2
    }

    /// Offset into a padded buffer of tap `t` (ky·3 + kx) for output position 0.
    fn tap_offset(&self, t: usize) -> usize {
        let (ky, kx) = (t / 3, t % 3);
        // Guard (1) + first interior row (wp) + (ky − 1)·wp + (kx − 1).
        ky * self.wp() + kx
    }

    /// Image `x` (C, H, W) into the padded buffer `p` (borders and guards zero).
    fn pad(&self, x: &[f32], p: &mut [f32]) {
        p.fill(0.0);
        let (h, w, wp) = (self.h, self.w, self.wp());
        for ch in 0..self.c {
            for i in 0..h {
                let at = 1 + ch * self.plane() + (i + 1) * wp + 1;
                p[at..at + w].copy_from_slice(&x[(ch * h + i) * w..][..w]);
            }
        }
    }

    /// Tap `t` of the (O, C, 3, 3) weight as an O×C matrix.
    fn tap<'a>(&self, wt: &'a [f32], t: usize) -> MatRef<'a> {
        MatRef {
            data: &wt[t..],
            rows: self.o,
            cols: self.c,
            row_stride: self.c * 9,
            col_stride: 9,
        }
    }

    /// The padded input seen by tap `t`: C × span, rows a plane apart.
    fn shifted<'a>(&self, p: &'a [f32], t: usize) -> MatRef<'a> {
        MatRef {
            data: &p[self.tap_offset(t)..],
            rows: self.c,
            cols: self.span(),
            row_stride: self.plane(),
            col_stride: 1,
        }
    }

    fn check(&self, what: &str, got: usize, want: usize) -> Result<()> {
        if got != want {
            bail!("conv3x3: {got} {what} elements for {self:?}, expected {want}")
        }
        Ok(())
    }

    /// The padded input seen by tap `t`, output columns `cols` only.
    fn shifted_cols<'a>(&self, p: &'a [f32], t: usize, cols: Range<usize>) -> MatRef<'a> {
        MatRef {
            data: &p[self.tap_offset(t) + cols.start..],
            cols: cols.len(),
            ..self.shifted(p, t)
        }
    }

    /// y (O, H, W) = the convolution of one image x (C, H, W) with `wt` (O, C, 3,
    /// 3), the output positions split over `threads` threads.
    pub fn forward_image(
        &self,
        threads: usize,
        x: &[f32],
        wt: &[f32],
        y: &mut [f32],
    ) -> Result<()> {
        let (h, w, wp) = (self.h, self.w, self.wp());
        self.check("input", x.len(), self.c * h * w)?;
        self.check("weight", wt.len(), self.o * self.c * 9)?;
        self.check("output", y.len(), self.o * h * w)?;
        let mut p = vec![0f32; self.padded_len()];
        self.pad(x, &mut p);
        let parts = for_each_part(threads, self.span(), &mut [], 0, |cols, _| {
            let mut out = vec![0f32; self.o * cols.len()];
            for t in 0..9 {
                let a = self.tap(wt, t);
                let b = self.shifted_cols(&p, t, cols.clone());
                sgemm_rows(&mut out, cols.len(), t > 0, a, b)?;
            }
            Ok((cols, out))
        })?;
        // Output pixel (i, j) is column i·wp + j + 1 of the padded grid's rows.
        for (cols, out) in parts {
            let width = cols.len();
            for i in 0..h {
                let (lo, hi) = ((i * wp + 1).max(cols.start), (i * wp + 1 + w).min(cols.end));
                if lo >= hi {
                    continue;
                }
                let j0 = lo - (i * wp + 1);
                for oc in 0..self.o {
                    let src = &out[oc * width + lo - cols.start..][..hi - lo];
                    y[(oc * h + i) * w + j0..][..hi - lo].copy_from_slice(src);
                }
            }
        }
        Ok(())
    }

    /// Backward of [`Conv3x3::forward_image`] for its output gradient `dy`, on
    /// `threads` threads: adds the weight gradient into `dw` (O, C, 3, 3), split by
    /// kernel taps, and writes the input gradient into `dx`, split by input channels
    /// (each part with its own padded planes).
    pub fn backward_image(
        &self,
        threads: usize,
        x: &[f32],
        wt: &[f32],
        dy: &[f32],
        dw: &mut [f32],
        dx: &mut [f32],
    ) -> Result<()> {
        let (h, w, wp, span) = (self.h, self.w, self.wp(), self.span());
        self.check("input", x.len(), self.c * h * w)?;
        self.check("weight", wt.len(), self.o * self.c * 9)?;
        self.check("output gradient", dy.len(), self.o * h * w)?;
        self.check("weight gradient", dw.len(), wt.len())?;
        self.check("input gradient", dx.len(), x.len())?;
        let mut p = vec![0f32; self.padded_len()];
        self.pad(x, &mut p);
        // dy on the padded grid's interior rows, zero in the border columns.
        let mut g = vec![0f32; self.o * span];
        for (dst, src) in g.chunks_exact_mut(wp).zip(dy.chunks_exact(w)) {
            dst[1..1 + w].copy_from_slice(src);
        }
        let gm = MatRef::rows(&g, self.o, span);
        // dW_t = dY · (shifted input)ᵀ, an O×C block per tap.
        let oc = self.o * self.c;
        let mut dtap = vec![0f32; 9 * oc];
        for_each_part(threads, 9, &mut dtap, oc, |taps, d| {
            for (i, t) in taps.enumerate() {
                sgemm_rows(
                    &mut d[i * oc..][..oc],
                    self.c,
                    false,
                    gm,
                    self.shifted(&p, t).t(),
                )?;
            }
            Ok(())
        })?;
        for (t, d) in dtap.chunks_exact(oc).enumerate() {
            for (i, v) in d.iter().enumerate() {
                dw[i * 9 + t] += v;
            }
        }
        // dP[shifted window] += W_tᵀ · dY, for a range of input channels per part.
        for_each_part(threads, self.c, dx, h * w, |chans, dxs| {
            let sub = Self {
                c: chans.len(),
                ..*self
            };
            let mut dp = vec![0f32; sub.padded_len()];
            for t in 0..9 {
                let wt_t = MatRef {
                    data: &wt[chans.start * 9 + t..],
                    ..self.tap(wt, t).t()
                };
                let wt_t = MatRef {
                    rows: chans.len(),
                    ..wt_t
                };
                sgemm_rows(&mut dp[sub.tap_offset(t)..], sub.plane(), true, wt_t, gm)?;
            }
            for ch in 0..sub.c {
                for i in 0..h {
                    let at = 1 + ch * sub.plane() + (i + 1) * wp + 1;
                    dxs[(ch * h + i) * w..][..w].copy_from_slice(&dp[at..at + w]);
                }
            }
            Ok(())
        })?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conv_nchw::ConvNchw;

    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len)
            .map(|i| ((i as u32).wrapping_mul(2_654_435_761) ^ seed) as f32 / u32::MAX as f32 - 0.5)
            .collect()
    }

    /// Same outputs and gradients as the patch-matrix convolution, on square and
    /// non-square images, one and several images, on 1, 2 and 3 threads.
    #[test]
    fn matches_the_patch_matrix_convolution() {
        for (n, c, o, h, w) in [(1, 5, 3, 7, 7), (2, 4, 6, 5, 9), (1, 16, 8, 3, 3)] {
            let conv = Conv3x3 { c, o, h, w };
            let reference = ConvNchw::new((n, c, h, w), o, 3, 1, 1).unwrap();
            let x = values(n * c * h * w, 1);
            let wt = values(o * c * 9, 2);
            let dy = values(n * o * h * w, 3);
            let mut want_y = vec![0f32; n * o * h * w];
            reference.forward_into(&x, &wt, 0..c, &mut want_y).unwrap();
            let (mut want_dw, mut want_dx) = (vec![0f32; wt.len()], vec![0f32; x.len()]);
            reference
                .backward_into(&x, &wt, &dy, 0..c, &mut want_dw, &mut want_dx)
                .unwrap();
            for threads in [1, 2, 3] {
                let (chw, ohw) = (c * h * w, o * h * w);
                let mut y = vec![0f32; want_y.len()];
                let (mut dw, mut dx) = (vec![0f32; wt.len()], vec![0f32; x.len()]);
                for b in 0..n {
                    let (xb, dyb) = (&x[b * chw..][..chw], &dy[b * ohw..][..ohw]);
                    let yb = &mut y[b * ohw..][..ohw];
                    conv.forward_image(threads, xb, &wt, yb).unwrap();
                    let dxb = &mut dx[b * chw..][..chw];
                    conv.backward_image(threads, xb, &wt, dyb, &mut dw, dxb)
                        .unwrap();
                }
                for (got, want, what) in [
                    (&y, &want_y, "y"),
                    (&dw, &want_dw, "dw"),
                    (&dx, &want_dx, "dx"),
                ] {
                    let e = got
                        .iter()
                        .zip(want.iter())
                        .map(|(a, b)| (a - b).abs())
                        .fold(0f32, f32::max);
                    assert!(
                        e < 1e-4,
                        "{what} off by {e}, {threads} threads, {:?}",
                        (n, c, o, h, w)
                    );
                }
            }
        }
    }

    #[test]
    fn wrong_sizes_are_errors() {
        let conv = Conv3x3 {
            c: 2,
            o: 3,
            h: 4,
            w: 4,
        };
        let mut y = vec![0f32; 3 * 16];
        assert!(
            conv.forward_image(1, &[0.0; 31], &[0.0; 54], &mut y)
                .is_err()
        );
        assert!(
            conv.forward_image(1, &[0.0; 32], &[0.0; 53], &mut y)
                .is_err()
        );
        assert!(
            conv.forward_image(2, &[0.0; 32], &[0.0; 54], &mut y)
                .is_ok()
        );
        let (mut dw, mut dx) = (vec![0f32; 54], vec![0f32; 32]);
        assert!(
            conv.backward_image(1, &[0.0; 32], &[0.0; 54], &y[1..], &mut dw, &mut dx)
                .is_err()
        );
    }
}
