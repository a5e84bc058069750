//! A whole openpifpaf network (`nets.Shell`): a base network and its heads, built from a
//! checkpoint, with the head metas that configure the decoder.

use std::path::Path;

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};
use pifpaf::checkpoint::saved::SavedModel;
use pifpaf::checkpoint::tree::ModuleTree;
use pifpaf::headmeta::HeadMeta;
use serde_json::Value as Json;

use crate::head::CompositeField4;
use crate::loader::{Loader, ParamNames};
use crate::resnet::Resnet;
use crate::shufflenetv2k::ShuffleNetV2K;
use crate::tracking::{FeatureCache, Tcaf};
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
    /// The base network (of a tracking network: its single-image backbone).
    pub base_net: BaseNetwork,
    /// The single-image heads, one per head meta, in head order.
    pub head_nets: Vec<CompositeField4>,
    /// A tracking network's TCAF head, the last head.
    pub tcaf: Option<Tcaf>,
}

impl Shell {
    /// Every head's fields in eval layout (`[batch, fields, components, h, w]`); a TCAF head
    /// pairs the image with itself, as on the first frame of a sequence.
    pub fn forward(&self, x: Tensor<4>) -> Vec<Tensor<5>> {
        self.forward_frame(x, &mut FeatureCache::new())
    }

    /// [`Shell::forward`] for the next frame of a sequence: the TCAF head pairs this frame's
    /// features with the previous frame's from `cache`, which then keeps this frame's
    /// (openpifpaf `TrackingBase` in evaluation).
    pub fn forward_frame(&self, x: Tensor<4>, cache: &mut FeatureCache) -> Vec<Tensor<5>> {
        let features = self.base_net.forward(x);
        let mut fields: Vec<_> = self.head_nets.iter().map(|head| head.forward(features.clone())).collect();
        if let Some(tcaf) = &self.tcaf {
            let previous = cache.exchange(&features);
            fields.push(tcaf.forward(features, previous));
        }
        fields
    }

    /// Every head's raw output as in training (`[batch, fields, components, h, w]`, see
    /// [`CompositeField4::forward_raw`]), of the heads `head_mask` selects (all without one):
    /// openpifpaf's `Shell.forward(image_batch, head_mask)`, which a multi-dataset run masks
    /// with the heads of the batch's dataset. A tracking network takes frame pairs, each
    /// sample's frames A and B in a row (`x` of `2 batch` images): its single-image heads read
    /// the A frames (openpifpaf `TBaseSingleImage` in training), its TCAF head both.
    pub fn forward_raw(&self, x: Tensor<4>, head_mask: Option<&[bool]>) -> Vec<Option<Tensor<5>>> {
        let wanted = |i: usize| head_mask.is_none_or(|mask| mask.get(i).copied().unwrap_or(false));
        let features = self.base_net.forward(x);
        let Some(tcaf) = &self.tcaf else {
            return self
                .head_nets
                .iter()
                .enumerate()
                .map(|(i, head)| wanted(i).then(|| head.forward_raw(features.clone())))
                .collect();
        };
        let [n, c, h, w] = features.dims();
        let pairs = features.reshape([n / 2, 2, c, h, w]);
        let frame = |k: usize| pairs.clone().narrow(1, k, 1).reshape([n / 2, c, h, w]);
        let (current, previous) = (frame(0), frame(1));
        let mut fields: Vec<_> = self
            .head_nets
            .iter()
            .enumerate()
            .map(|(i, head)| wanted(i).then(|| head.forward_raw(current.clone())))
            .collect();
        fields.push(wanted(self.head_nets.len()).then(|| tcaf.forward_raw(current, previous)));
        fields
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
    /// What the network was built from, to save it again: module tree, head metas as saved,
    /// source name, and the PyTorch name of every parameter (empty when folded).
    tree: ModuleTree,
    head_metas: Vec<Json>,
    source: String,
    names: ParamNames,
}

impl Network {
    /// Reads an openpifpaf checkpoint (`.pkl`), without executing any of its pickle code, or
    /// pifpaf's safetensors conversion of one ([`pifpaf::checkpoint::saved`]).
    pub fn from_checkpoint(path: &Path, device: &Device, options: LoadOptions) -> Result<Self> {
        Self::from_saved(SavedModel::open(path)?, device, options)
    }

    /// Builds the network a [`SavedModel`] describes.
    pub fn from_saved(mut saved: SavedModel, device: &Device, options: LoadOptions) -> Result<Self> {
        let heads = saved.heads()?;
        let path = saved.path().to_owned();
        let model_class = saved.tree().get("").map(|m| m.class.clone());
        if model_class.as_deref() != Some("Shell") {
            return Err(Error::Architecture {
                path,
                module: "model".into(),
                reason: format!("the model is {model_class:?}, not an openpifpaf Shell"),
            });
        }
        let (tree, head_metas, source) = (saved.tree().clone(), saved.head_metas().to_vec(), saved.source().to_owned());
        let mut loader = Loader::new(&mut saved, device, options.fold_batchnorm);
        for unsupported in ["process_input", "process_heads"] {
            if loader.exists(unsupported) {
                return Err(loader.fail(unsupported, "input and head post-processing modules are not supported"));
            }
        }
        // A tracking network (openpifpaf `TrackingBase`) wraps a single-image backbone.
        let tracking = loader.class("base_net")? == "TrackingBase";
        let backbone = if tracking { "base_net.single_image_backbone" } else { "base_net" };
        let base_net = match loader.class(backbone)?.as_str() {
            "ShuffleNetV2K" => BaseNetwork::ShuffleNetV2K(ShuffleNetV2K::load(&mut loader, backbone)?),
            "Resnet" => BaseNetwork::Resnet(Resnet::load(&mut loader, backbone)?),
            other => return Err(loader.fail(backbone, format!("base network {other} is not supported"))),
        };
        let head_paths = loader.children("head_nets")?;
        if head_paths.len() != heads.len() {
            return Err(loader.fail("head_nets", format!("{} heads for {} head metas", head_paths.len(), heads.len())));
        }
        let (mut head_nets, mut tcaf) = (Vec::new(), None);
        for (i, (path, meta)) in head_paths.iter().zip(&heads).enumerate() {
            match (loader.class(path)?.as_str(), meta) {
                ("Tcaf", HeadMeta::Tcaf(_)) if tracking && i + 1 == heads.len() => {
                    tcaf = Some(Tcaf::load(&mut loader, path, meta)?);
                }
                ("Tcaf", _) | (_, HeadMeta::Tcaf(_)) => {
                    return Err(loader.fail(path, "a TCAF head must be the last head of a tracking network"));
                }
                // The single-image heads of a tracking network wrap a CompositeField4.
                ("TBaseSingleImage", _) => {
                    head_nets.push(CompositeField4::load(&mut loader, &format!("{path}.head"), meta)?)
                }
                _ => head_nets.push(CompositeField4::load(&mut loader, path, meta)?),
            }
        }
        let names = loader.finish()?;
        Ok(Self {
            shell: Shell { base_net, head_nets, tcaf },
            heads,
            device: device.clone(),
            tree,
            head_metas,
            source,
            names,
        })
    }

    /// The device the network runs on.
    pub fn device(&self) -> Device {
        self.device.clone()
    }

    /// The network with `shell` (e.g. the trained or averaged modules of this network) in
    /// place of its modules, as a [`SavedModel`] at `path`: every parameter and running
    /// statistic under its PyTorch name, the module tree and head metas as loaded.
    pub fn to_saved(&self, shell: &Shell, path: &Path) -> Result<SavedModel> {
        if self.names.is_empty() {
            return Err(Error::Training("a network loaded with folded BatchNorm cannot be saved".into()));
        }
        let mut collector = Collector { names: &self.names, tensors: Vec::new(), unnamed: 0, non_finite: None };
        // `valid` folds the BatchNorm statistics' pending updates in (burn's `RunningState`
        // keeps the last update per thread until synced)
        shell.valid().visit(&mut collector);
        if collector.unnamed > 0 {
            return Err(Error::Training(format!("{} parameters have no saved name", collector.unnamed)));
        }
        if let Some(name) = collector.non_finite {
            return Err(Error::Training(format!("{name} is not finite: training diverged (try a lower --lr)")));
        }
        let mut tensors = collector.tensors;
        tensors.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(SavedModel::from_parts(path, self.source.clone(), self.tree.clone(), self.head_metas.clone(), tensors)?)
    }
}

/// Collects every float parameter and running statistic with its PyTorch name.
struct Collector<'a> {
    names: &'a ParamNames,
    tensors: Vec<(String, Vec<usize>, Vec<f32>)>,
    unnamed: usize,
    /// The first tensor with a NaN or infinity.
    non_finite: Option<String>,
}

impl ModuleVisitor for Collector<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let Some(name) = self.names.get(&param.id) else {
            self.unnamed += 1;
            return;
        };
        let tensor = param.val();
        let shape = tensor.dims().to_vec();
        match tensor.into_data().convert::<f32>().try_into_vec::<f32>() {
            Ok(values) => {
                if self.non_finite.is_none() && values.iter().any(|v| !v.is_finite()) {
                    self.non_finite = Some(name.clone());
                }
                self.tensors.push((name.clone(), shape, values));
            }
            Err(_) => self.unnamed += 1,
        }
    }
}
