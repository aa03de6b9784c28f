//! Adam (PyTorch's formula, no weight decay) over named parameters, with its moment
//! estimates saved in checkpoints: m ← β₁m + (1−β₁)g; v ← β₂v + (1−β₂)g²;
//! p ← p − lr·m̂/(√v̂ + ε) with m̂ = m/(1−β₁ᵗ), v̂ = v/(1−β₂ᵗ).

use super::inplace;
use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamParams {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl AdamParams {
    /// PyTorch's defaults with learning rate `lr`.
    pub fn with_lr(lr: f64) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

pub struct Adam {
    params: Vec<(String, Var)>,
    pub hp: AdamParams,
    m: BTreeMap<String, Tensor>,
    v: BTreeMap<String, Tensor>,
    pub steps: u64,
}

/// The moment buffer of `name`, zeros on the first step.
fn moment(store: &mut BTreeMap<String, Tensor>, name: &str, var: &Var) -> Result<Tensor> {
    if let Some(m) = store.get(name) {
        return Ok(m.clone());
    }
    let m = var.zeros_like()?;
    store.insert(name.to_string(), m.clone());
    Ok(m)
}

impl Adam {
    pub fn new(params: Vec<(String, Var)>, hp: AdamParams) -> Self {
        Self {
            params,
            hp,
            m: BTreeMap::new(),
            v: BTreeMap::new(),
            steps: 0,
        }
    }

    /// One step; parameters without a gradient in `grads` are left alone.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.steps += 1;
        let t = self.steps as i32;
        let (b1, b2) = (self.hp.beta1, self.hp.beta2);
        let c1 = 1.0 - b1.powi(t);
        let c2 = 1.0 - b2.powi(t);
        for (name, var) in &self.params {
            let Some(g) = grads.get(var) else { continue };
            if inplace::supported(var) {
                // One pass per buffer, in place (see `inplace`); the moments start at 0.
                let m = moment(&mut self.m, name, var)?;
                let v = moment(&mut self.v, name, var)?;
                inplace::scale_add(&m, g, b1, 1.0 - b1)?;
                inplace::scale_add_square(&v, g, b2, 1.0 - b2)?;
                inplace::adam_apply(var, &m, &v, self.hp.lr, c1, c2, self.hp.eps)?;
                continue;
            }
            // Detached, so the moments do not keep each step's backprop graph alive.
            let g = &g.detach();
            let m = match self.m.get(name) {
                Some(m) => ((m * b1)? + (g * (1.0 - b1))?)?,
                None => (g * (1.0 - b1))?,
            };
            let v = match self.v.get(name) {
                Some(v) => ((v * b2)? + (g.sqr()? * (1.0 - b2))?)?,
                None => (g.sqr()? * (1.0 - b2))?,
            };
            let update = ((&m / c1)? / ((&v / c2)?.sqrt()? + self.hp.eps)?)?;
            var.set(&(var.as_tensor() - (update * self.hp.lr)?)?)?;
            self.m.insert(name.clone(), m.detach());
            self.v.insert(name.clone(), v.detach());
        }
        Ok(())
    }

    /// The moments and the step count as named CPU tensors for a checkpoint:
    /// `m/<param>`, `v/<param>` and `steps` (one f64).
    pub fn state(&self) -> Result<BTreeMap<String, Tensor>> {
        let mut out = BTreeMap::new();
        for (prefix, moments) in [("m/", &self.m), ("v/", &self.v)] {
            for (k, t) in moments {
                // A copy: the CPU moments are updated in place by later steps.
                out.insert(
                    format!("{prefix}{k}"),
                    t.to_device(&candle_core::Device::Cpu)?.copy()?,
                );
            }
        }
        out.insert(
            "steps".into(),
            Tensor::new(&[self.steps as f64], &candle_core::Device::Cpu)?,
        );
        Ok(out)
    }

    /// Restores [`Adam::state`]: every moment must name a parameter of this optimizer
    /// with its shape, and `steps` must be present; on error nothing is changed.
    pub fn load_state(
        &mut self,
        state: &BTreeMap<String, Tensor>,
    ) -> std::result::Result<(), String> {
        let steps = state
            .get("steps")
            .ok_or("optimizer state lacks `steps`")?
            .to_dtype(candle_core::DType::F64)
            .and_then(|t| t.flatten_all()?.to_vec1::<f64>())
            .map_err(|e| format!("optimizer state `steps`: {e}"))?;
        let [steps] = steps[..] else {
            return Err("optimizer state `steps` must hold one value".into());
        };
        if !(steps >= 0.0 && steps.fract() == 0.0) {
            return Err(format!("optimizer state `steps` is {steps}"));
        }
        let (mut m, mut v) = (BTreeMap::new(), BTreeMap::new());
        for (key, t) in state {
            if key == "steps" {
                continue;
            }
            let (store, name) = if let Some(n) = key.strip_prefix("m/") {
                (&mut m, n)
            } else if let Some(n) = key.strip_prefix("v/") {
                (&mut v, n)
            } else {
                return Err(format!("unexpected optimizer state `{key}`"));
            };
            let Some((_, var)) = self.params.iter().find(|(n, _)| n == name) else {
                return Err(format!("optimizer state `{key}` for an unknown parameter"));
            };
            if var.dims() != t.dims() {
                return Err(format!(
                    "optimizer state `{key}` has shape {:?}, the parameter {:?}",
                    t.dims(),
                    var.dims()
                ));
            }
            let t = t
                .to_device(var.device())
                .and_then(|t| t.to_dtype(var.dtype()))
                .map_err(|e| format!("optimizer state `{key}`: {e}"))?;
            // Own storage: the CPU moments are updated in place.
            let t = t
                .contiguous()
                .and_then(|t| t.copy())
                .map_err(|e| format!("optimizer state `{key}`: {e}"))?;
            store.insert(name.to_string(), t);
        }
        if m.len() != v.len() || m.keys().ne(v.keys()) {
            return Err(
                "optimizer state: first and second moments name different parameters".into(),
            );
        }
        (self.m, self.v, self.steps) = (m, v, steps as u64);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn moments_do_not_keep_the_autograd_graph() {
        // Built from tracked tensors, the moments would chain every step's graph (the
        // learner's memory grew by megabytes per update before they were detached).
        let p = Var::new(&[0.5f32, 1.5], &Device::Cpu).unwrap();
        let mut opt = Adam::new(vec![("p".into(), p.clone())], AdamParams::with_lr(0.01));
        for _ in 0..3 {
            let loss = (p.as_tensor() * p.as_tensor()).unwrap().sum_all().unwrap();
            opt.step(&loss.backward().unwrap()).unwrap();
        }
        assert!(opt.m.values().chain(opt.v.values()).all(|t| !t.track_op()));
    }

    /// Saved and restored moments continue exactly where the first optimizer was.
    #[test]
    fn state_round_trips_and_bad_state_is_refused() {
        let step = |p: &Var, opt: &mut Adam| {
            let loss = p.as_tensor().sqr().unwrap().sum_all().unwrap();
            opt.step(&loss.backward().unwrap()).unwrap();
        };
        let p = Var::new(&[1.0f32, -2.0], &Device::Cpu).unwrap();
        let mut a = Adam::new(vec![("p".into(), p.clone())], AdamParams::with_lr(0.1));
        for _ in 0..3 {
            step(&p, &mut a);
        }
        let saved = a.state().unwrap();
        let q = Var::new(
            p.as_tensor().to_vec1::<f32>().unwrap().as_slice(),
            &Device::Cpu,
        )
        .unwrap();
        let mut b = Adam::new(vec![("p".into(), q.clone())], AdamParams::with_lr(0.1));
        b.load_state(&saved).unwrap();
        assert_eq!(b.steps, 3);
        step(&p, &mut a);
        step(&q, &mut b);
        assert_eq!(
            p.as_tensor().to_vec1::<f32>().unwrap(),
            q.as_tensor().to_vec1::<f32>().unwrap()
        );
        let mut bad = saved.clone();
        bad.insert(
            "m/p".into(),
            Tensor::zeros(3, candle_core::DType::F32, &Device::Cpu).unwrap(),
        );
        assert!(b.load_state(&bad).unwrap_err().contains("shape"));
        let mut bad = saved.clone();
        bad.remove("steps");
        assert!(b.load_state(&bad).is_err());
        let mut bad = saved;
        bad.insert(
            "m/other".into(),
            Tensor::zeros(2, candle_core::DType::F32, &Device::Cpu).unwrap(),
        );
        assert!(b.load_state(&bad).unwrap_err().contains("unknown"));
        assert_eq!(b.steps, 4, "a refused state changes nothing");
    }

    #[test]
    fn matches_the_formula_by_hand() {
        let p = Var::new(&[1.0f32, -2.0], &Device::Cpu).unwrap();
        let mut opt = Adam::new(vec![("p".into(), p.clone())], AdamParams::with_lr(0.1));
        // Loss = Σ p² → gradient 2p.
        let (mut m, mut v, mut x) = ([0f64; 2], [0f64; 2], [1.0f64, -2.0]);
        for t in 1..=3 {
            let loss = p.as_tensor().sqr().unwrap().sum_all().unwrap();
            let g = loss.backward().unwrap();
            opt.step(&g).unwrap();
            for i in 0..2 {
                let gi = 2.0 * x[i];
                m[i] = 0.9 * m[i] + 0.1 * gi;
                v[i] = 0.999 * v[i] + 0.001 * gi * gi;
                let mh = m[i] / (1.0 - 0.9f64.powi(t));
                let vh = v[i] / (1.0 - 0.999f64.powi(t));
                x[i] -= 0.1 * mh / (vh.sqrt() + 1e-8);
            }
        }
        let got = p.as_tensor().to_vec1::<f32>().unwrap();
        for i in 0..2 {
            assert!((got[i] as f64 - x[i]).abs() < 1e-5, "{got:?} vs {x:?}");
        }
    }
}
