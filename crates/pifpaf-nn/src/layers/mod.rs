//! Building blocks shared by the base networks.

mod batch_norm;
mod conv_bn;
pub mod cpu;
mod depthwise;

pub use conv_bn::{ConvBn, ConvGeometry, forward_chain};
pub(crate) use conv_bn::{chain_channels, chain_size, cpu_chain, leaves};
pub use cpu::{CpuConv, MatrixKernel};

/// Values as a burn-flex tensor of `shape`.
fn flex_tensor(values: Vec<f32>, shape: impl Into<burn::tensor::Shape>) -> burn::backend::flex::FlexTensor {
    burn::backend::flex::FlexTensor::from_data(burn::tensor::TensorData::new(values, shape))
}
