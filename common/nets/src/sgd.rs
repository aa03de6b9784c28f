//! SGD with momentum and weight decay, PyTorch's semantics (candle's `SGD` has
//! neither): g ← ∇ + λ·p; b ← μ·b + g (b = g on the first step); p ← p − lr·b.

use super::inplace;
use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SgdParams {
    pub lr: f64,
    pub momentum: f64,
    pub weight_decay: f64,
}

/// The optimizer over named parameters; its momentum buffers are saved in checkpoints.
pub struct Sgd {
    params: Vec<(String, Var)>,
    pub hp: SgdParams,
    buffers: BTreeMap<String, Tensor>,
}

impl Sgd {
    pub fn new(params: Vec<(String, Var)>, hp: SgdParams) -> Self {
        Self {
            params,
            hp,
            buffers: BTreeMap::new(),
        }
    }

    /// One step with the gradients in `grads`; parameters without a gradient keep their
    /// value and momentum (PyTorch skips them too).
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        for (name, var) in &self.params {
            let Some(g) = grads.get(var) else { continue };
            if inplace::supported(var) && self.hp.momentum != 0.0 {
                // In place (see `inplace`). A buffer starting at 0 gives b = g + λ·p on
                // the first step, as PyTorch.
                let b = match self.buffers.get(name) {
                    Some(b) => b.clone(),
                    None => {
                        let b = var.zeros_like()?;
                        self.buffers.insert(name.clone(), b.clone());
                        b
                    }
                };
                inplace::momentum(&b, g, var, self.hp.momentum, self.hp.weight_decay)?;
                inplace::scale_add(var, &b, 1.0, -self.hp.lr)?;
                continue;
            }
            // Detached: a gradient (and anything computed from a variable) carries its
            // backprop graph, and a momentum buffer built from it would keep every
            // earlier step's graph alive — memory that grows with each update.
            let mut g = g.detach();
            if self.hp.weight_decay != 0.0 {
                g = (g + (var.as_tensor() * self.hp.weight_decay)?)?;
            }
            let b = match self.buffers.get(name) {
                Some(b) if self.hp.momentum != 0.0 => ((b * self.hp.momentum)? + &g)?,
                _ => g,
            };
            var.set(&(var.as_tensor() - (&b * self.hp.lr)?)?)?;
            if self.hp.momentum != 0.0 {
                self.buffers.insert(name.clone(), b.detach());
            }
        }
        Ok(())
    }

    /// Momentum buffers by parameter name (for checkpoints).
    pub fn state(&self) -> &BTreeMap<String, Tensor> {
        &self.buffers
    }

    /// Restores momentum buffers; names must be parameters of this optimizer with the
    /// same shapes.
    pub fn load_state(
        &mut self,
        state: BTreeMap<String, Tensor>,
    ) -> std::result::Result<(), String> {
        let mut buffers = BTreeMap::new();
        for (name, t) in state {
            let Some((_, v)) = self.params.iter().find(|(n, _)| *n == name) else {
                return Err(format!("optimizer state for unknown parameter `{name}`"));
            };
            if v.dims() != t.dims() {
                return Err(format!(
                    "optimizer state `{name}` has shape {:?}, the parameter {:?}",
                    t.dims(),
                    v.dims()
                ));
            }
            // Own contiguous storage on the parameter's device: CPU buffers are
            // updated in place.
            let t = t
                .to_device(v.device())
                .and_then(|t| t.to_dtype(v.dtype()))
                .and_then(|t| t.contiguous())
                .and_then(|t| t.copy())
                .map_err(|e| format!("optimizer state `{name}`: {e}"))?;
            buffers.insert(name, t);
        }
        self.buffers = buffers;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// Two steps by hand: p = 1, ∇ = 2p (loss p²), lr 0.1, μ 0.9, λ 0.01.
    #[test]
    fn momentum_buffers_do_not_keep_the_autograd_graph() {
        let p = Var::new(&[0.5f32, 1.5], &candle_core::Device::Cpu).unwrap();
        let hp = SgdParams {
            lr: 0.1,
            momentum: 0.9,
            weight_decay: 0.01,
        };
        let mut opt = Sgd::new(vec![("p".into(), p.clone())], hp);
        for _ in 0..3 {
            let loss = (p.as_tensor() * p.as_tensor()).unwrap().sum_all().unwrap();
            opt.step(&loss.backward().unwrap()).unwrap();
        }
        assert!(opt.state().values().all(|t| !t.track_op()));
    }

    #[test]
    fn matches_pytorch_formula() {
        let p = Var::new(&[1.0f32], &Device::Cpu).unwrap();
        let mut opt = Sgd::new(
            vec![("p".into(), p.clone())],
            SgdParams {
                lr: 0.1,
                momentum: 0.9,
                weight_decay: 0.01,
            },
        );
        let (mut pv, mut b) = (1.0f64, 0.0f64);
        for i in 0..3 {
            let loss = p.sqr().unwrap().sum_all().unwrap();
            opt.step(&loss.backward().unwrap()).unwrap();
            let g = 2.0 * pv + 0.01 * pv;
            b = if i == 0 { g } else { 0.9 * b + g };
            pv -= 0.1 * b;
            let got = p.to_vec1::<f32>().unwrap()[0] as f64;
            assert!((got - pv).abs() < 1e-6, "step {i}: {got} vs {pv}");
        }
    }
}
