//! pifpaf-nn: OpenPifPaf's networks in burn — the base networks (ShuffleNetV2K, ResNet), the
//! composite-field heads, and the import of openpifpaf's published checkpoints without
//! executing pickle code.
//!
//! The modules mirror the PyTorch module tree and are built from the checkpoint's own module
//! graph: every hyper-parameter (strides, paddings, groups, epsilons) is read as saved.
#![warn(missing_docs)]

pub mod device;
mod error;
pub mod factory;
pub mod head;
mod inference;
pub mod layers;
mod loader;
pub mod loss;
pub mod model;
pub mod resnet;
pub mod shufflenetv2k;
pub mod tracking;
pub mod train;
pub mod zoo;

pub use burn::tensor::{Device, Tensor, TensorData};
pub use device::DeviceName;
pub use error::{Error, Result};
pub use model::{Head, LoadOptions, Network, Shell};
