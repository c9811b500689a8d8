//! Compute kernels, portable f32. Layouts are channels-first: images (C, H, W), sequences (C, T).
//! Every kernel takes slices and sizes and writes into a caller-provided output; callers
//! (encoder, UNet) guarantee the lengths, which each kernel states and debug-asserts.
#![forbid(unsafe_code)]

pub mod act;
pub mod conv1d;
pub mod conv2d;
pub mod linear;
pub mod norm;
pub mod pool;

pub use act::{mish, mish_inplace, relu_inplace};
pub use conv1d::{conv1d, conv_transpose1d_k4s2p1};
pub use conv2d::conv2d;
pub use linear::{dot, linear};
pub use norm::group_norm;
pub use pool::max_pool2d_3x3s2p1;
