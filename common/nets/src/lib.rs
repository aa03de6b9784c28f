//! Networks shared by the actor (acting) and the learner (training), in candle, on
//! the fused CPU ops of `armada-kernels`. Networks build their specs from the plain
//! configuration types of `armada-core` (never the reverse).
//!
//! - [`densenet`]: DenseNet feature trunks (`reference` = DenseNet-121, `compact`).
//! - [`push_grasp`]: the two fully convolutional Q-networks of docs/reference.md §6.
//! - [`action_mask`]: the valid pixels of each primitive (acting and targets).
//! - [`face_orientation`]: the block faces' orientation around each cell (the mask's face check).
//! - [`box_filter`]: window sums and maxima over heightmap-sized grids (mask, faces).
//! - [`augment`]: label-preserving mirror and shift of a transition (learner).
//! - [`rotation`]: input/output rotation by precomputed gather indices (no grid_sample).
//! - [`layers`]: convolution (1×1 as matmul, 3×3 through im2col), normalisation, pooling
//!   with the backward passes candle 0.11 lacks.
//! - [`detector`]: a centre-point object detector for the pick-place cameras.
//! - [`sac`]: the pick-place SAC actor and twin critics over a CNN + MLP extractor.
//! - [`adam`]: Adam with checkpointable moments.
//! - [`sgd`]: SGD with momentum and weight decay (PyTorch semantics).
//! - [`network_id`]: the typed name of each network (checkpoints, broadcasts).
//! - [`checkpoint`]: safetensors weights + optimizer state, atomic writes, validation.

pub mod action_mask;
pub mod adam;
pub mod augment;
pub mod box_filter;
pub mod checkpoint;
pub mod dense_block;
pub mod densenet;
pub mod detector;
pub mod face_orientation;
pub mod layers;
pub mod network_id;
pub mod push_grasp;
pub mod rotation;
pub mod sac;
pub mod seeded_init;
pub mod sgd;
pub mod side_grads;

// The kernels, under the names the networks use for them.
pub use armada_kernels::{
    conv_nchw, conv_relu, conv3x3, dense, im2col, image_norm, inplace, op_threads, reduce, relu,
    sgemm, strided_conv,
};

pub use action_mask::{ActionMask, ActionMaskParams, FingerCheck};
pub use adam::Adam;
pub use checkpoint::{Checkpoint, CheckpointError};
pub use densenet::{DenseNet, DenseNetSpec};
pub use network_id::NetworkId;
pub use push_grasp::{PushGraspNet, QMaps};
pub use sac::{SacNets, SacSpec};
pub use sgd::Sgd;

use candle_core::Device;

/// The device networks run on: CUDA when built with the `cuda` feature and a GPU is
/// present, else the CPU.
pub fn default_device() -> Device {
    #[cfg(feature = "cuda")]
    if let Ok(d) = Device::new_cuda(0) {
        return d;
    }
    Device::Cpu
}
