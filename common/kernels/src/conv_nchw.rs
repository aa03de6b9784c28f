//! A bias-free NCHW convolution (any kernel, stride and zero padding) as one CPU op:
//! the DenseNets' convolutions.
//!
//! Built as a patch-matrix op and a matmul, a 3×3 convolution of DenseNet-121's first
//! block writes a 14 MB patch matrix forward and, backward, that matrix's gradient
//! (started from zeros and added into), then scatters it back. This op fills the patch
//! matrix a few input channels at a time into one small buffer and accumulates the
//! output with [`sgemm_rows`] from there; backward it rebuilds the same chunks for the
//! weight gradient and scatters each chunk's input gradient at once. A 1×1 stride-1
//! convolution multiplies the input in place. The input gradient is computed only
//! when the input tracks one (not for the stem's image).

use super::im2col::Nchw;
use super::inplace::{f32_contiguous, with_f32};
use super::op_threads::{for_each_part, op_threads};
use super::sgemm::{MatRef, sgemm, sgemm_rows};
use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor, bail};
use std::ops::Range;

/// Floats in one chunk of the patch matrix (2 MiB).
const CHUNK_FLOATS: usize = 1 << 19;

pub struct ConvNchw {
    g: Nchw,
    out_channels: usize,
    input_grad: bool,
    /// Threads the input channels are split over ([`op_threads`]).
    threads: usize,
}

impl ConvNchw {
    /// The convolution of an (N, C, H, W) input with an (O, C, k, k) weight, run on
    /// one thread when used through [`ConvNchw::forward_into`] and
    /// [`ConvNchw::backward_into`] (other ops' tests compare against it).
    #[cfg(test)]
    pub fn new(
        input: (usize, usize, usize, usize),
        out_channels: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
    ) -> Result<Self> {
        Ok(Self {
            g: Nchw::new(input, kernel, stride, padding)?,
            out_channels,
            input_grad: true,
            threads: 1,
        })
    }

    /// Output elements: N·O·H_out·W_out.
    pub fn out_len(&self) -> usize {
        self.g.input.0 * self.out_channels * self.pixels_out()
    }

    /// A 1×1, stride-1, unpadded convolution: the input is its own patch matrix.
    fn pointwise(&self) -> bool {
        self.g.kernel == 1 && self.g.stride == 1 && self.g.padding == 0
    }

    fn kk(&self) -> usize {
        self.g.kernel * self.g.kernel
    }

    fn pixels_out(&self) -> usize {
        self.g.out.0 * self.g.out.1
    }

    /// Input channels per chunk.
    fn chunk(&self) -> usize {
        (CHUNK_FLOATS / (self.kk() * self.pixels_out()).max(1)).max(1)
    }

    /// Patch rows of sample `b`, channels `c0..c1`, into `cols` (whose padding
    /// entries stay as they are: zero, since every chunk writes the same positions).
    fn fill(&self, x: &[f32], b: usize, c0: usize, c1: usize, cols: &mut [f32]) {
        self.g.segments_in(b, c0..c1, |p, i, len, step| {
            if step == 1 {
                cols[p..p + len].copy_from_slice(&x[i..i + len]);
            } else {
                let from = x[i..].iter().step_by(step);
                for (o, v) in cols[p..p + len].iter_mut().zip(from) {
                    *o = *v;
                }
            }
        });
    }

    /// Columns `c0·k·k..c1·k·k` of the (O, C·k·k) weight matrix.
    fn weight_block<'a>(&self, w: &'a [f32], c0: usize, c1: usize) -> MatRef<'a> {
        let cols = self.g.input.1 * self.kk();
        MatRef {
            data: &w[c0 * self.kk()..],
            rows: self.out_channels,
            cols: (c1 - c0) * self.kk(),
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The share of input channels `part` in every output: (N, O, H_out·W_out).
    fn forward_part(&self, x: &[f32], w: &[f32], part: Range<usize>) -> Result<Vec<f32>> {
        let mut y = vec![0f32; self.out_len()];
        self.forward_into(x, w, part, &mut y)?;
        Ok(y)
    }

    /// [`ConvNchw::forward_part`] written into `y` ([`ConvNchw::out_len`] elements,
    /// overwritten).
    pub fn forward_into(
        &self,
        x: &[f32],
        w: &[f32],
        part: Range<usize>,
        y: &mut [f32],
    ) -> Result<()> {
        let (n, c, _, _) = self.g.input;
        let (o, po, kk) = (self.out_channels, self.pixels_out(), self.kk());
        if y.len() != n * o * po {
            bail!("conv-nchw: {} outputs for {}", y.len(), n * o * po)
        }
        if part.is_empty() {
            y.fill(0.0);
        }
        let chunk = self.chunk().min(part.len().max(1));
        let mut cols = vec![0f32; if self.pointwise() { 0 } else { chunk * kk * po }];
        for b in 0..n {
            let yb = &mut y[b * o * po..(b + 1) * o * po];
            if self.pointwise() {
                let xb = &x[(b * c + part.start) * po..(b * c + part.end) * po];
                let xb = MatRef::rows(xb, part.len(), po);
                sgemm(yb, false, self.weight_block(w, part.start, part.end), xb)?;
                continue;
            }
            for c0 in part.clone().step_by(chunk) {
                let c1 = (c0 + chunk).min(part.end);
                let rows = (c1 - c0) * kk;
                self.fill(x, b, c0, c1, &mut cols);
                sgemm(
                    yb,
                    c0 > part.start,
                    self.weight_block(w, c0, c1),
                    MatRef::rows(&cols[..rows * po], rows, po),
                )?;
            }
        }
        Ok(())
    }

    /// The gradients of input channels `part`: the weight's columns of those channels
    /// (O, |part|·k·k) and, when the input needs one, the input gradient of those
    /// channels (N, |part|, H, W; empty otherwise).
    fn backward_part(
        &self,
        x: &[f32],
        w: &[f32],
        g: &[f32],
        part: Range<usize>,
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let (n, _, h, wd) = self.g.input;
        let (o, kk) = (self.out_channels, self.kk());
        let pc = part.len();
        let mut dw = vec![0f32; o * pc * kk];
        let mut dx = vec![0f32; if self.input_grad { n * pc * h * wd } else { 0 }];
        self.backward_into(x, w, g, part, &mut dw, &mut dx)?;
        Ok((dw, dx))
    }

    /// [`ConvNchw::backward_part`] into caller buffers: the weight gradient is added
    /// into `dw` (O, |part|·k·k); the input gradient is written into `dx` (N, |part|,
    /// H, W), which must hold zeros for a kernel larger than 1×1 (it is scattered into)
    /// and is left alone when the op takes no input gradient.
    pub fn backward_into(
        &self,
        x: &[f32],
        w: &[f32],
        g: &[f32],
        part: Range<usize>,
        dw: &mut [f32],
        dx: &mut [f32],
    ) -> Result<()> {
        let (n, c, h, wd) = self.g.input;
        let (o, po, kk) = (self.out_channels, self.pixels_out(), self.kk());
        let pc = part.len();
        if dw.len() != o * pc * kk
            || g.len() != n * o * po
            || (self.input_grad && dx.len() != n * pc * h * wd)
        {
            bail!(
                "conv-nchw: backward buffers of {} weights, {} inputs and {} gradients",
                dw.len(),
                dx.len(),
                g.len()
            )
        }
        let chunk = if self.pointwise() {
            pc.max(1)
        } else {
            self.chunk().min(pc.max(1))
        };
        let mut cols = vec![0f32; if self.pointwise() { 0 } else { chunk * kk * po }];
        let mut dcols = vec![
            0f32;
            if self.input_grad && !self.pointwise() {
                chunk * kk * po
            } else {
                0
            }
        ];
        for b in 0..n {
            let gb = MatRef::rows(&g[b * o * po..(b + 1) * o * po], o, po);
            // Input index of (b, part.start, 0, 0) minus its index in `dx`.
            let dx_offset = (b * (c - pc) + part.start) * h * wd;
            for c0 in part.clone().step_by(chunk) {
                let c1 = (c0 + chunk).min(part.end);
                let rows = (c1 - c0) * kk;
                let patches = if self.pointwise() {
                    MatRef::rows(&x[(b * c + c0) * po..(b * c + c1) * po], c1 - c0, po)
                } else {
                    self.fill(x, b, c0, c1, &mut cols);
                    MatRef::rows(&cols[..rows * po], rows, po)
                };
                // dW[:, chunk] += dY · patchesᵀ
                sgemm_rows(
                    &mut dw[(c0 - part.start) * kk..],
                    pc * kk,
                    true,
                    gb,
                    patches.t(),
                )?;
                if !self.input_grad {
                    continue;
                }
                // dpatches = W[:, chunk]ᵀ · dY, scattered back.
                let wb = self.weight_block(w, c0, c1).t();
                if self.pointwise() {
                    let at = (b * c + c0) * po - dx_offset;
                    sgemm(&mut dx[at..at + (c1 - c0) * po], false, wb, gb)?;
                } else {
                    let d = &mut dcols[..rows * po];
                    sgemm(d, false, wb, gb)?;
                    self.g.segments_in(b, c0..c1, |p, i, len, step| {
                        let i = i - dx_offset;
                        for (j, v) in d[p..p + len].iter().enumerate() {
                            dx[i + j * step] += v;
                        }
                    });
                }
            }
        }
        Ok(())
    }
}

impl CustomOp2 for ConvNchw {
    fn name(&self) -> &'static str {
        "conv-nchw"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = f32_contiguous(s1, l1, self.name())?;
        let w = f32_contiguous(s2, l2, self.name())?;
        let (n, c, h, wd) = self.g.input;
        let o = self.out_channels;
        if x.len() != n * c * h * wd || w.len() != o * c * self.kk() {
            bail!(
                "conv-nchw: {} inputs and {} weights for {:?}",
                x.len(),
                w.len(),
                self.g.input
            )
        }
        // Each thread takes a range of input channels and sums their share of every
        // output; the shares are added at the end.
        let mut shares = for_each_part(self.threads, c, &mut [], 0, |part, _| {
            self.forward_part(x, w, part)
        })?
        .into_iter();
        let mut y = shares.next().unwrap_or_default();
        for share in shares {
            for (v, s) in y.iter_mut().zip(&share) {
                *v += s;
            }
        }
        let (ho, wo) = self.g.out;
        Ok((CpuStorage::F32(y), Shape::from((n, o, ho, wo))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (n, c, h, wd) = self.g.input;
        let (o, po, kk) = (self.out_channels, self.pixels_out(), self.kk());
        let (dw, dx) = with_f32(x, |x| {
            with_f32(w, |w| {
                with_f32(grad, |g| {
                    if g.len() != n * o * po {
                        bail!(
                            "conv-nchw: {} gradients for {} outputs",
                            g.len(),
                            n * o * po
                        )
                    }
                    let parts = for_each_part(self.threads, c, &mut [], 0, |part, _| {
                        Ok((part.clone(), self.backward_part(x, w, g, part)?))
                    })?;
                    if parts.len() == 1 {
                        return Ok(parts.into_iter().next().map(|(_, d)| d).unwrap_or_default());
                    }
                    // Each part's weight columns and input channels back in place.
                    let mut dw = vec![0f32; o * c * kk];
                    let mut dx = vec![0f32; if self.input_grad { n * c * h * wd } else { 0 }];
                    for (part, (pw, px)) in parts {
                        let width = part.len() * kk;
                        for (row, src) in dw.chunks_exact_mut(c * kk).zip(pw.chunks_exact(width)) {
                            row[part.start * kk..part.end * kk].copy_from_slice(src);
                        }
                        let plane = part.len() * h * wd;
                        for (b, src) in px.chunks_exact(plane).enumerate() {
                            let at = (b * c + part.start) * h * wd;
                            dx[at..at + plane].copy_from_slice(src);
                        }
                    }
                    Ok((dw, dx))
                })
            })
        })?;
        let dev = x.device();
        let dx = if self.input_grad {
            Some(Tensor::from_vec(dx, (n, c, h, wd), dev)?)
        } else {
            None
        };
        Ok((dx, Some(Tensor::from_vec(dw, w.shape(), dev)?)))
    }
}

/// The convolution of `x` (N, C, H, W) with `w` (O, C, k, k), stride `stride`, zero
/// padding `padding`: (N, O, H_out, W_out). f32 on the CPU; differentiable in both.
pub fn conv_nchw(x: &Tensor, w: &Tensor, stride: usize, padding: usize) -> Result<Tensor> {
    conv_nchw_on(op_threads(), x, w, stride, padding)
}

/// [`conv_nchw`] with its input channels split over `threads` threads.
fn conv_nchw_on(
    threads: usize,
    x: &Tensor,
    w: &Tensor,
    stride: usize,
    padding: usize,
) -> Result<Tensor> {
    let (o, wc, k, k2) = w.dims4()?;
    let input = x.dims4()?;
    if k != k2 || wc != input.1 {
        bail!(
            "conv-nchw: a {:?} weight for a {:?} input",
            w.dims(),
            x.dims()
        )
    }
    let op = ConvNchw {
        g: Nchw::new(input, k, stride, padding)?,
        out_channels: o,
        input_grad: x.track_op(),
        threads,
    };
    x.contiguous()?.apply_op2(&w.contiguous()?, op)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::im2col::max_abs_diff;
    use candle_core::{Device, Var};

    #[test]
    fn forward_and_gradients_match_candles_conv2d() {
        let d = Device::Cpu;
        // (n, c, side, o, k, stride, padding): DenseNet's 3×3 and 1×1, the 7×7/2 stem,
        // and a 3×3 whose 70 channels span several chunks at side 40.
        for (n, c, side, o, k, s, p) in [
            (2, 5, 9, 4, 3, 1, 1),
            (1, 6, 8, 3, 1, 1, 0),
            (1, 3, 17, 4, 7, 2, 3),
            (1, 70, 40, 2, 3, 1, 1),
        ] {
            let v = |shape: (usize, usize, usize, usize), std: f32| {
                Var::from_tensor(&Tensor::randn(0f32, std, shape, &d).unwrap()).unwrap()
            };
            let x = v((n, c, side, side), 1.0);
            let w = v((o, c, k, k), 0.3);
            let want = x.conv2d(&w, p, s, 1, 1).unwrap();
            let got = conv_nchw(&x, &w, s, p).unwrap();
            assert_eq!(want.dims(), got.dims());
            assert!(
                max_abs_diff(&want, &got) < 1e-3,
                "forward, kernel {k}, {c} channels"
            );
            let r = Tensor::randn(0f32, 1.0, want.dims(), &d).unwrap();
            let gw = (&want * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let gg = (&got * &r).unwrap().sum_all().unwrap().backward().unwrap();
            for (t, what) in [(&x, "input"), (&w, "weight")] {
                let e = max_abs_diff(gw.get(t).unwrap(), gg.get(t).unwrap());
                assert!(
                    e < 2e-3,
                    "kernel {k}, {c} channels: {what} gradient off by {e}"
                );
            }
        }
    }

    #[test]
    fn split_over_threads_gives_the_same_result() {
        let d = Device::Cpu;
        for (n, c, side, o, k, s, p) in [(2, 70, 40, 3, 3, 1, 1), (3, 9, 8, 4, 1, 1, 0)] {
            let v = |shape: (usize, usize, usize, usize)| {
                Var::from_tensor(&Tensor::randn(0f32, 1.0, shape, &d).unwrap()).unwrap()
            };
            let (x, w) = (v((n, c, side, side)), v((o, c, k, k)));
            let run = |threads| {
                let y = conv_nchw_on(threads, &x, &w, s, p).unwrap();
                let g = y.sqr().unwrap().sum_all().unwrap().backward().unwrap();
                (y, [&x, &w].map(|t| g.get(t).unwrap().clone()))
            };
            let (y1, g1) = run(1);
            for threads in [2, 3] {
                let (y, g) = run(threads);
                assert!(
                    max_abs_diff(&y1, &y) < 1e-3,
                    "forward, kernel {k}, {threads} threads"
                );
                for (a, b) in g1.iter().zip(&g) {
                    let e = max_abs_diff(a, b)
                        / a.abs()
                            .unwrap()
                            .max_all()
                            .unwrap()
                            .to_scalar::<f32>()
                            .unwrap();
                    assert!(
                        e < 1e-4,
                        "kernel {k}, {threads} threads: gradient off by {e}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_constant_input_gets_no_gradient_and_bad_shapes_are_refused() {
        let d = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (1, 3, 8, 8), &d).unwrap();
        let w = Var::from_tensor(&Tensor::randn(0f32, 0.3, (4, 3, 3, 3), &d).unwrap()).unwrap();
        let grads = conv_nchw(&x, &w, 1, 1)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert!(grads.get(&x).is_none() && grads.get(&w).is_some());
        let w2 = Tensor::zeros((4, 2, 3, 3), candle_core::DType::F32, &d).unwrap();
        assert!(conv_nchw(&x, &w2, 1, 1).is_err());
        assert!(conv_nchw(&x, &w, 1, 0).is_ok());
        let big = Tensor::zeros((4, 3, 11, 11), candle_core::DType::F32, &d).unwrap();
        assert!(conv_nchw(&x, &big, 1, 0).is_err());
    }
}
