//! In-place element-wise updates for optimizers and target networks on the CPU.
//!
//! Written with candle's tensor ops, one Adam step on one parameter is about a dozen
//! ops, each allocating and filling a new buffer; SAC's update touches some 60
//! parameter tensors, so on 2 cores the optimizers cost more than the networks. Each
//! function here is one pass over the buffers through candle's in-place custom ops:
//! no allocation, no autograd graph. They take contiguous f32 CPU tensors of equal
//! size ([`supported`]); the optimizers keep their tensor-op form for other devices.

use candle_core::{CpuStorage, DType, InplaceOp2, InplaceOp3, Layout, Result, Tensor, bail};

/// Whether the fused kernels apply to this tensor (f32 on the CPU).
pub fn supported(t: &Tensor) -> bool {
    t.device().is_cpu() && t.dtype() == DType::F32
}

fn slice<'a>(s: &'a CpuStorage, l: &Layout, op: &str) -> Result<&'a [f32]> {
    let CpuStorage::F32(v) = s else {
        bail!("{op}: expects f32 tensors")
    };
    let Some((a, b)) = l.contiguous_offsets() else {
        bail!("{op}: expects contiguous tensors")
    };
    Ok(&v[a..b])
}

fn slice_mut<'a>(s: &'a mut CpuStorage, l: &Layout, op: &str) -> Result<&'a mut [f32]> {
    let CpuStorage::F32(v) = s else {
        bail!("{op}: expects f32 tensors")
    };
    let Some((a, b)) = l.contiguous_offsets() else {
        bail!("{op}: expects contiguous tensors")
    };
    Ok(&mut v[a..b])
}

fn same_len(op: &str, a: usize, b: usize) -> Result<()> {
    if a != b {
        bail!("{op}: {a} elements against {b}")
    }
    Ok(())
}

/// dst ← a·dst + b·f(src), f = identity or square.
struct ScaleAdd {
    a: f32,
    b: f32,
    square: bool,
}

impl InplaceOp2 for ScaleAdd {
    fn name(&self) -> &'static str {
        "scale-add"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<()> {
        let src = slice(s2, l2, self.name())?;
        let dst = slice_mut(s1, l1, self.name())?;
        same_len(self.name(), dst.len(), src.len())?;
        let (a, b) = (self.a, self.b);
        if self.square {
            dst.iter_mut()
                .zip(src)
                .for_each(|(d, s)| *d = a * *d + b * s * s);
        } else {
            dst.iter_mut()
                .zip(src)
                .for_each(|(d, s)| *d = a * *d + b * s);
        }
        Ok(())
    }
}

/// dst ← a·dst + b·src.
pub fn scale_add(dst: &Tensor, src: &Tensor, a: f64, b: f64) -> Result<()> {
    dst.inplace_op2(
        &src.contiguous()?,
        &ScaleAdd {
            a: a as f32,
            b: b as f32,
            square: false,
        },
    )
}

/// dst ← a·dst + b·src².
pub fn scale_add_square(dst: &Tensor, src: &Tensor, a: f64, b: f64) -> Result<()> {
    dst.inplace_op2(
        &src.contiguous()?,
        &ScaleAdd {
            a: a as f32,
            b: b as f32,
            square: true,
        },
    )
}

/// p ← p − lr · (m/c₁) / (√(v/c₂) + ε): Adam's parameter step from its moments.
struct AdamApply {
    lr: f32,
    inv_c1: f32,
    inv_c2: f32,
    eps: f32,
}

impl InplaceOp3 for AdamApply {
    fn name(&self) -> &'static str {
        "adam-apply"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<()> {
        let m = slice(s2, l2, self.name())?;
        let v = slice(s3, l3, self.name())?;
        let p = slice_mut(s1, l1, self.name())?;
        same_len(self.name(), p.len(), m.len())?;
        same_len(self.name(), p.len(), v.len())?;
        for ((p, m), v) in p.iter_mut().zip(m).zip(v) {
            *p -= self.lr * (m * self.inv_c1) / ((v * self.inv_c2).sqrt() + self.eps);
        }
        Ok(())
    }
}

/// Adam's parameter step `p ← p − lr·(m/c₁)/(√(v/c₂) + ε)` in place.
pub fn adam_apply(
    p: &Tensor,
    m: &Tensor,
    v: &Tensor,
    lr: f64,
    c1: f64,
    c2: f64,
    eps: f64,
) -> Result<()> {
    p.inplace_op3(
        m,
        v,
        &AdamApply {
            lr: lr as f32,
            inv_c1: (1.0 / c1) as f32,
            inv_c2: (1.0 / c2) as f32,
            eps: eps as f32,
        },
    )
}

/// b ← μ·b + g + λ·p: SGD's momentum buffer with weight decay folded in.
struct Momentum {
    mu: f32,
    decay: f32,
}

impl InplaceOp3 for Momentum {
    fn name(&self) -> &'static str {
        "momentum"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<()> {
        let g = slice(s2, l2, self.name())?;
        let p = slice(s3, l3, self.name())?;
        let b = slice_mut(s1, l1, self.name())?;
        same_len(self.name(), b.len(), g.len())?;
        same_len(self.name(), b.len(), p.len())?;
        for ((b, g), p) in b.iter_mut().zip(g).zip(p) {
            *b = self.mu * *b + g + self.decay * p;
        }
        Ok(())
    }
}

/// b ← μ·b + g + λ·p in place.
pub fn momentum(b: &Tensor, g: &Tensor, p: &Tensor, mu: f64, decay: f64) -> Result<()> {
    b.inplace_op3(
        &g.contiguous()?,
        p,
        &Momentum {
            mu: mu as f32,
            decay: decay as f32,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn t(v: &[f32]) -> Tensor {
        Tensor::new(v, &Device::Cpu).unwrap()
    }

    fn vals(t: &Tensor) -> Vec<f32> {
        t.to_vec1::<f32>().unwrap()
    }

    #[test]
    fn kernels_match_their_formulas() {
        let d = t(&[1.0, -2.0]);
        scale_add(&d, &t(&[3.0, 4.0]), 0.5, 2.0).unwrap();
        assert_eq!(vals(&d), [6.5, 7.0]);
        scale_add_square(&d, &t(&[3.0, -1.0]), 1.0, 0.1).unwrap();
        assert!((vals(&d)[0] - 7.4).abs() < 1e-6 && (vals(&d)[1] - 7.1).abs() < 1e-6);

        let p = t(&[1.0]);
        adam_apply(&p, &t(&[0.2]), &t(&[0.04]), 0.1, 0.5, 0.25, 0.0).unwrap();
        // m̂ = 0.4, √v̂ = 0.4: p − 0.1·1.
        assert!((vals(&p)[0] - 0.9).abs() < 1e-6);

        let b = t(&[1.0]);
        momentum(&b, &t(&[0.5]), &t(&[2.0]), 0.9, 0.1).unwrap();
        assert!((vals(&b)[0] - (0.9 + 0.5 + 0.2)).abs() < 1e-6);
    }

    #[test]
    fn mismatched_sizes_and_views_are_refused() {
        let d = t(&[1.0, 2.0]);
        assert!(scale_add(&d, &t(&[1.0]), 1.0, 1.0).is_err());
        let m = Tensor::new(&[[1f32, 2.0], [3.0, 4.0]], &Device::Cpu).unwrap();
        let column = m.narrow(1, 0, 1).unwrap();
        let ones = Tensor::ones((2, 1), DType::F32, &Device::Cpu).unwrap();
        assert!(scale_add(&column, &ones, 1.0, 1.0).is_err());
        assert_eq!(m.to_vec2::<f32>().unwrap(), [[1.0, 2.0], [3.0, 4.0]]);
    }
}
