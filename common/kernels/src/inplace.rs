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

/// The f32 elements of a contiguous CPU tensor (also the fused ReLU's input check).
pub fn f32_contiguous<'a>(s: &'a CpuStorage, l: &Layout, op: &str) -> Result<&'a [f32]> {
    let CpuStorage::F32(v) = s else {
        bail!("{op}: expects f32 tensors")
    };
    let Some((a, b)) = l.contiguous_offsets() else {
        bail!("{op}: expects contiguous tensors")
    };
    Ok(&v[a..b])
}

/// The f32 elements of a contiguous CPU tensor (copied to contiguous first if need
/// be), handed to `f` (custom ops' backward passes read their inputs so).
pub fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let t = t.contiguous()?;
    let (s, l) = t.storage_and_layout();
    match &*s {
        candle_core::Storage::Cpu(c) => f(f32_contiguous(c, l, "with_f32")?),
        _ => bail!("expects a CPU tensor"),
    }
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

/// `dst[i] = f(dst[i], src[i])` over two equal-sized buffers.
struct Binary<F> {
    name: &'static str,
    f: F,
}

impl<F: Fn(&mut f32, f32)> InplaceOp2 for Binary<F> {
    fn name(&self) -> &'static str {
        self.name
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<()> {
        let src = f32_contiguous(s2, l2, self.name)?;
        let dst = slice_mut(s1, l1, self.name)?;
        same_len(self.name, dst.len(), src.len())?;
        dst.iter_mut().zip(src).for_each(|(d, s)| (self.f)(d, *s));
        Ok(())
    }
}

/// `dst[i] = f(dst[i], a[i], b[i])` over three equal-sized buffers.
struct Ternary<F> {
    name: &'static str,
    f: F,
}

impl<F: Fn(&mut f32, f32, f32)> InplaceOp3 for Ternary<F> {
    fn name(&self) -> &'static str {
        self.name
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
        let a = f32_contiguous(s2, l2, self.name)?;
        let b = f32_contiguous(s3, l3, self.name)?;
        let dst = slice_mut(s1, l1, self.name)?;
        same_len(self.name, dst.len(), a.len())?;
        same_len(self.name, dst.len(), b.len())?;
        for ((d, a), b) in dst.iter_mut().zip(a).zip(b) {
            (self.f)(d, *a, *b);
        }
        Ok(())
    }
}

/// dst ← a·dst + b·src.
pub fn scale_add(dst: &Tensor, src: &Tensor, a: f64, b: f64) -> Result<()> {
    let (a, b) = (a as f32, b as f32);
    let f = move |d: &mut f32, s: f32| *d = a * *d + b * s;
    dst.inplace_op2(
        &src.contiguous()?,
        &Binary {
            name: "scale-add",
            f,
        },
    )
}

/// dst ← a·dst + b·src².
pub fn scale_add_square(dst: &Tensor, src: &Tensor, a: f64, b: f64) -> Result<()> {
    let (a, b) = (a as f32, b as f32);
    let f = move |d: &mut f32, s: f32| *d = a * *d + b * s * s;
    dst.inplace_op2(
        &src.contiguous()?,
        &Binary {
            name: "scale-add-square",
            f,
        },
    )
}

/// Adam's parameter step from its moments, `p ← p − lr·(m/c₁)/(√(v/c₂) + ε)`, in place.
pub fn adam_apply(
    p: &Tensor,
    m: &Tensor,
    v: &Tensor,
    lr: f64,
    c1: f64,
    c2: f64,
    eps: f64,
) -> Result<()> {
    let (lr, inv_c1, inv_c2, eps) = (lr as f32, (1.0 / c1) as f32, (1.0 / c2) as f32, eps as f32);
    let f =
        move |p: &mut f32, m: f32, v: f32| *p -= lr * (m * inv_c1) / ((v * inv_c2).sqrt() + eps);
    p.inplace_op3(
        m,
        v,
        &Ternary {
            name: "adam-apply",
            f,
        },
    )
}

/// SGD's momentum buffer with weight decay folded in, `b ← μ·b + g + λ·p`, in place.
pub fn momentum(b: &Tensor, g: &Tensor, p: &Tensor, mu: f64, decay: f64) -> Result<()> {
    let (mu, decay) = (mu as f32, decay as f32);
    let f = move |b: &mut f32, g: f32, p: f32| *b = mu * *b + g + decay * p;
    b.inplace_op3(
        &g.contiguous()?,
        p,
        &Ternary {
            name: "momentum",
            f,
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
