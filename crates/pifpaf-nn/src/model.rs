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
use crate::layers::cpu::Planes;
use crate::loader::{Loader, ParamNames};
use crate::resnet::Resnet;
use crate::shufflenetv2k::ShuffleNetV2K;
use crate::tracking::{FeatureCache, TcafFeatures};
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
    /// The channels of the features, if its modules fit together (checked when it was loaded).
    pub(crate) fn features(&self) -> Option<usize> {
        match self {
            Self::ShuffleNetV2K(net) => net.check_channels(),
            Self::Resnet(net) => net.check_channels(),
        }
    }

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

/// A head of a [`Shell`], in openpifpaf's head order.
#[derive(Module, Debug)]
pub enum Head {
    /// A single-image head (openpifpaf `CompositeField4`; of a tracking network, the one a
    /// `TBaseSingleImage` wraps, which reads the current frame A).
    Field(CompositeField4),
    /// A TCAF head's composite field (openpifpaf `Tcaf.head`) over the network's
    /// [`TcafFeatures`] of both frames.
    Tcaf(CompositeField4),
}

impl Head {
    /// The head's composite field.
    pub fn field(&self) -> &CompositeField4 {
        match self {
            Self::Field(field) | Self::Tcaf(field) => field,
        }
    }
}

/// openpifpaf's `Shell`: base network and heads. The heads are evaluated in order on the base
/// network's features (`Shell.forward`, `network/nets.py:35-48`); a tracking network's TCAF
/// heads, one per tracking dataset it was trained on, sit among the single-image heads where
/// their dataset's head metas put them (e.g. posetrack2018-cocokpst: cif, caf, tcaf, cif, caf,
/// tcaf) and share one [`TcafFeatures`].
#[derive(Module, Debug)]
pub struct Shell {
    /// The base network (of a tracking network: its single-image backbone).
    base_net: BaseNetwork,
    /// The heads, one per head meta, in head order.
    head_nets: Vec<Head>,
    /// The features all TCAF heads share: those of a tracking network (openpifpaf
    /// `TrackingBase`) with a TCAF head.
    tcaf: Option<TcafFeatures>,
}

impl Shell {
    /// A network of `base_net` and `head_nets`, with `tcaf` the features of its TCAF heads;
    /// fails unless there is a TCAF head exactly when there are TCAF features.
    pub fn new(base_net: BaseNetwork, head_nets: Vec<Head>, tcaf: Option<TcafFeatures>) -> Result<Self> {
        let tcaf_heads = head_nets.iter().any(|h| matches!(h, Head::Tcaf(_)));
        if tcaf_heads != tcaf.is_some() {
            let reason = match tcaf_heads {
                true => "TCAF heads without the TCAF features they read",
                false => "TCAF features without a TCAF head",
            };
            return Err(Error::Input { what: "network".into(), reason: reason.into() });
        }
        Ok(Self { base_net, head_nets, tcaf })
    }

    /// The base network.
    pub fn base_net(&self) -> &BaseNetwork {
        &self.base_net
    }

    /// The heads, in head order.
    pub fn head_nets(&self) -> &[Head] {
        &self.head_nets
    }

    /// The features the TCAF heads share; `None` but for a tracking network, which takes
    /// frame pairs in training.
    pub fn tcaf(&self) -> Option<&TcafFeatures> {
        self.tcaf.as_ref()
    }

    /// Every head's fields in eval layout (`[batch, fields, components, h, w]`); the TCAF
    /// heads pair the image with itself, as on the first frame of a sequence.
    pub fn forward(&self, x: Tensor<4>) -> Vec<Tensor<5>> {
        self.forward_frame(x, &mut FeatureCache::new())
    }

    /// [`Shell::forward`] for the next frame of a sequence: every TCAF head pairs this frame's
    /// features with the previous frame's from `cache`, which then keeps this frame's
    /// (openpifpaf `TrackingBase` in evaluation). The pass runs on one of rayon's threads, so
    /// that its parallel loops start there (the calling thread waits).
    pub fn forward_frame(&self, x: Tensor<4>, cache: &mut FeatureCache) -> Vec<Tensor<5>> {
        crate::profile::in_pool(|| self.forward_frame_here(x, cache))
    }

    /// [`Shell::forward_frame`] on the calling thread.
    fn forward_frame_here(&self, x: Tensor<4>, cache: &mut FeatureCache) -> Vec<Tensor<5>> {
        let features = self.base_net.forward(x);
        if self.tcaf.is_none() && self.head_nets.iter().all(|head| head.field().runs_on_planes()) {
            // the features' values read in place by every head
            let device = features.device();
            let features = Planes::from_tensor(features);
            let fields = self.head_nets.iter().filter_map(|head| head.field().forward_planes(&features, &device));
            return fields.collect();
        }
        let temporal = self.tcaf.as_ref().map(|tcaf| {
            let previous = cache.exchange(&features);
            tcaf.forward(features.clone(), previous)
        });
        self.head_nets
            .iter()
            .map(|head| match (head, &temporal) {
                (Head::Tcaf(field), Some(temporal)) => field.forward(temporal.clone()),
                (head, _) => head.field().forward(features.clone()),
            })
            .collect()
    }

    /// Every head's raw output as in training (`[batch, fields, components, h, w]`, see
    /// [`CompositeField4::forward_raw`]), of the heads `head_mask` selects (all without one):
    /// openpifpaf's `Shell.forward(image_batch, head_mask)`, which a multi-dataset run masks
    /// with the heads of the batch's dataset. A tracking network takes frame pairs, each
    /// sample's frames A and B in a row (`x` of `2 batch` images): its single-image heads read
    /// the A frames (openpifpaf `TBaseSingleImage` in training), its TCAF heads both.
    pub fn forward_raw(&self, x: Tensor<4>, head_mask: Option<&[bool]>) -> Vec<Option<Tensor<5>>> {
        let wanted = |i: usize| head_mask.is_none_or(|mask| mask.get(i).copied().unwrap_or(false));
        let features = self.base_net.forward(x);
        let Some(tcaf) = &self.tcaf else {
            return self
                .head_nets
                .iter()
                .enumerate()
                .map(|(i, head)| wanted(i).then(|| head.field().forward_raw(features.clone())))
                .collect();
        };
        let [n, c, h, w] = features.dims();
        let pairs = features.reshape([n / 2, 2, c, h, w]);
        let frame = |k: usize| pairs.clone().narrow(1, k, 1).reshape([n / 2, c, h, w]);
        let current = frame(0);
        // the shared features, once for all TCAF heads the mask selects
        let any_tcaf = self.head_nets.iter().enumerate().any(|(i, head)| wanted(i) && matches!(head, Head::Tcaf(_)));
        let temporal = any_tcaf.then(|| tcaf.forward(current.clone(), frame(1)));
        self.head_nets
            .iter()
            .enumerate()
            .map(|(i, head)| {
                wanted(i).then(|| match (head, &temporal) {
                    (Head::Tcaf(field), Some(temporal)) => field.forward_raw(temporal.clone()),
                    (head, _) => head.field().forward_raw(current.clone()),
                })
            })
            .collect()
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
#[derive(Debug, Clone)]
pub struct Network {
    /// The modules.
    pub shell: Shell,
    /// The head metas, one per head, in head order.
    pub heads: Vec<HeadMeta>,
    pub(crate) device: Device,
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
        let features = base_net
            .features()
            .ok_or_else(|| loader.fail(backbone, "the channels of its modules do not fit together"))?;
        let head_paths = loader.children("head_nets")?;
        if head_paths.len() != heads.len() {
            return Err(loader.fail("head_nets", format!("{} heads for {} head metas", head_paths.len(), heads.len())));
        }
        // openpifpaf's `Tcaf` heads share their features (`network/tracking_heads.py:50-67`):
        // built from the first TCAF head, the others' copies checked against it
        let (mut head_nets, mut tcaf, mut first_tcaf) = (Vec::new(), None, None::<String>);
        for (path, meta) in head_paths.iter().zip(&heads) {
            match (loader.class(path)?.as_str(), meta) {
                ("Tcaf", HeadMeta::Tcaf(_)) if tracking => {
                    match &first_tcaf {
                        None => {
                            tcaf = Some(TcafFeatures::load(&mut loader, path, features)?);
                            first_tcaf = Some(path.clone());
                        }
                        Some(first) => {
                            for part in TcafFeatures::PARTS {
                                loader.shared(&format!("{first}.{part}"), &format!("{path}.{part}"))?;
                            }
                        }
                    }
                    let tcaf_features = tcaf.as_ref().map_or(0, |tcaf| tcaf.feature_compute.channels().1);
                    let head = CompositeField4::load(&mut loader, &format!("{path}.head"), meta, tcaf_features)?;
                    head_nets.push(Head::Tcaf(head));
                }
                ("Tcaf", _) | (_, HeadMeta::Tcaf(_)) => {
                    return Err(loader.fail(path, "a TCAF head needs a TCAF head meta and a tracking network"));
                }
                // The single-image heads of a tracking network wrap a CompositeField4.
                ("TBaseSingleImage", _) => {
                    let head = CompositeField4::load(&mut loader, &format!("{path}.head"), meta, features)?;
                    head_nets.push(Head::Field(head));
                }
                _ => head_nets.push(Head::Field(CompositeField4::load(&mut loader, path, meta, features)?)),
            }
        }
        let names = loader.finish()?;
        Ok(Self {
            shell: Shell::new(base_net, head_nets, tcaf)?,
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
            return Err(Error::Training(format!(
                "{name} is not finite: training diverged (try a lower learning rate)"
            )));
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
        let Some(names) = self.names.get(&param.id) else {
            self.unnamed += 1;
            return;
        };
        let tensor = param.val();
        let shape = tensor.dims().to_vec();
        match tensor.into_data().convert::<f32>().try_into_vec::<f32>() {
            Ok(values) => {
                if self.non_finite.is_none() && values.iter().any(|v| !v.is_finite()) {
                    self.non_finite = names.first().cloned();
                }
                // a shared module's tensor under each of its names
                for name in names {
                    self.tensors.push((name.clone(), shape.clone(), values.clone()));
                }
            }
            Err(_) => self.unnamed += 1,
        }
    }
}
