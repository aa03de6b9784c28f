//! A channels-last "valid" convolution, its bias and a ReLU as one CPU op
//! (NatureCNN's layers in the SAC extractor).
//!
//! Built from candle ops (im2col, matmul, bias add, ReLU), a NatureCNN update at batch
//! 256 spent more time moving memory than multiplying: the first layer's patch matrix
//! is 44 MB, and candle's backward computes both operands' gradients of every matmul
//! (so also that of the image's patch matrix, which nothing needs), starts each
//! gradient from a zeroed tensor and adds into it. This op never builds the whole
//! patch matrix: forward and backward fill it a few samples at a time into one small
//! buffer and multiply with [`sgemm`] from there. Its backward returns the input
//! gradient only when the input needs one ([`Tensor::track_op`] at the forward pass).

use super::im2col::Nhwc;
use super::inplace::{f32_contiguous, with_f32};
use super::op_threads::{for_each_part, op_threads};
use super::sgemm::{MatRef, sgemm};
use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor, bail};
use std::ops::Range;

/// Floats in one chunk of the patch matrix (2 MiB): a few samples at a time.
const CHUNK_FLOATS: usize = 1 << 19;

struct ConvRelu {
    g: Nhwc,
    out_channels: usize,
    input_grad: bool,
    /// Threads the samples are split over ([`op_threads`]).
    threads: usize,
}

/// `dst += src`, element by element.
fn add_into(dst: &mut [f32], src: &[f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d += s;
    }
}

impl ConvRelu {
    fn rows_per_sample(&self) -> usize {
        self.g.out.0 * self.g.out.1
    }

    /// Samples per chunk.
    fn chunk(&self) -> usize {
        (CHUNK_FLOATS / (self.rows_per_sample() * self.g.patch_len()).max(1)).max(1)
    }

    /// The patch rows of samples `b0..b1` into `cols`.
    fn fill(&self, x: &[f32], b0: usize, b1: usize, cols: &mut [f32]) {
        self.g.runs_in(b0..b1, |p, i, len| {
            cols[p..p + len].copy_from_slice(&x[i..i + len])
        });
    }

    /// The backward pass of samples `part`: adds their input gradient into `dx` (the
    /// rows of those samples only; empty without an input gradient) and returns their
    /// (weight, bias) gradients, given the input, weight, output and output gradient.
    fn backward_part(
        &self,
        part: Range<usize>,
        dx: &mut [f32],
        (x, w, y, g): (&[f32], &[f32], &[f32], &[f32]),
    ) -> Result<(Vec<f32>, Vec<f32>)> {
        let (kc, oc) = (self.g.patch_len(), self.out_channels);
        let rps = self.rows_per_sample();
        let chunk = self.chunk();
        let (_, h, wd, c) = self.g.input;
        let dx_offset = part.start * h * wd * c;
        let mut dw = vec![0f32; kc * oc];
        let mut db = vec![0f32; oc];
        let mut cols = vec![0f32; chunk.min(part.len()) * rps * kc];
        let mut gz = vec![0f32; chunk.min(part.len()) * rps * oc];
        for b0 in part.clone().step_by(chunk) {
            let b1 = (b0 + chunk).min(part.end);
            let rows = (b1 - b0) * rps;
            let span = b0 * rps * oc..b1 * rps * oc;
            // The gradient before the ReLU, and the bias gradient.
            let gz = &mut gz[..rows * oc];
            for ((z, y), g) in gz.iter_mut().zip(&y[span.clone()]).zip(&g[span]) {
                *z = if *y > 0.0 { *g } else { 0.0 };
            }
            for row in gz.chunks_exact(oc) {
                add_into(&mut db, row);
            }
            let cols = &mut cols[..rows * kc];
            self.fill(x, b0, b1, cols);
            // dW += colsᵀ · gz
            sgemm(
                &mut dw,
                b0 > part.start,
                MatRef::rows(cols, rows, kc).t(),
                MatRef::rows(gz, rows, oc),
            )?;
            if self.input_grad {
                // dcols = gz · Wᵀ, added back where each patch came from.
                sgemm(
                    cols,
                    false,
                    MatRef::rows(gz, rows, oc),
                    MatRef::rows(w, kc, oc).t(),
                )?;
                self.g.runs_in(b0..b1, |p, i, len| {
                    let i = i - dx_offset;
                    add_into(&mut dx[i..i + len], &cols[p..p + len]);
                });
            }
        }
        Ok((dw, db))
    }

    fn check(&self, x: usize, w: usize, b: usize) -> Result<()> {
        let (n, h, wd, c) = self.g.input;
        let (kc, oc) = (self.g.patch_len(), self.out_channels);
        if x != n * h * wd * c || w != kc * oc || b != oc {
            bail!(
                "conv-relu: input {x}, weight {w}, bias {b} elements for a \
                 ({n}, {h}, {wd}, {c}) input, {kc}×{oc} weight"
            )
        }
        Ok(())
    }
}

impl CustomOp3 for ConvRelu {
    fn name(&self) -> &'static str {
        "conv-relu"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = f32_contiguous(s1, l1, self.name())?;
        let w = f32_contiguous(s2, l2, self.name())?;
        let bias = f32_contiguous(s3, l3, self.name())?;
        self.check(x.len(), w.len(), bias.len())?;
        let (n, kc, oc) = (self.g.input.0, self.g.patch_len(), self.out_channels);
        let rps = self.rows_per_sample();
        let chunk = self.chunk();
        let mut y = vec![0f32; n * rps * oc];
        for_each_part(self.threads, n, &mut y, rps * oc, |part, y| {
            let mut cols = vec![0f32; chunk.min(part.len()) * rps * kc];
            for b0 in part.clone().step_by(chunk) {
                let b1 = (b0 + chunk).min(part.end);
                let rows = (b1 - b0) * rps;
                self.fill(x, b0, b1, &mut cols);
                let out = &mut y[(b0 - part.start) * rps * oc..(b1 - part.start) * rps * oc];
                sgemm(
                    out,
                    false,
                    MatRef::rows(&cols[..rows * kc], rows, kc),
                    MatRef::rows(w, kc, oc),
                )?;
                for row in out.chunks_exact_mut(oc) {
                    for (v, b) in row.iter_mut().zip(bias) {
                        *v = (*v + b).max(0.0);
                    }
                }
            }
            Ok(())
        })?;
        let (ho, wo) = self.g.out;
        Ok((CpuStorage::F32(y), Shape::from((n, ho, wo, oc))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _bias: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (n, h, wd, c) = self.g.input;
        let (kc, oc) = (self.g.patch_len(), self.out_channels);
        let rps = self.rows_per_sample();
        let mut dx = vec![0f32; if self.input_grad { n * h * wd * c } else { 0 }];
        let dx_unit = if self.input_grad { h * wd * c } else { 0 };
        let mut dw = vec![0f32; kc * oc];
        let mut db = vec![0f32; oc];
        with_f32(x, |x| {
            with_f32(w, |w| {
                with_f32(res, |y| {
                    with_f32(grad, |g| {
                        if y.len() != g.len() || y.len() != n * rps * oc {
                            bail!("conv-relu: {} outputs, {} gradients", y.len(), g.len())
                        }
                        let parts =
                            for_each_part(self.threads, n, &mut dx, dx_unit, |part, dx| {
                                self.backward_part(part, dx, (x, w, y, g))
                            })?;
                        for (pw, pb) in parts {
                            add_into(&mut dw, &pw);
                            add_into(&mut db, &pb);
                        }
                        Ok(())
                    })
                })
            })
        })?;
        let dev = x.device();
        let dx = if self.input_grad {
            Some(Tensor::from_vec(dx, (n, h, wd, c), dev)?)
        } else {
            None
        };
        Ok((
            dx,
            Some(Tensor::from_vec(dw, (kc, oc), dev)?),
            Some(Tensor::from_vec(db, oc, dev)?),
        ))
    }
}

/// relu(conv(x) + b) for a channels-last f32 CPU input x (B, H, W, C), a weight in
/// patch order `w` (k·k·C, C_out) — rows in (ky, kx, c) order — and a bias (C_out):
/// (B, H_out, W_out, C_out). Differentiable in all three.
pub fn conv_relu_nhwc(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    kernel: usize,
    stride: usize,
) -> Result<Tensor> {
    conv_relu_on(op_threads(), x, w, b, kernel, stride)
}

/// [`conv_relu_nhwc`] with its samples split over `threads` threads.
fn conv_relu_on(
    threads: usize,
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    kernel: usize,
    stride: usize,
) -> Result<Tensor> {
    let g = Nhwc::new(x.dims4()?, kernel, stride)?;
    let (kc, oc) = w.dims2()?;
    if kc != g.patch_len() || b.dims1()? != oc {
        bail!(
            "conv-relu: a {kc}×{oc} weight and {} biases for {}×{} patches of {} channels",
            b.elem_count(),
            kernel,
            kernel,
            g.input.3
        )
    }
    let op = ConvRelu {
        g,
        out_channels: oc,
        input_grad: x.track_op(),
        threads,
    };
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::im2col::{im2col_nhwc, max_abs_diff};
    use candle_core::{Device, Var};

    /// The same computation from candle ops: im2col, matmul, bias, ReLU.
    fn reference(x: &Tensor, w: &Tensor, b: &Tensor, k: usize, s: usize) -> Tensor {
        let (n, _, _, _) = x.dims4().unwrap();
        let g = Nhwc::new(x.dims4().unwrap(), k, s).unwrap();
        im2col_nhwc(x, k, s)
            .unwrap()
            .matmul(w)
            .unwrap()
            .broadcast_add(b)
            .unwrap()
            .relu()
            .unwrap()
            .reshape((n, g.out.0, g.out.1, w.dim(1).unwrap()))
            .unwrap()
    }

    #[test]
    fn forward_and_gradients_match_candle_ops() {
        let d = Device::Cpu;
        // NatureCNN's three layer shapes, small; 40 samples span several chunks of
        // the first.
        for (n, side, c, o, k, s) in [(40, 20, 3, 4, 8, 4), (3, 9, 4, 5, 4, 2), (2, 6, 5, 3, 3, 1)]
        {
            let var = |shape: (usize, usize, usize, usize)| {
                Var::from_tensor(&Tensor::randn(0f32, 1.0, shape, &d).unwrap()).unwrap()
            };
            let x = var((n, side, side, c));
            let w =
                Var::from_tensor(&Tensor::randn(0f32, 0.3, (k * k * c, o), &d).unwrap()).unwrap();
            let b = Var::from_tensor(&Tensor::randn(0f32, 0.3, o, &d).unwrap()).unwrap();
            let want = reference(&x, &w, &b, k, s);
            let got = conv_relu_nhwc(&x, &w, &b, k, s).unwrap();
            assert_eq!(want.dims(), got.dims());
            assert!(max_abs_diff(&want, &got) < 1e-4, "forward, kernel {k}");
            let r = Tensor::randn(0f32, 1.0, want.dims(), &d).unwrap();
            let gw = (&want * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let gg = (&got * &r).unwrap().sum_all().unwrap().backward().unwrap();
            for (t, what) in [(&x, "input"), (&w, "weight"), (&b, "bias")] {
                let e = max_abs_diff(gw.get(t).unwrap(), gg.get(t).unwrap());
                assert!(e < 1e-3, "kernel {k}: {what} gradient off by {e}");
            }
        }
    }

    #[test]
    fn split_over_threads_gives_the_same_result() {
        let d = Device::Cpu;
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (37, 20, 20, 3), &d).unwrap()).unwrap();
        let w = Var::from_tensor(&Tensor::randn(0f32, 0.3, (192, 4), &d).unwrap()).unwrap();
        let b = Var::from_tensor(&Tensor::randn(0f32, 0.3, 4, &d).unwrap()).unwrap();
        let run = |threads| {
            let y = conv_relu_on(threads, &x, &w, &b, 8, 4).unwrap();
            let g = y.sqr().unwrap().sum_all().unwrap().backward().unwrap();
            let grads = [&x, &w, &b].map(|t| g.get(t).unwrap().clone());
            (y, grads)
        };
        let (y1, g1) = run(1);
        for threads in [2, 3] {
            let (y, g) = run(threads);
            assert_eq!(max_abs_diff(&y1, &y), 0.0, "forward on {threads} threads");
            for (a, b) in g1.iter().zip(&g) {
                // Relative: the split sums the same terms in another order.
                let scale = a
                    .abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap();
                let e = max_abs_diff(a, b);
                assert!(e < 1e-5 * scale, "gradient on {threads} threads off by {e}");
            }
        }
    }

    #[test]
    fn a_constant_input_gets_no_gradient() {
        let d = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (2, 8, 8, 3), &d).unwrap();
        let w = Var::from_tensor(&Tensor::randn(0f32, 0.3, (48, 4), &d).unwrap()).unwrap();
        let b = Var::from_tensor(&Tensor::zeros(4, candle_core::DType::F32, &d).unwrap()).unwrap();
        let y = conv_relu_nhwc(&x, &w, &b, 4, 2).unwrap();
        let grads = y.sum_all().unwrap().backward().unwrap();
        assert!(grads.get(&x).is_none());
        assert!(grads.get(&w).is_some());
    }

    #[test]
    fn mismatched_shapes_are_refused() {
        let d = Device::Cpu;
        let x = Tensor::zeros((1, 8, 8, 3), candle_core::DType::F32, &d).unwrap();
        let w = Tensor::zeros((47, 4), candle_core::DType::F32, &d).unwrap();
        let b = Tensor::zeros(4, candle_core::DType::F32, &d).unwrap();
        assert!(conv_relu_nhwc(&x, &w, &b, 4, 2).is_err());
        assert!(conv_relu_nhwc(&x, &w, &b, 9, 2).is_err());
    }
}
