//! Building blocks shared by the base networks.

mod conv_bn;
pub mod cpu;

pub use conv_bn::{ConvBn, ConvGeometry, forward_chain};
pub(crate) use conv_bn::{chain_channels, chain_size, convolve, cpu_chain, leaves};
pub use cpu::CpuConv;
