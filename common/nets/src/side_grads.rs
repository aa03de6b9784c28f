//! Parameter gradients that a fused op computes outside candle's graph.
//!
//! A candle custom op takes at most three tensor arguments, and a whole dense block
//! ([`super::dense_block`]) reads six parameter tensors per layer. Such an op holds its
//! parameters itself, and its backward pass hands their gradients to a [`SideGrads`]
//! instead of returning them; the network that owns the op moves them into the
//! [`GradStore`] after `backward()` ([`SideGrads::move_into`]), where the optimiser
//! finds them as any other gradient.

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor};
use std::sync::{Arc, Mutex, MutexGuard};

/// A shared list of (parameter, gradient) pairs.
#[derive(Debug, Clone, Default)]
pub struct SideGrads(Arc<Mutex<Vec<(Tensor, Tensor)>>>);

impl SideGrads {
    fn lock(&self) -> MutexGuard<'_, Vec<(Tensor, Tensor)>> {
        // A panic while the list was held leaves a list of complete pairs: keep it.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Records `grad` as a contribution to `param`'s gradient.
    pub(crate) fn push(&self, param: &Tensor, grad: Tensor) {
        self.lock().push((param.clone(), grad));
    }

    /// Whether gradients are waiting to be moved.
    pub fn is_empty(&self) -> bool {
        self.lock().is_empty()
    }

    /// Drops the waiting gradients.
    pub fn clear(&self) {
        self.lock().clear();
    }

    /// Adds every waiting gradient to its parameter's entry in `grads` (creating the
    /// entry when there is none) and empties the list.
    pub fn move_into(&self, grads: &mut GradStore) -> Result<()> {
        let pairs = std::mem::take(&mut *self.lock());
        for (param, grad) in pairs {
            let sum = match grads.get(&param) {
                Some(old) => (old + &grad)?,
                None => grad,
            };
            grads.insert(&param, sum);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn gradients_are_added_to_the_store_and_the_list_empties() {
        let d = Device::Cpu;
        let a = Var::new(&[1f32, 2.0], &d).unwrap();
        let b = Var::new(&[3f32], &d).unwrap();
        let mut grads = (a.as_tensor() * 2.0)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let side = SideGrads::default();
        side.push(a.as_tensor(), Tensor::new(&[10f32, 20.0], &d).unwrap());
        side.push(b.as_tensor(), Tensor::new(&[1f32], &d).unwrap());
        side.push(b.as_tensor(), Tensor::new(&[2f32], &d).unwrap());
        assert!(!side.is_empty());
        side.move_into(&mut grads).unwrap();
        assert!(side.is_empty());
        let v = |t: &Var| grads.get(t).unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(v(&a), vec![12.0, 22.0]);
        assert_eq!(v(&b), vec![3.0]);
    }
}
