//! Sampled pick-place items → a [`SacBatch`] of tensors (images expanded and prepared,
//! rewards scaled, demonstration flags), as the prefetching thread builds it.

use armada_core::wire::{Action, Observation, SampledItem};
use armada_nets::sac::prepare_images;
use candle_core::{Device, Tensor};

/// A batch of transitions as tensors.
pub struct SacBatch {
    /// Prepared images (`armada_nets::sac::prepare_images`).
    pub images: Tensor,
    /// (B, 26) f32.
    pub states: Tensor,
    /// (B, 7) f32 in [−1, 1].
    pub actions: Tensor,
    /// (B,) f32.
    pub rewards: Tensor,
    pub next_images: Tensor,
    pub next_states: Tensor,
    /// (B,) f32: 1 where the episode ended by reaching a terminal state.
    pub dones: Tensor,
    /// (B,) f32: 1 for a scripted-expert demonstration's step.
    pub demos: Tensor,
}

/// Turns sampled items into a batch; items that are not pick-place are an error.
pub fn to_batch(
    items: &[SampledItem],
    spec: &armada_nets::SacSpec,
    reward_scale: f32,
    device: &Device,
) -> Result<SacBatch, String> {
    let n = items.len();
    let side = spec.image_size;
    let (mut img, mut next_img) = (
        Vec::with_capacity(n * side * side * 3),
        Vec::with_capacity(n * side * side * 3),
    );
    let (mut st, mut next_st, mut act) = (vec![], vec![], vec![]);
    let (mut rew, mut done, mut demo) = (vec![], vec![], vec![]);
    for it in items {
        let t = &it.transition;
        let (Observation::PickPlace(o), Observation::PickPlace(no)) =
            (t.obs.as_ref(), t.next_obs.as_ref())
        else {
            return Err("a pick-place sample holds a push-grasp observation".into());
        };
        let Action::PickPlace { action } = t.action else {
            return Err("a pick-place sample holds a push-grasp action".into());
        };
        if o.side as usize != side || no.side as usize != side {
            return Err(format!(
                "image side {} (the network expects {side})",
                o.side
            ));
        }
        img.extend(o.rgb.expand()?);
        next_img.extend(no.rgb.expand()?);
        st.extend_from_slice(&o.state);
        next_st.extend_from_slice(&no.state);
        act.extend_from_slice(&action);
        rew.push(t.reward * reward_scale);
        done.push(if t.done && !t.truncated { 1.0f32 } else { 0.0 });
        // Pick-place marks demonstration steps with `change` (its field doc).
        demo.push(if t.change { 1.0f32 } else { 0.0 });
    }
    let e = |e: candle_core::Error| e.to_string();
    Ok(SacBatch {
        images: prepare_images(spec, &img, n, device).map_err(e)?,
        next_images: prepare_images(spec, &next_img, n, device).map_err(e)?,
        states: Tensor::from_vec(st, (n, spec.state_dim), device).map_err(e)?,
        next_states: Tensor::from_vec(next_st, (n, spec.state_dim), device).map_err(e)?,
        actions: Tensor::from_vec(act, (n, spec.action_dim), device).map_err(e)?,
        rewards: Tensor::from_vec(rew, n, device).map_err(e)?,
        dones: Tensor::from_vec(done, n, device).map_err(e)?,
        demos: Tensor::from_vec(demo, n, device).map_err(e)?,
    })
}
