//! Building blocks shared by the base networks.

mod conv_bn;
pub mod cpu;

pub(crate) use conv_bn::convolve;
pub use conv_bn::{ConvBn, ConvGeometry, forward_chain};
pub(crate) use conv_bn::{chain_channels, chain_size, cpu_chain, leaves};
pub use cpu::CpuConv;
