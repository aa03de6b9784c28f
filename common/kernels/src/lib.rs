//! Fused CPU operations on candle tensors, the analogue of candle-nn's ops for the
//! shapes Armada's networks use: each op is one CPU pass forward and one backward
//! (a `CustomOp`), beside a test against the plain candle form.
//!
//! - [`sgemm`]: the matmul kernels candle itself uses (`gemm`), on slices;
//! - [`im2col`], [`conv3x3`], [`conv_nchw`], [`conv_relu`], [`strided_conv`]:
//!   convolutions (NCHW and NHWC, fused ReLU, non-overlapping patches);
//! - [`dense`]: linear layers with an optional fused ReLU;
//! - [`image_norm`]: per-image BatchNorm; [`relu`]: ReLU; [`reduce`]: sums over axes;
//! - [`inplace`]: in-place updates of optimizer state and target networks;
//! - [`op_threads`]: the threads one op may use (set once per process).

pub mod conv3x3;
pub mod conv_nchw;
pub mod conv_relu;
pub mod dense;
pub mod im2col;
pub mod image_norm;
pub mod inplace;
pub mod op_threads;
pub mod reduce;
pub mod relu;
pub mod sgemm;
mod spin_pool;
pub mod strided_conv;
