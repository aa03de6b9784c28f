//! A fully connected layer, `y = x·Wᵀ + b` with an optional ReLU, as one CPU op.
//!
//! The SAC networks are mostly small linear layers, and through candle's ops each one
//! costs a matmul, a broadcast bias add, a ReLU and, backward, gradients for both
//! matmul operands (also for inputs that need none, like the state vector), each
//! started from a zeroed tensor and added into. Here forward is one [`sgemm`] with the
//! bias and ReLU applied in place, and backward computes only the gradients that are
//! needed: the input's when it tracks one, the weights' unless they enter frozen.
//!
//! The weights are `candle_nn::linear`'s (same names, shapes and initialisation), so
//! checkpoints are unchanged. Off the CPU, or for other than 2-D f32 inputs, the layer
//! is candle's `Linear`.

use super::inplace::{f32_contiguous, with_f32};
use super::sgemm::{MatRef, sgemm};
use candle_core::{CpuStorage, CustomOp3, DType, Layout, Result, Shape, Tensor, bail};
use candle_nn::{Linear, Module, VarBuilder};

/// A linear layer with a fused CPU path.
pub struct Dense {
    linear: Linear,
}

impl Dense {
    pub fn new(inputs: usize, outputs: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            linear: candle_nn::linear(inputs, outputs, vb)?,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_with(x, false, false)
    }

    /// relu(x·Wᵀ + b).
    pub fn forward_relu(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_with(x, true, false)
    }

    /// `relu`: apply a ReLU; `frozen`: the weights enter as constants (a backward pass
    /// computes the input's gradient only).
    pub fn forward_with(&self, x: &Tensor, relu: bool, frozen: bool) -> Result<Tensor> {
        let (w, b) = (self.linear.weight(), self.linear.bias());
        let (w, b) = if frozen {
            (w.detach(), b.map(|b| b.detach()))
        } else {
            (w.clone(), b.cloned())
        };
        match b {
            Some(b) if fused(x) => dense(x, &w, &b, WeightLayout::OutIn, relu),
            b => {
                let y = Linear::new(w, b).forward(x)?;
                if relu { super::relu::relu(&y) } else { Ok(y) }
            }
        }
    }
}

/// Whether [`dense`] can run a layer on `x`: a 2-D f32 CPU tensor.
pub fn fused(x: &Tensor) -> bool {
    x.device().is_cpu() && x.dtype() == DType::F32 && x.rank() == 2
}

/// How a weight matrix is stored.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum WeightLayout {
    /// (outputs, inputs), as `candle_nn::Linear`.
    OutIn,
    /// (inputs, outputs).
    InOut,
}

/// `x·W + b` (W as stored by `layout`), then a ReLU if `relu`, for a 2-D f32 CPU `x`
/// (see [`fused`]); differentiable in all three, with the gradients of `x` and `W`
/// computed only when they track one.
pub fn dense(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    layout: WeightLayout,
    relu: bool,
) -> Result<Tensor> {
    let op = DenseOp {
        relu,
        layout,
        input_grad: x.track_op(),
        weight_grad: w.track_op(),
    };
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)
}

struct DenseOp {
    relu: bool,
    layout: WeightLayout,
    input_grad: bool,
    weight_grad: bool,
}

impl DenseOp {
    /// (inputs, outputs) of a weight of `dims`.
    fn in_out(&self, dims: (usize, usize)) -> (usize, usize) {
        match self.layout {
            WeightLayout::OutIn => (dims.1, dims.0),
            WeightLayout::InOut => dims,
        }
    }

    /// The weight as the (inputs × outputs) matrix W of `x·W`.
    fn matrix<'a>(&self, w: &'a [f32], inputs: usize, outputs: usize) -> MatRef<'a> {
        match self.layout {
            WeightLayout::OutIn => MatRef::rows(w, outputs, inputs).t(),
            WeightLayout::InOut => MatRef::rows(w, inputs, outputs),
        }
    }
}

impl CustomOp3 for DenseOp {
    fn name(&self) -> &'static str {
        "dense"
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
        let (n, inputs) = l1.shape().dims2()?;
        let (w_in, outputs) = self.in_out(l2.shape().dims2()?);
        if w_in != inputs || bias.len() != outputs {
            bail!(
                "dense: a ({n}, {inputs}) input, a {:?} weight and {} biases",
                l2.shape().dims(),
                bias.len()
            )
        }
        let mut y = vec![0f32; n * outputs];
        sgemm(
            &mut y,
            false,
            MatRef::rows(x, n, inputs),
            self.matrix(w, inputs, outputs),
        )?;
        for row in y.chunks_exact_mut(outputs) {
            for (v, b) in row.iter_mut().zip(bias) {
                *v += b;
                if self.relu {
                    *v = v.max(0.0);
                }
            }
        }
        Ok((CpuStorage::F32(y), Shape::from((n, outputs))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _bias: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (n, inputs) = x.dims2()?;
        let (_, outputs) = self.in_out(w.dims2()?);
        let dev = x.device();
        let gz = if self.relu {
            with_f32(res, |y| {
                with_f32(grad, |g| {
                    Ok(y.iter()
                        .zip(g)
                        .map(|(y, g)| if *y > 0.0 { *g } else { 0.0 })
                        .collect::<Vec<f32>>())
                })
            })?
        } else {
            grad.contiguous()?.flatten_all()?.to_vec1::<f32>()?
        };
        if gz.len() != n * outputs {
            bail!(
                "dense: {} gradients for a ({n}, {outputs}) output",
                gz.len()
            )
        }
        let g = MatRef::rows(&gz, n, outputs);
        let dx = if self.input_grad {
            let mut dx = vec![0f32; n * inputs];
            // dx = g · Wᵀ
            with_f32(w, |w| {
                sgemm(&mut dx, false, g, self.matrix(w, inputs, outputs).t())
            })?;
            Some(Tensor::from_vec(dx, (n, inputs), dev)?)
        } else {
            None
        };
        let (dw, db) = if self.weight_grad {
            let mut dw = vec![0f32; outputs * inputs];
            with_f32(x, |x| {
                let x = MatRef::rows(x, n, inputs);
                match self.layout {
                    // dW (out × in) = gᵀ · x
                    WeightLayout::OutIn => sgemm(&mut dw, false, g.t(), x),
                    // dW (in × out) = xᵀ · g
                    WeightLayout::InOut => sgemm(&mut dw, false, x.t(), g),
                }
            })?;
            let mut db = vec![0f32; outputs];
            for row in gz.chunks_exact(outputs) {
                for (d, v) in db.iter_mut().zip(row) {
                    *d += v;
                }
            }
            (
                Some(Tensor::from_vec(dw, w.shape(), dev)?),
                Some(Tensor::from_vec(db, outputs, dev)?),
            )
        } else {
            (None, None)
        };
        Ok((dx, dw, db))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::im2col::max_abs_diff;
    use candle_core::{Device, Var};
    use candle_nn::VarMap;

    #[test]
    fn forward_and_gradients_match_candles_linear() {
        let d = Device::Cpu;
        let vm = VarMap::new();
        let layer = Dense::new(5, 3, VarBuilder::from_varmap(&vm, DType::F32, &d)).unwrap();
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (4, 5), &d).unwrap()).unwrap();
        let (w, b) = (layer.linear.weight(), layer.linear.bias().unwrap());
        for relu in [false, true] {
            let want = {
                let y = x.matmul(&w.t().unwrap()).unwrap().broadcast_add(b).unwrap();
                if relu { y.relu().unwrap() } else { y }
            };
            let got = layer.forward_with(&x, relu, false).unwrap();
            assert!(max_abs_diff(&want, &got) < 1e-5, "relu {relu} forward");
            let r = Tensor::randn(0f32, 1.0, want.dims(), &d).unwrap();
            let gw = (&want * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let gg = (&got * &r).unwrap().sum_all().unwrap().backward().unwrap();
            for (t, what) in [(x.as_tensor(), "input"), (w, "weight"), (b, "bias")] {
                let e = max_abs_diff(gw.get(t).unwrap(), gg.get(t).unwrap());
                assert!(e < 1e-4, "relu {relu}: {what} gradient off by {e}");
            }
        }
    }

    #[test]
    fn an_in_out_weight_matches_a_matmul() {
        let d = Device::Cpu;
        let v = |shape: &[usize]| {
            Var::from_tensor(&Tensor::randn(0f32, 1.0, shape, &d).unwrap()).unwrap()
        };
        let (x, w, b) = (v(&[6, 4]), v(&[4, 3]), v(&[3]));
        let want = x
            .matmul(&w)
            .unwrap()
            .broadcast_add(&b)
            .unwrap()
            .relu()
            .unwrap();
        let got = dense(&x, &w, &b, WeightLayout::InOut, true).unwrap();
        assert!(max_abs_diff(&want, &got) < 1e-5);
        let r = Tensor::randn(0f32, 1.0, (6, 3), &d).unwrap();
        let gw = (&want * &r).unwrap().sum_all().unwrap().backward().unwrap();
        let gg = (&got * &r).unwrap().sum_all().unwrap().backward().unwrap();
        for t in [&x, &w, &b] {
            assert!(max_abs_diff(gw.get(t).unwrap(), gg.get(t).unwrap()) < 1e-4);
        }
    }

    #[test]
    fn frozen_weights_and_constant_inputs_get_no_gradient() {
        let d = Device::Cpu;
        let vm = VarMap::new();
        let layer = Dense::new(5, 3, VarBuilder::from_varmap(&vm, DType::F32, &d)).unwrap();
        let (w, b) = (layer.linear.weight(), layer.linear.bias().unwrap());
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (4, 5), &d).unwrap()).unwrap();
        let g = layer
            .forward_with(&x, true, true)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert!(g.get(x.as_tensor()).is_some());
        assert!(g.get(w).is_none() && g.get(b).is_none());
        let c = Tensor::randn(0f32, 1.0, (4, 5), &d).unwrap();
        let g = layer
            .forward(&c)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        assert!(g.get(&c).is_none());
        assert!(g.get(w).is_some() && g.get(b).is_some());
    }

    #[test]
    fn a_wrong_input_width_is_refused() {
        let d = Device::Cpu;
        let vm = VarMap::new();
        let layer = Dense::new(5, 3, VarBuilder::from_varmap(&vm, DType::F32, &d)).unwrap();
        assert!(
            layer
                .forward(&Tensor::zeros((2, 4), DType::F32, &d).unwrap())
                .is_err()
        );
    }
}
