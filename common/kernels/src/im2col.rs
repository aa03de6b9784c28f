//! Patch matrices of convolutions as candle custom ops, so that a convolution is one
//! matmul forward and two matmuls plus one scatter (col2im) backward.
//!
//! candle 0.11's CPU `conv2d` runs its generic kernels slowly and differentiates
//! through `conv_transpose2d`, which is slower still for strides above 1
//! (`armada bench sac`: NatureCNN updates were 13× slower than
//! PyTorch). Building the patch matrix from `narrow`/`stack` instead is correct but
//! its backward pads every tap back to the full input size. These ops copy each patch
//! entry once and, backward, add each back once. CPU and f32 only: callers fall back
//! to candle's convolution elsewhere.
//!
//! - [`im2col_nchw`]: (N, C, H, W) → (N, C·k·k, H_out·W_out), rows in (c, ky, kx) order
//!   (the layout of a `(C_out, C, k, k)` weight), zero padding, any stride.
//! - [`im2col_nhwc`]: (B, H, W, C) → (B·H_out·W_out, k·k·C), columns in (ky, kx, c)
//!   order, no padding: every (sample, output pixel, kernel row) is one contiguous run.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

fn out_side(n: usize, k: usize, s: usize, p: usize) -> Result<usize> {
    if s == 0 || n + 2 * p < k {
        return Err(candle_core::Error::Msg(format!(
            "im2col of side {n} with kernel {k}, stride {s}, padding {p}"
        )));
    }
    Ok((n + 2 * p - k) / s + 1)
}

fn f32_slice<'a>(storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let CpuStorage::F32(v) = storage else {
        return Err(candle_core::Error::Msg("im2col expects f32".into()));
    };
    let Some((a, b)) = layout.contiguous_offsets() else {
        return Err(candle_core::Error::Msg(
            "im2col expects a contiguous tensor".into(),
        ));
    };
    Ok(&v[a..b])
}

/// The patch matrix of a k×k convolution with stride s and zero padding p of an NCHW
/// tensor: (N, C·k·k, H_out·W_out). Differentiable.
pub fn im2col_nchw(x: &Tensor, kernel: usize, stride: usize, padding: usize) -> Result<Tensor> {
    let g = Nchw::new(x.dims4()?, kernel, stride, padding)?;
    x.contiguous()?.apply_op1(Im2ColNchw(g))
}

/// The geometry of an NCHW convolution's patch matrix.
#[derive(Clone, Copy)]
pub struct Nchw {
    /// (N, C, H, W).
    pub input: (usize, usize, usize, usize),
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
    /// (H_out, W_out).
    pub out: (usize, usize),
}

impl Nchw {
    pub fn new(
        input: (usize, usize, usize, usize),
        kernel: usize,
        stride: usize,
        padding: usize,
    ) -> Result<Self> {
        let (_, _, h, w) = input;
        Ok(Self {
            input,
            kernel,
            stride,
            padding,
            out: (
                out_side(h, kernel, stride, padding)?,
                out_side(w, kernel, stride, padding)?,
            ),
        })
    }

    /// Visits the patch entries that lie inside the input (the others are padding
    /// zeros) one output-row segment at a time: `f(patch_start, input_start, len,
    /// input_step)` covers patch entries `patch_start..patch_start + len`, read from
    /// the input every `input_step` elements.
    fn segments(&self, mut f: impl FnMut(usize, usize, usize, usize)) {
        let (n, c, _, _) = self.input;
        let per_sample = c * self.kernel * self.kernel * self.out.0 * self.out.1;
        for b in 0..n {
            self.segments_in(b, 0..c, |p, i, len, step| {
                f(b * per_sample + p, i, len, step)
            });
        }
    }

    /// As [`Nchw::segments`] for sample `b` and input channels `channels` only: patch
    /// offsets count from the first of those channels' rows, input offsets index the
    /// whole input.
    pub fn segments_in(
        &self,
        b: usize,
        channels: std::ops::Range<usize>,
        mut f: impl FnMut(usize, usize, usize, usize),
    ) {
        let (_, c, h, w) = self.input;
        let (k, s, p) = (self.kernel, self.stride, self.padding as isize);
        let (ho, wo) = self.out;
        let c0 = channels.start;
        for ci in channels {
            for ky in 0..k {
                for kx in 0..k {
                    let row = ((ci - c0) * k + ky) * k + kx;
                    let base = row * ho * wo;
                    // Output columns whose input column ox·s + kx − p is inside.
                    let first = (p - kx as isize).max(0) as usize;
                    let first = first.div_ceil(s);
                    let last =
                        ((w as isize - 1 + p - kx as isize) / s as isize).min(wo as isize - 1);
                    if (w as isize - 1 + p - kx as isize) < 0 || last < first as isize {
                        continue;
                    }
                    let len = last as usize + 1 - first;
                    for oy in 0..ho {
                        let iy = (oy * s + ky) as isize - p;
                        if iy < 0 || iy >= h as isize {
                            continue;
                        }
                        let ix = (first * s + kx) as isize - p;
                        let input = ((b * c + ci) * h + iy as usize) * w + ix as usize;
                        f(base + oy * wo + first, input, len, s);
                    }
                }
            }
        }
    }
}

struct Im2ColNchw(Nchw);

impl CustomOp1 for Im2ColNchw {
    fn name(&self) -> &'static str {
        "im2col-nchw"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(storage, layout)?;
        let g = &self.0;
        let (n, c, _, _) = g.input;
        let (ho, wo) = g.out;
        let rows = c * g.kernel * g.kernel;
        let mut out = vec![0f32; n * rows * ho * wo];
        g.segments(|p, i, len, step| {
            if step == 1 {
                out[p..p + len].copy_from_slice(&x[i..i + len]);
            } else {
                let from = x[i..].iter().step_by(step);
                for (o, v) in out[p..p + len].iter_mut().zip(from) {
                    *o = *v;
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((n, rows, ho * wo))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(
            grad.contiguous()?.apply_op1_no_bwd(&Col2ImNchw(self.0))?,
        ))
    }
}

/// The adjoint of [`Im2ColNchw`]: patch gradients summed back onto the input.
struct Col2ImNchw(Nchw);

impl CustomOp1 for Col2ImNchw {
    fn name(&self) -> &'static str {
        "col2im-nchw"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let gr = f32_slice(storage, layout)?;
        let (n, c, h, w) = self.0.input;
        let mut out = vec![0f32; n * c * h * w];
        self.0.segments(|p, i, len, step| {
            for (j, v) in gr[p..p + len].iter().enumerate() {
                out[i + j * step] += v;
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((n, c, h, w))))
    }
}

/// The patch matrix of a k×k, stride-s "valid" convolution of a channels-last tensor
/// (B, H, W, C) → (B·H_out·W_out, k·k·C), rows in (b, oy, ox) order, columns in
/// (ky, kx, c) order. Differentiable.
pub fn im2col_nhwc(x: &Tensor, kernel: usize, stride: usize) -> Result<Tensor> {
    let g = Nhwc::new(x.dims4()?, kernel, stride)?;
    x.contiguous()?.apply_op1(Im2ColNhwc(g))
}

/// The geometry of a channels-last "valid" convolution's patch matrix.
#[derive(Clone, Copy)]
pub struct Nhwc {
    pub kernel: usize,
    pub stride: usize,
    /// (B, H, W, C).
    pub input: (usize, usize, usize, usize),
    /// (H_out, W_out).
    pub out: (usize, usize),
}

impl Nhwc {
    pub fn new(input: (usize, usize, usize, usize), kernel: usize, stride: usize) -> Result<Self> {
        let (_, h, w, _) = input;
        Ok(Self {
            kernel,
            stride,
            input,
            out: (
                out_side(h, kernel, stride, 0)?,
                out_side(w, kernel, stride, 0)?,
            ),
        })
    }

    /// Patch-matrix columns: k·k·C.
    pub fn patch_len(&self) -> usize {
        self.kernel * self.kernel * self.input.3
    }

    /// Calls `f(patch_offset, input_offset, len)` for every contiguous run.
    fn runs(&self, f: impl FnMut(usize, usize, usize)) {
        self.runs_in(0..self.input.0, f)
    }

    /// As [`Nhwc::runs`] for the samples `samples` only; patch offsets start at 0 for
    /// the first of them, input offsets index the whole input.
    pub fn runs_in(&self, samples: std::ops::Range<usize>, mut f: impl FnMut(usize, usize, usize)) {
        let (_, h, w, c) = self.input;
        let (k, s) = (self.kernel, self.stride);
        let (ho, wo) = self.out;
        let run = k * c;
        let mut p = 0;
        for b in samples {
            for oy in 0..ho {
                for ox in 0..wo {
                    for ky in 0..k {
                        let i = ((b * h + oy * s + ky) * w + ox * s) * c;
                        f(p, i, run);
                        p += run;
                    }
                }
            }
        }
    }
}

struct Im2ColNhwc(Nhwc);

impl CustomOp1 for Im2ColNhwc {
    fn name(&self) -> &'static str {
        "im2col-nhwc"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(storage, layout)?;
        let g = &self.0;
        let (n, _, _, c) = g.input;
        let (ho, wo) = g.out;
        let cols = g.kernel * g.kernel * c;
        let mut out = vec![0f32; n * ho * wo * cols];
        g.runs(|p, i, len| out[p..p + len].copy_from_slice(&x[i..i + len]));
        Ok((CpuStorage::F32(out), Shape::from((n * ho * wo, cols))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(
            grad.contiguous()?.apply_op1_no_bwd(&Col2ImNhwc(self.0))?,
        ))
    }
}

/// The adjoint of [`Im2ColNhwc`].
struct Col2ImNhwc(Nhwc);

impl CustomOp1 for Col2ImNhwc {
    fn name(&self) -> &'static str {
        "col2im-nhwc"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = f32_slice(storage, layout)?;
        let (n, h, w, c) = self.0.input;
        let mut out = vec![0f32; n * h * w * c];
        self.0.runs(|p, i, len| {
            for (o, v) in out[i..i + len].iter_mut().zip(&g[p..p + len]) {
                *o += v;
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((n, h, w, c))))
    }
}

/// The largest absolute difference of two tensors (for the tests of the kernels and
/// the networks); +∞ when they cannot be compared.
pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .and_then(|d| d.abs()?.max_all()?.to_scalar())
        .unwrap_or(f32::INFINITY)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    use crate::im2col::max_abs_diff as diff;

    /// The NCHW patch matrix times the weight is candle's conv2d, forward and both
    /// gradients: DenseNet's 7×7/2 stem with padding 3, a 3×3 "same" convolution, and a
    /// stride that leaves input columns unread.
    #[test]
    fn nchw_matches_candle_conv2d() {
        let dev = Device::Cpu;
        let mut compared = 0;
        for (c, o, k, s, p, h, w) in [
            (3, 4, 7, 2, 3, 13, 11),
            (5, 3, 3, 1, 1, 6, 7),
            (2, 3, 4, 3, 0, 11, 12),
            (2, 2, 3, 2, 2, 5, 5),
        ] {
            let x =
                Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, c, h, w), &dev).unwrap()).unwrap();
            let wt =
                Var::from_tensor(&Tensor::randn(0f32, 1.0, (o, c, k, k), &dev).unwrap()).unwrap();
            let want = x.as_tensor().conv2d(wt.as_tensor(), p, s, 1, 1).unwrap();
            let (ho, wo) = (want.dim(2).unwrap(), want.dim(3).unwrap());
            let cols = im2col_nchw(x.as_tensor(), k, s, p).unwrap();
            let got = wt
                .as_tensor()
                .reshape((o, c * k * k))
                .unwrap()
                .broadcast_matmul(&cols)
                .unwrap()
                .reshape((2, o, ho, wo))
                .unwrap();
            let case = format!("k{k} s{s} p{p} {h}×{w}");
            assert!(diff(&want, &got) < 1e-4, "{case} forward");
            let r = Tensor::randn(0f32, 1.0, want.dims(), &dev).unwrap();
            // candle's own backward fails when the stride leaves input columns unread
            // (its transposed convolution comes out a column short).
            let gw = (&want * &r).unwrap().sum_all().unwrap().backward().ok();
            let gg = (&got * &r).unwrap().sum_all().unwrap().backward().unwrap();
            if let Some(gw) = &gw {
                compared += 1;
                for (t, what) in [(wt.as_tensor(), "weight"), (x.as_tensor(), "input")] {
                    let ours = gg.get(t).unwrap();
                    assert!(
                        diff(gw.get(t).unwrap(), ours) < 1e-3,
                        "{case} {what} gradient"
                    );
                }
            }
            // Every case: col2im is the adjoint of im2col, <im2col(x), G> = <x, col2im(G)>.
            let g = Tensor::randn(0f32, 1.0, cols.dims(), &dev).unwrap();
            let lhs = (&cols * &g).unwrap().sum_all().unwrap();
            let grads = lhs.backward().unwrap();
            let back = grads.get(x.as_tensor()).unwrap();
            let rhs = (x.as_tensor() * back).unwrap().sum_all().unwrap();
            let (l, r): (f32, f32) = (lhs.to_scalar().unwrap(), rhs.to_scalar().unwrap());
            assert!(
                (l - r).abs() < 1e-3 * l.abs().max(1.0),
                "{case} adjoint: {l} vs {r}"
            );
        }
        // Only the stride-3 case relies on the adjoint identity alone.
        assert_eq!(compared, 3, "cases compared with candle's gradients");
    }

    /// The NHWC patch matrix against the NCHW one on the same data.
    #[test]
    fn nhwc_is_the_nchw_patches_reordered() {
        let dev = Device::Cpu;
        let (n, c, h, w, k, s) = (2, 3, 9, 10, 4, 2);
        let x = Tensor::randn(0f32, 1.0, (n, c, h, w), &dev).unwrap();
        let a = im2col_nchw(&x, k, s, 0).unwrap(); // (n, c·k·k, ho·wo)
        let b = im2col_nhwc(&x.permute((0, 2, 3, 1)).unwrap(), k, s).unwrap(); // (n·ho·wo, k·k·c)
        let (ho, wo) = (3, 4);
        let a = a
            .reshape((n, c, k, k, ho * wo))
            .unwrap()
            .permute((0, 4, 2, 3, 1))
            .unwrap()
            .reshape((n * ho * wo, k * k * c))
            .unwrap();
        assert_eq!(diff(&a, &b), 0.0);
        assert!(
            im2col_nhwc(
                &Tensor::zeros((1, 3, 3, 1), candle_core::DType::F32, &dev).unwrap(),
                4,
                1
            )
            .is_err()
        );
    }
}
