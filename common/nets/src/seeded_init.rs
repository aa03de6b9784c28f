//! Seeded weight initialisation.
//!
//! candle's CPU backend draws `Init::Randn`/`Uniform`/`Kaiming` values from the
//! thread's global generator, and `Device::Cpu.set_seed` is unsupported, so two
//! networks built from the same seed would start from different weights. This
//! backend wraps a [`VarMap`] and draws every fresh variable from its own generator,
//! seeded by the run seed and the variable's full name: the same seed and spec give
//! bit-identical weights, whatever order the layers are built in.

use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A [`VarMap`] backend whose new variables are initialised from `(seed, name)`.
struct SeededVarMap {
    vars: VarMap,
    seed: u64,
}

/// A builder that stores its variables in `vars` and initialises new ones
/// deterministically from `seed` (see the module docs).
pub fn seeded_builder(
    vars: &VarMap,
    seed: u64,
    dtype: DType,
    device: &Device,
) -> VarBuilder<'static> {
    VarBuilder::from_backend(
        Box::new(SeededVarMap {
            vars: vars.clone(),
            seed,
        }),
        dtype,
        device.clone(),
    )
}

/// The seed of one variable: FNV-1a over its name, mixed with the run seed.
fn name_seed(seed: u64, name: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h ^ seed.wrapping_mul(0x9e37_79b9_7f4a_7c15)
}

/// The values of a fresh variable of `shape` under `init`, drawn from `rng`.
fn init_values(init: &Init, shape: &Shape, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let n = shape.elem_count();
    let uniform = |lo: f64, up: f64, rng: &mut ChaCha8Rng| -> Vec<f32> {
        (0..n)
            .map(|_| (lo + (up - lo) * rng.random::<f64>()) as f32)
            .collect()
    };
    let normal = |mean: f64, std: f64, rng: &mut ChaCha8Rng| -> Vec<f32> {
        (0..n)
            .map(|_| (mean + std * f64::from(armada_core::sampling::standard_normal(rng))) as f32)
            .collect()
    };
    match init {
        Init::Const(c) => vec![*c as f32; n],
        Init::Uniform { lo, up } => uniform(*lo, *up, rng),
        Init::Randn { mean, stdev } => normal(*mean, *stdev, rng),
        Init::Kaiming {
            dist,
            fan,
            non_linearity,
        } => {
            // As candle's `Init::var`: std = gain / √fan.
            let std = non_linearity.gain() / (fan.for_shape(shape) as f64).sqrt();
            match dist {
                candle_nn::init::NormalOrUniform::Uniform => {
                    let bound = 3f64.sqrt() * std;
                    uniform(-bound, bound, rng)
                }
                candle_nn::init::NormalOrUniform::Normal => normal(0.0, std, rng),
            }
        }
    }
}

impl SimpleBackend for SeededVarMap {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        let mut data = self
            .vars
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("poisoned variable map".into()))?;
        if let Some(v) = data.get(name) {
            if v.shape() != &s {
                candle_core::bail!("shape mismatch on {name}: {s:?} <> {:?}", v.shape());
            }
            return Ok(v.as_tensor().clone());
        }
        let mut rng = ChaCha8Rng::seed_from_u64(name_seed(self.seed, name));
        let values = init_values(&h, &s, &mut rng);
        let t = Tensor::from_vec(values, s, &Device::Cpu)?
            .to_dtype(dtype)?
            .to_device(dev)?;
        let var = Var::from_tensor(&t)?;
        let out = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(out)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> Result<Tensor> {
        let data = self
            .vars
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("poisoned variable map".into()))?;
        match data.get(name) {
            Some(v) => Ok(v.as_tensor().clone()),
            None => candle_core::bail!("no variable named {name}"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.vars
            .data()
            .lock()
            .map(|d| d.contains_key(name))
            .unwrap_or(false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_nn::init::{FanInOut, NonLinearity, NormalOrUniform};

    fn values(vm: &VarMap, name: &str) -> Vec<f32> {
        let d = vm.data().lock().unwrap();
        d[name]
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap()
    }

    #[test]
    fn same_seed_same_weights_other_seed_other_weights() {
        let build = |seed: u64| {
            let vm = VarMap::new();
            let vb = seeded_builder(&vm, seed, DType::F32, &Device::Cpu);
            vb.pp("a")
                .get_with_hints((4, 5), "w", candle_nn::init::DEFAULT_KAIMING_NORMAL)
                .unwrap();
            vb.pp("b")
                .get_with_hints(7, "w", Init::Uniform { lo: -0.5, up: 0.5 })
                .unwrap();
            vm
        };
        let (a, b, c) = (build(3), build(3), build(4));
        for n in ["a.w", "b.w"] {
            assert_eq!(values(&a, n), values(&b, n), "{n}");
            assert_ne!(values(&a, n), values(&c, n), "{n}");
        }
        // Different names draw different values under the same seed.
        assert_ne!(values(&a, "a.w")[..5], values(&a, "b.w")[..5]);
    }

    #[test]
    fn build_order_does_not_change_values() {
        let vm1 = VarMap::new();
        let vb1 = seeded_builder(&vm1, 9, DType::F32, &Device::Cpu);
        let r = Init::Randn {
            mean: 0.0,
            stdev: 1.0,
        };
        vb1.get_with_hints(10, "x", r).unwrap();
        vb1.get_with_hints(10, "y", r).unwrap();
        let vm2 = VarMap::new();
        let vb2 = seeded_builder(&vm2, 9, DType::F32, &Device::Cpu);
        vb2.get_with_hints(10, "y", r).unwrap();
        vb2.get_with_hints(10, "x", r).unwrap();
        assert_eq!(values(&vm1, "x"), values(&vm2, "x"));
        assert_eq!(values(&vm1, "y"), values(&vm2, "y"));
    }

    #[test]
    fn distributions_match_their_init() {
        let vm = VarMap::new();
        let vb = seeded_builder(&vm, 1, DType::F32, &Device::Cpu);
        vb.get_with_hints(
            (200, 50),
            "k",
            Init::Kaiming {
                dist: NormalOrUniform::Uniform,
                fan: FanInOut::FanIn,
                non_linearity: NonLinearity::ReLU,
            },
        )
        .unwrap();
        vb.get_with_hints(
            20_000,
            "n",
            Init::Randn {
                mean: 2.0,
                stdev: 0.5,
            },
        )
        .unwrap();
        vb.get_with_hints(3, "c", Init::Const(0.25)).unwrap();
        // Kaiming uniform, fan-in 50, ReLU gain √2: bound = √3·√2/√50.
        let bound = (6.0f32 / 50.0).sqrt();
        let k = values(&vm, "k");
        assert!(k.iter().all(|v| v.abs() <= bound));
        assert!(k.iter().any(|v| v.abs() > 0.9 * bound));
        let n = values(&vm, "n");
        let mean = n.iter().sum::<f32>() / n.len() as f32;
        let var = n.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / n.len() as f32;
        assert!((mean - 2.0).abs() < 0.02, "mean {mean}");
        assert!((var.sqrt() - 0.5).abs() < 0.02, "std {}", var.sqrt());
        assert_eq!(values(&vm, "c"), vec![0.25; 3]);
        // A second request returns the stored variable; a wrong shape is refused.
        assert!(vb.get_with_hints(3, "c", Init::Const(1.0)).is_ok());
        assert_eq!(values(&vm, "c"), vec![0.25; 3]);
        assert!(vb.get_with_hints(4, "c", Init::Const(0.0)).is_err());
    }
}
