//! Building blocks shared by the base networks.

mod conv_bn;
mod depthwise;

pub(crate) use conv_bn::leaves;
pub use conv_bn::{ConvBn, forward_chain};
pub use depthwise::DepthwiseStride2;
