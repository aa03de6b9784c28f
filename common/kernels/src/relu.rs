//! ReLU as one custom op on the CPU, with a one-op backward.
//!
//! Candle's `relu` backward builds the mask from four ops (a zero tensor, a
//! comparison, a dtype conversion, a product) before accumulating; in the SAC update,
//! with ReLU after every hidden layer, those small allocations cost more than the
//! activations themselves. Here the backward is `grad · [y > 0]` in one pass over
//! the output `y`. Off the CPU it is candle's `relu`.

use super::inplace::f32_contiguous;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor, bail};

struct Relu;

struct ReluGrad;

impl CustomOp1 for Relu {
    fn name(&self) -> &'static str {
        "relu-fused"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_contiguous(s, l, self.name())?;
        let y: Vec<f32> = x.iter().map(|v| v.max(0.0)).collect();
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(
            res.apply_op2_no_bwd(&grad_res.contiguous()?, &ReluGrad)?,
        ))
    }
}

impl CustomOp2 for ReluGrad {
    fn name(&self) -> &'static str {
        "relu-fused-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let y = f32_contiguous(s1, l1, self.name())?;
        let g = f32_contiguous(s2, l2, self.name())?;
        if y.len() != g.len() {
            bail!(
                "{}: {} outputs, {} gradients",
                self.name(),
                y.len(),
                g.len()
            )
        }
        let out: Vec<f32> = y
            .iter()
            .zip(g)
            .map(|(y, g)| if *y > 0.0 { *g } else { 0.0 })
            .collect();
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// max(x, 0), fused on the CPU for contiguous f32 tensors.
pub fn relu(x: &Tensor) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op1(Relu)
    } else {
        x.relu()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn forward_and_gradient_match_candles_relu() {
        let d = Device::Cpu;
        let v = Var::new(&[[-1.5f32, 0.0, 2.0], [0.5, -0.1, 3.0]], &d).unwrap();
        let w = Tensor::new(&[[1f32, 2.0, 3.0], [4.0, 5.0, 6.0]], &d).unwrap();
        let ours = relu(v.as_tensor()).unwrap();
        let theirs = v.as_tensor().relu().unwrap();
        assert_eq!(
            ours.to_vec2::<f32>().unwrap(),
            theirs.to_vec2::<f32>().unwrap()
        );
        let g_ours = (ours * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let g_theirs = (theirs * &w)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let g = |s: &candle_core::backprop::GradStore| s.get(&v).unwrap().to_vec2::<f32>().unwrap();
        // Candle passes the gradient at x = 0 (mask x ≥ 0); ours, like PyTorch, does not.
        assert_eq!(g(&g_ours), [[0.0, 0.0, 3.0], [4.0, 0.0, 6.0]]);
        assert_eq!(g(&g_theirs), [[0.0, 2.0, 3.0], [4.0, 0.0, 6.0]]);
    }
}
