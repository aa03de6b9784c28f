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
use super::sgemm::{MatRef, sgemm, sgemm_rows};
use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor, bail};

/// Floats in one chunk of the patch matrix (2 MiB).
const CHUNK_FLOATS: usize = 1 << 19;

struct ConvNchw {
    g: Nchw,
    out_channels: usize,
    input_grad: bool,
}

impl ConvNchw {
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
                for (j, o) in cols[p..p + len].iter_mut().enumerate() {
                    *o = x[i + j * step];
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
        let (o, po) = (self.out_channels, self.pixels_out());
        if x.len() != n * c * h * wd || w.len() != o * c * self.kk() {
            bail!(
                "conv-nchw: {} inputs and {} weights for {:?}",
                x.len(),
                w.len(),
                self.g.input
            )
        }
        let mut y = vec![0f32; n * o * po];
        if self.pointwise() {
            for b in 0..n {
                let xb = MatRef::rows(&x[b * c * po..(b + 1) * c * po], c, po);
                sgemm(
                    &mut y[b * o * po..(b + 1) * o * po],
                    false,
                    MatRef::rows(w, o, c),
                    xb,
                )?;
            }
        } else {
            let chunk = self.chunk().min(c);
            let mut cols = vec![0f32; chunk * self.kk() * po];
            for b in 0..n {
                let yb = &mut y[b * o * po..(b + 1) * o * po];
                for c0 in (0..c).step_by(chunk) {
                    let c1 = (c0 + chunk).min(c);
                    let rows = (c1 - c0) * self.kk();
                    self.fill(x, b, c0, c1, &mut cols);
                    sgemm(
                        yb,
                        c0 > 0,
                        self.weight_block(w, c0, c1),
                        MatRef::rows(&cols[..rows * po], rows, po),
                    )?;
                }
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
        let mut dw = vec![0f32; o * c * kk];
        let mut dx = vec![0f32; if self.input_grad { n * c * h * wd } else { 0 }];
        with_f32(x, |x| {
            with_f32(w, |w| {
                with_f32(grad, |g| {
                    if g.len() != n * o * po {
                        bail!(
                            "conv-nchw: {} gradients for {} outputs",
                            g.len(),
                            n * o * po
                        )
                    }
                    let chunk = if self.pointwise() {
                        c
                    } else {
                        self.chunk().min(c)
                    };
                    let mut cols = vec![0f32; if self.pointwise() { 0 } else { chunk * kk * po }];
                    let mut dcols = vec![0f32; if self.input_grad { chunk * kk * po } else { 0 }];
                    for b in 0..n {
                        let gb = MatRef::rows(&g[b * o * po..(b + 1) * o * po], o, po);
                        for c0 in (0..c).step_by(chunk) {
                            let c1 = (c0 + chunk).min(c);
                            let rows = (c1 - c0) * kk;
                            let patches = if self.pointwise() {
                                MatRef::rows(&x[b * c * po..(b + 1) * c * po], c, po)
                            } else {
                                self.fill(x, b, c0, c1, &mut cols);
                                MatRef::rows(&cols[..rows * po], rows, po)
                            };
                            // dW[:, chunk] += dY · patchesᵀ
                            sgemm_rows(&mut dw[c0 * kk..], c * kk, true, gb, patches.t())?;
                            if self.input_grad {
                                // dpatches = W[:, chunk]ᵀ · dY, scattered back.
                                let wb = self.weight_block(w, c0, c1).t();
                                if self.pointwise() {
                                    let dxb = &mut dx[b * c * po..(b + 1) * c * po];
                                    sgemm(dxb, false, wb, gb)?;
                                } else {
                                    let d = &mut dcols[..rows * po];
                                    sgemm(d, false, wb, gb)?;
                                    self.g.segments_in(b, c0..c1, |p, i, len, step| {
                                        for (j, v) in d[p..p + len].iter().enumerate() {
                                            dx[i + j * step] += v;
                                        }
                                    });
                                }
                            }
                        }
                    }
                    Ok(())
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
    };
    x.contiguous()?.apply_op2(&w.contiguous()?, op)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::im2col::max_abs_diff;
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
