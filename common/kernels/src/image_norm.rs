//! Per-image BatchNorm (statistics of each image and channel over its pixels, then
//! the per-channel scale and shift) as one CPU op with a one-op backward.
//!
//! Written with candle's ops, the forward is about eight passes over the activation
//! and the backward some twenty, each allocating; in DenseNet-121 those elementwise
//! passes took more time than the convolutions' matmuls. Here the forward is one op
//! that reads `x` twice and writes `y` once, and the backward one op that returns the
//! standard BatchNorm gradients per (image, channel) group:
//! dβ = Σ dy, dγ = Σ dy·x̂, dx = γ/σ · (dy − mean(dy) − x̂·mean(dy·x̂)).
//! Either op can apply the ReLU that follows every DenseNet BatchNorm but the last,
//! its backward then masking dy by y > 0 first.
//!
//! [`channel_affine`] is the running-statistics (eval) form: x·s + t per channel, with
//! the same optional ReLU, one pass each way.

use super::inplace::{f32_contiguous, with_f32};
use super::reduce;
use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor, bail};

/// The fused op over (x (N, C, H, W), γ (C), β (C)).
struct ImageNorm {
    eps: f32,
    relu: bool,
}

/// Mean and biased variance of each run of `len` values.
fn group_mean_var(x: &[f32], len: usize) -> impl Iterator<Item = (f32, f32)> + '_ {
    x.chunks_exact(len).map(move |g| {
        let mean = reduce::sum(g) / len as f32;
        (mean, reduce::sum_sq_dev(g, mean) / len as f32)
    })
}

/// Mean and 1/σ of each run of `len` values.
fn group_stats(x: &[f32], len: usize, eps: f32) -> Vec<(f32, f32)> {
    group_mean_var(x, len)
        .map(|(mean, var)| (mean, 1.0 / (var + eps).sqrt()))
        .collect()
}

fn dims(l: &Layout, op: &str) -> Result<(usize, usize, usize)> {
    let &[n, c, h, w] = l.dims() else {
        bail!("{op}: expects (N, C, H, W), got {:?}", l.dims())
    };
    Ok((n, c, h * w))
}

type Input<'a> = (&'a CpuStorage, &'a Layout);

/// The inputs of a per-channel op: x (N, C, H, W) and two per-channel vectors (C).
struct PerChannel<'a> {
    /// (N, C, H·W).
    dims: (usize, usize, usize),
    x: &'a [f32],
    a: &'a [f32],
    b: &'a [f32],
}

fn per_channel_inputs<'a>(
    op: &str,
    (s1, l1): Input<'a>,
    (s2, l2): Input<'a>,
    (s3, l3): Input<'a>,
) -> Result<PerChannel<'a>> {
    let dims = dims(l1, op)?;
    let x = f32_contiguous(s1, l1, op)?;
    let a = f32_contiguous(s2, l2, op)?;
    let b = f32_contiguous(s3, l3, op)?;
    if a.len() != dims.1 || b.len() != dims.1 {
        bail!(
            "{op}: {} channels, {} scales, {} shifts",
            dims.1,
            a.len(),
            b.len()
        )
    }
    Ok(PerChannel { dims, x, a, b })
}

impl CustomOp3 for ImageNorm {
    fn name(&self) -> &'static str {
        "image-norm"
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
        let PerChannel {
            dims: (n, c, hw),
            x,
            a: gamma,
            b: beta,
        } = per_channel_inputs(self.name(), (s1, l1), (s2, l2), (s3, l3))?;
        let mut y = vec![0f32; n * c * hw];
        for (i, ((xs, ys), (mean, inv))) in x
            .chunks_exact(hw)
            .zip(y.chunks_exact_mut(hw))
            .zip(group_stats(x, hw, self.eps))
            .enumerate()
        {
            let (g, b) = (gamma[i % c] * inv, beta[i % c]);
            for (y, x) in ys.iter_mut().zip(xs) {
                *y = (x - mean) * g + b;
            }
            if self.relu {
                ys.iter_mut().for_each(|y| *y = y.max(0.0));
            }
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        _beta: &Tensor,
        y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (n, c, h, w) = x.dims4()?;
        let hw = h * w;
        let gs = gamma.to_vec1::<f32>()?;
        let mut dx = vec![0f32; n * c * hw];
        let (mut dgamma, mut dbeta) = (vec![0f32; c], vec![0f32; c]);
        // dy, masked by the ReLU's y > 0 when there is one.
        let masked = if self.relu {
            Some(with_f32(y, |y| {
                with_f32(dy, |dy| {
                    Ok(y.iter()
                        .zip(dy)
                        .map(|(y, g)| if *y > 0.0 { *g } else { 0.0 })
                        .collect::<Vec<f32>>())
                })
            })?)
        } else {
            None
        };
        let mut body = |xs: &[f32], dys: &[f32]| -> Result<()> {
            if xs.len() != dys.len() || xs.len() != n * c * hw {
                bail!("image-norm: {} inputs, {} gradients", xs.len(), dys.len())
            }
            for (i, (((xs, dys), dxs), (mean, inv))) in xs
                .chunks_exact(hw)
                .zip(dys.chunks_exact(hw))
                .zip(dx.chunks_exact_mut(hw))
                .zip(group_stats(xs, hw, self.eps))
                .enumerate()
            {
                // Σ dy·x̂ = (Σ dy·x − μ·Σ dy)/σ
                let sum_dy = reduce::sum(dys);
                let sum_dy_xhat = (reduce::dot(dys, xs) - mean * sum_dy) * inv;
                dbeta[i % c] += sum_dy;
                dgamma[i % c] += sum_dy_xhat;
                let (m_dy, m_dy_xhat) = (sum_dy / hw as f32, sum_dy_xhat / hw as f32);
                let k = gs[i % c] * inv;
                for ((dx, x), dy) in dxs.iter_mut().zip(xs).zip(dys) {
                    *dx = k * (dy - m_dy - (x - mean) * inv * m_dy_xhat);
                }
            }
            Ok(())
        };
        with_f32(x, |xs| match &masked {
            Some(m) => body(xs, m),
            None => with_f32(dy, |dys| body(xs, dys)),
        })?;
        let d = x.device();
        Ok((
            Some(Tensor::from_vec(dx, (n, c, h, w), d)?),
            Some(Tensor::from_vec(dgamma, c, d)?),
            Some(Tensor::from_vec(dbeta, c, d)?),
        ))
    }
}

/// Whether [`image_norm`] applies (f32 on the CPU).
pub fn supported(x: &Tensor) -> bool {
    x.device().is_cpu() && x.dtype() == candle_core::DType::F32
}

/// γ·(x − μ)/√(σ² + ε) + β with μ, σ² of each image and channel of `x` (N, C, H, W),
/// then max(·, 0) if `relu`.
pub fn image_norm(
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    eps: f64,
    relu: bool,
) -> Result<Tensor> {
    x.contiguous()?.apply_op3(
        &gamma.contiguous()?,
        &beta.contiguous()?,
        ImageNorm {
            eps: eps as f32,
            relu,
        },
    )
}

/// x·s + t per channel of `x` (N, C, H, W), s and t (C); then max(·, 0) if `relu`.
/// Differentiable in all three.
pub fn channel_affine(x: &Tensor, scale: &Tensor, shift: &Tensor, relu: bool) -> Result<Tensor> {
    x.contiguous()?.apply_op3(
        &scale.contiguous()?,
        &shift.contiguous()?,
        ChannelAffine { relu },
    )
}

struct ChannelAffine {
    relu: bool,
}

impl CustomOp3 for ChannelAffine {
    fn name(&self) -> &'static str {
        "channel-affine"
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
        let PerChannel {
            dims: (_, c, hw),
            x,
            a: scale,
            b: shift,
        } = per_channel_inputs(self.name(), (s1, l1), (s2, l2), (s3, l3))?;
        let mut y = vec![0f32; x.len()];
        for (i, (ys, xs)) in y.chunks_exact_mut(hw).zip(x.chunks_exact(hw)).enumerate() {
            let (s, t) = (scale[i % c], shift[i % c]);
            for (y, x) in ys.iter_mut().zip(xs) {
                let v = x * s + t;
                *y = if self.relu { v.max(0.0) } else { v };
            }
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        scale: &Tensor,
        _shift: &Tensor,
        y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (n, c, h, w) = x.dims4()?;
        let hw = h * w;
        let s = scale.to_vec1::<f32>()?;
        let mut dx = vec![0f32; n * c * hw];
        let (mut ds, mut dt) = (vec![0f32; c], vec![0f32; c]);
        with_f32(x, |xs| {
            with_f32(y, |ys| {
                with_f32(dy, |dys| {
                    if xs.len() != dys.len() || ys.len() != dys.len() || xs.len() != dx.len() {
                        bail!(
                            "channel-affine: {} inputs, {} gradients",
                            xs.len(),
                            dys.len()
                        )
                    }
                    for (i, (((dxs, xs), ys), dys)) in dx
                        .chunks_exact_mut(hw)
                        .zip(xs.chunks_exact(hw))
                        .zip(ys.chunks_exact(hw))
                        .zip(dys.chunks_exact(hw))
                        .enumerate()
                    {
                        // The gradient after the ReLU's mask, its sums, then ·s.
                        for ((dx, y), g) in dxs.iter_mut().zip(ys).zip(dys) {
                            *dx = if !self.relu || *y > 0.0 { *g } else { 0.0 };
                        }
                        let (sum_g, sum_gx) = (reduce::sum(dxs), reduce::dot(dxs, xs));
                        let k = s[i % c];
                        dxs.iter_mut().for_each(|d| *d *= k);
                        dt[i % c] += sum_g;
                        ds[i % c] += sum_gx;
                    }
                    Ok(())
                })
            })
        })?;
        let d = x.device();
        Ok((
            Some(Tensor::from_vec(dx, (n, c, h, w), d)?),
            Some(Tensor::from_vec(ds, c, d)?),
            Some(Tensor::from_vec(dt, c, d)?),
        ))
    }
}

/// Each image and channel's mean and (biased) variance, (N, C) each, without a graph.
pub fn image_stats(x: &Tensor) -> Result<(Tensor, Tensor)> {
    let (n, c, h, w) = x.dims4()?;
    let xs = x.detach().flatten_all()?.to_vec1::<f32>()?;
    let hw = h * w;
    let (mean, var): (Vec<f32>, Vec<f32>) = group_mean_var(&xs, hw).unzip();
    let d = x.device();
    Ok((
        Tensor::from_vec(mean, (n, c), d)?,
        Tensor::from_vec(var, (n, c), d)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::im2col::max_abs_diff;
    use candle_core::{D, Device, Var};

    fn reference(x: &Tensor, g: &Tensor, b: &Tensor) -> Tensor {
        let (n, c, h, w) = x.dims4().unwrap();
        let flat = x.reshape((n, c, h * w)).unwrap();
        let mean = flat.mean_keepdim(D::Minus1).unwrap();
        let centred = flat.broadcast_sub(&mean).unwrap();
        let var = centred.sqr().unwrap().mean_keepdim(D::Minus1).unwrap();
        centred
            .broadcast_div(&(var + 1e-5).unwrap().sqrt().unwrap())
            .unwrap()
            .reshape((n, c, h, w))
            .unwrap()
            .broadcast_mul(&g.reshape((1, c, 1, 1)).unwrap())
            .unwrap()
            .broadcast_add(&b.reshape((1, c, 1, 1)).unwrap())
            .unwrap()
    }

    /// Forward values and the gradients of all three inputs of `ours` and `theirs`
    /// under one random weighting of the output agree.
    fn same_values_and_gradients(ours: &Tensor, theirs: &Tensor, vars: [&Var; 3]) {
        assert!(max_abs_diff(ours, theirs) < 1e-5, "forward");
        let wts = Tensor::randn(0f32, 1.0, ours.dims(), &Device::Cpu).unwrap();
        let grads = |t: &Tensor| (t * &wts).unwrap().sum_all().unwrap().backward().unwrap();
        let (go, gt) = (grads(ours), grads(theirs));
        for v in vars {
            let diff = max_abs_diff(go.get(v).unwrap(), gt.get(v).unwrap());
            assert!(diff < 1e-4, "gradient differs by {diff}");
        }
    }

    #[test]
    fn forward_and_gradients_match_the_op_by_op_form() {
        let d = Device::Cpu;
        let x =
            Var::from_tensor(&(Tensor::randn(0f32, 2.0, (2, 3, 4, 5), &d).unwrap() + 1.0).unwrap())
                .unwrap();
        let g = Var::new(&[0.5f32, 1.5, -1.0], &d).unwrap();
        let b = Var::new(&[0.1f32, -0.2, 0.3], &d).unwrap();
        for relu in [false, true] {
            let ours = image_norm(&x, &g, &b, 1e-5, relu).unwrap();
            let theirs = reference(&x, &g, &b);
            let theirs = if relu { theirs.relu().unwrap() } else { theirs };
            same_values_and_gradients(&ours, &theirs, [&x, &g, &b]);
        }
        let (mean, var) = image_stats(&x).unwrap();
        let m = x.flatten_from(2).unwrap().mean(D::Minus1).unwrap();
        assert!(max_abs_diff(&mean, &m) < 1e-6);
        assert_eq!(var.dims(), &[2, 3]);
    }

    #[test]
    fn channel_affine_matches_broadcast_ops() {
        let d = Device::Cpu;
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 3, 4, 5), &d).unwrap()).unwrap();
        let s = Var::new(&[0.5f32, 1.5, -1.0], &d).unwrap();
        let t = Var::new(&[0.1f32, -0.2, 0.3], &d).unwrap();
        for relu in [false, true] {
            let ours = channel_affine(&x, &s, &t, relu).unwrap();
            let theirs = x
                .broadcast_mul(&s.reshape((1, 3, 1, 1)).unwrap())
                .unwrap()
                .broadcast_add(&t.reshape((1, 3, 1, 1)).unwrap())
                .unwrap();
            let theirs = if relu { theirs.relu().unwrap() } else { theirs };
            same_values_and_gradients(&ours, &theirs, [&x, &s, &t]);
        }
        let wrong = Tensor::ones(2, candle_core::DType::F32, &d).unwrap();
        assert!(channel_affine(&x, &wrong, &t, false).is_err());
    }

    #[test]
    fn bad_shapes_are_refused() {
        let d = Device::Cpu;
        let x = Tensor::zeros((1, 2, 3, 3), candle_core::DType::F32, &d).unwrap();
        let g = Tensor::ones(3, candle_core::DType::F32, &d).unwrap();
        assert!(image_norm(&x, &g, &g, 1e-5, false).is_err());
    }
}
