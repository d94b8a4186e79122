//! Framework-free CPU kernels for uwdepth's inference path and the decoder's convolutions in training.
//!
//! * [`gemm`]: a register-blocked f32 matrix product with run-time SIMD dispatch (AVX-512, AVX2/FMA, scalar), its
//!   register blocks sized for each level's registers.
//! * [`winograd`]: 3x3 convolution by Winograd F(4x4, 3x3) or F(6x6, 3x3), reading a channel concatenation of
//!   several tensors without building it ([`conv_input`]: resized ones too), with bias and activation fused.
//! * `avx2` (x86-64): the F(4x4) transforms' phase split and interleave by 4 in AVX2 registers.
//! * `avx512` (x86-64 with the `avx512` feature): the Winograd transforms' in-register phase splits and
//!   interleaves (by 4 and by 6), and the depthwise convolution's split by column parity.
//! * [`winograd2x2`]: the same convolution by Winograd F(2x2, 3x3), for deep layers on small maps.
//! * [`conv_grad`]: the input, weight and bias gradients of that convolution, for training.
//! * [`resize`]: PyTorch's bilinear resize with `align_corners=True`.
//! * [`batch_norm`]: train-mode BatchNorm (+ ReLU6) and its backward pass.
//! * [`depthwise_train`]: MobileNetV2's depthwise convolution and its gradients, for training.
//! * [`head`]: UDFNet's 1x1 `conv_out`, softmax over bins and bin mixture in one pass; [`head_train`]: its
//!   backward pass, for training.
//! * [`patch`]: the mViT's 16x16 stride-16 patch embedding as a GEMM over channel blocks.
//! * [`transformer`]: the mini-ViT's transformer encoder layer (eval mode) on the GEMM, tokens feature-major.
//! * [`mobilenet`]: MobileNetV2's inverted residual blocks fused band by band (the depthwise convolution in
//!   explicit SIMD), its stem and 1x1 head.
//! * [`buffers`]: large output buffers zeroed by every thread, or recycled from finished layers;
//!   [`mod@concat`]: channel concatenation and split.
//! * [`dropout`]: inverted dropout masks drawn by every thread, for training.
//!
//! Every kernel is tested against a plain implementation (`tests/`). Tensors are NCHW `f32`, row-major.

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
mod avx512;
pub mod batch_norm;
pub mod buffers;
pub mod concat;
pub mod conv_grad;
pub mod conv_input;
pub mod depthwise_train;
pub mod dropout;
pub mod gemm;
pub mod head;
pub mod head_train;
pub mod mobilenet;
pub mod patch;
pub mod resize;
pub mod transformer;
pub mod winograd;
pub mod winograd2x2;

pub use conv_input::Input;
pub use head::BinHead;
pub use resize::resize_bilinear_aligned;
pub use winograd::{Activation, Planes, WinogradConv3x3, WinogradTile};
pub use winograd2x2::Winograd2x2Conv3x3;

/// Errors of the kernels: shapes that do not fit together.
#[derive(Debug, thiserror::Error)]
pub enum KernelError {
    /// Tensor sizes that do not match the kernel.
    #[error("shape mismatch: {0}")]
    Shape(String),
}

/// Makes `buf` at least `len` long (new values zero): scratch buffers reused across calls.
pub(crate) fn grow(buf: &mut Vec<f32>, len: usize) {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
}
