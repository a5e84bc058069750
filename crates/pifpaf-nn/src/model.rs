//! A whole openpifpaf network (`nets.Shell`): a base network and its heads, built from a
//! checkpoint, with the head metas that configure the decoder.

use std::path::Path;

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use pifpaf::checkpoint::saved::SavedModel;
use pifpaf::headmeta::HeadMeta;

use crate::head::CompositeField4;
use crate::loader::Loader;
use crate::resnet::Resnet;
use crate::shufflenetv2k::ShuffleNetV2K;
use crate::{Error, Result};

/// The base networks.
#[derive(Module, Debug)]
pub enum BaseNetwork {
    /// ShuffleNetV2K16 / K30 / K44.
    ShuffleNetV2K(ShuffleNetV2K),
    /// ResNet18 / 50 / 101 / 152.
    Resnet(Resnet),
}

impl BaseNetwork {
    /// # Shapes
    /// - `x`: `[batch, 3, height, width]`
    /// - output: `[batch, features, height / stride, width / stride]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Self::ShuffleNetV2K(net) => net.forward(x),
            Self::Resnet(net) => net.forward(x),
        }
    }
}

/// openpifpaf's `Shell`: base network and heads.
#[derive(Module, Debug)]
pub struct Shell {
    /// The base network.
    pub base_net: BaseNetwork,
    /// One head per head meta.
    pub head_nets: Vec<CompositeField4>,
}

impl Shell {
    /// Every head's fields in eval layout (`[batch, fields, components, h, w]`).
    pub fn forward(&self, x: Tensor<4>) -> Vec<Tensor<5>> {
        let features = self.base_net.forward(x);
        self.head_nets.iter().map(|head| head.forward(features.clone())).collect()
    }
}

/// How to build a network from a checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoadOptions {
    /// Fold every BatchNorm into the convolution before it: for inference; the network then
    /// cannot be trained.
    pub fold_batchnorm: bool,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self { fold_batchnorm: true }
    }
}

/// A network and the head metas it was trained with.
#[derive(Debug)]
pub struct Network {
    /// The modules.
    pub shell: Shell,
    /// The head metas, one per head, in head order.
    pub heads: Vec<HeadMeta>,
    device: Device,
}

impl Network {
    /// Reads an openpifpaf checkpoint (`.pkl`), without executing any of its pickle code, or
    /// pifpaf's safetensors conversion of one ([`pifpaf::checkpoint::saved`]).
    pub fn from_checkpoint(path: &Path, device: &Device, options: LoadOptions) -> Result<Self> {
        let mut saved = SavedModel::open(path)?;
        let heads = saved.heads()?;
        let model_class = saved.tree().get("").map(|m| m.class.clone());
        let fail = |module: &str, reason: String| Error::Architecture {
            path: path.to_owned(),
            module: module.to_owned(),
            reason,
        };
        if model_class.as_deref() != Some("Shell") {
            return Err(fail("model", format!("the model is {model_class:?}, not an openpifpaf Shell")));
        }
        let mut loader = Loader::new(&mut saved, device, options.fold_batchnorm);
        for unsupported in ["process_input", "process_heads"] {
            if loader.exists(unsupported) {
                return Err(loader.fail(unsupported, "input and head post-processing modules are not supported"));
            }
        }
        let base_class = loader.class("base_net")?;
        let base_net = match base_class.as_str() {
            "ShuffleNetV2K" => BaseNetwork::ShuffleNetV2K(ShuffleNetV2K::load(&mut loader, "base_net")?),
            "Resnet" => BaseNetwork::Resnet(Resnet::load(&mut loader, "base_net")?),
            other => return Err(loader.fail("base_net", format!("base network {other} is not supported"))),
        };
        let head_paths = loader.children("head_nets")?;
        if head_paths.len() != heads.len() {
            return Err(loader.fail("head_nets", format!("{} heads for {} head metas", head_paths.len(), heads.len())));
        }
        let head_nets = head_paths
            .iter()
            .zip(&heads)
            .map(|(path, meta)| CompositeField4::load(&mut loader, path, meta))
            .collect::<Result<Vec<_>>>()?;
        loader.finish()?;
        Ok(Self { shell: Shell { base_net, head_nets }, heads, device: device.clone() })
    }

    /// The device the network runs on.
    pub fn device(&self) -> Device {
        self.device.clone()
    }
}
