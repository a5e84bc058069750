//! Networks from scratch (openpifpaf `network.Factory.from_scratch`): the module tree and
//! freshly initialized tensors of a named base network with the heads of some head metas, as a
//! [`SavedModel`] that [`Network::from_saved`](crate::Network::from_saved) builds like any
//! checkpoint — so a network trained from scratch saves and loads as a converted checkpoint.
//! And a checkpoint's heads made to fit a training run's head metas
//! ([`consolidate_heads`], openpifpaf's `--head-consolidation`): fine-tuning a published base
//! network on new keypoints.
//!
//! Initialization is PyTorch's default: convolution weights and biases uniform in
//! `±1 / sqrt(fan_in)` (`kaiming_uniform_(a = sqrt(5))`), BatchNorm `γ = 1, β = 0`, running
//! mean 0 and variance 1; with openpifpaf's `model_defaults` (BatchNorm eps 1e-3).

use std::collections::HashMap;
use std::path::Path;

use pifpaf::checkpoint::heads::untyped;
use pifpaf::checkpoint::saved::SavedModel;
use pifpaf::checkpoint::tree::{ModuleNode, ModuleTree};
use pifpaf::headmeta::HeadMeta;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde_json::{Value as Json, json};

use crate::{Error, Result};

/// A ShuffleNetV2K configuration (openpifpaf `BASE_FACTORIES`): blocks per stage and the
/// output channels of the input block, the three stages and `conv5`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShuffleNetV2KConfig {
    /// Inverted-residual blocks in stages 2, 3 and 4.
    pub repeats: [usize; 3],
    /// Output channels of the input block, stages 2-4 and `conv5`.
    pub channels: [usize; 5],
}

/// The base networks pifpaf builds from scratch, by openpifpaf's `--basenet` names, and
/// `shufflenetv2k-mini`, a small configuration of the same code for quick CPU runs and tests.
pub fn base_network(name: &str) -> Option<ShuffleNetV2KConfig> {
    let (repeats, channels) = match name {
        "shufflenetv2k16" => ([4, 8, 4], [24, 348, 696, 1392, 1392]),
        "shufflenetv2k20" => ([5, 10, 5], [32, 512, 1024, 2048, 2048]),
        "shufflenetv2kx5" => ([6, 13, 6], [42, 640, 1280, 2560, 2560]),
        "shufflenetv2k30" => ([8, 16, 6], [32, 512, 1024, 2048, 2048]),
        "shufflenetv2k44" => ([12, 24, 8], [32, 512, 1024, 2048, 2048]),
        "shufflenetv2k-mini" => ([1, 2, 1], [16, 48, 96, 192, 192]),
        _ => return None,
    };
    Some(ShuffleNetV2KConfig { repeats, channels })
}

/// The names [`base_network`] knows.
pub const BASE_NETWORKS: [&str; 6] = [
    "shufflenetv2k16",
    "shufflenetv2k20",
    "shufflenetv2kx5",
    "shufflenetv2k30",
    "shufflenetv2k44",
    "shufflenetv2k-mini",
];

/// Output stride of every ShuffleNetV2K without `input_conv2`.
const SHUFFLENET_STRIDE: usize = 16;
/// Depth-wise kernel width of ShuffleNetV2K.
const KERNEL: usize = 5;

/// A new network: base network `basenet` and one `CompositeField4` per head of `heads` (whose
/// base stride must be the network's, 16), weights drawn from `seed`; `path` is where it will
/// be saved. A `t` before a base network's name (`tshufflenetv2k16`, `tshufflenetv2k-mini`)
/// makes a tracking network (openpifpaf `TrackingBase`): its single-image heads wrapped as
/// `TBaseSingleImage`, its TCAF heads (one per tracking dataset, where the head metas put them)
/// sharing their feature reduction and computation, as openpifpaf's `Tcaf` heads share their
/// class-level modules (`network/tracking_heads.py:50-67`).
pub fn from_scratch(basenet: &str, heads: &[HeadMeta], seed: u64, path: &Path) -> Result<SavedModel> {
    let (single, tracking) = match basenet.strip_prefix('t') {
        Some(single) if base_network(single).is_some() => (single, true),
        _ => (basenet, false),
    };
    let config = base_network(single).ok_or_else(|| {
        Error::Training(format!(
            "unknown base network {basenet}: choose one of {} (a t before the name for tracking)",
            BASE_NETWORKS.join(", ")
        ))
    })?;
    if let Some(head) = heads.iter().find(|h| h.strides().base() != SHUFFLENET_STRIDE) {
        return Err(Error::Training(format!(
            "head {} has base stride {}, {basenet} has {SHUFFLENET_STRIDE}",
            head.name(),
            head.strides().base()
        )));
    }
    if !tracking && heads.iter().any(|h| matches!(h, HeadMeta::Tcaf(_))) {
        return Err(Error::Training(format!("{basenet}: a TCAF head needs a tracking network (t{basenet})")));
    }
    let mut b = Builder {
        tree: ModuleTree::default(),
        tensors: Vec::new(),
        rng: StdRng::seed_from_u64(seed),
        first_tcaf: None,
    };
    let features = match tracking {
        true => {
            b.module("base_net", "TrackingBase", &["single_image_backbone".into()], json!({}));
            b.shufflenetv2k("base_net.single_image_backbone", single, config)
        }
        false => b.shufflenetv2k("base_net", basenet, config),
    };
    let head_names: Vec<String> = (0..heads.len()).map(|i| i.to_string()).collect();
    for (name, meta) in head_names.iter().zip(heads) {
        let path = format!("head_nets.{name}");
        match meta {
            HeadMeta::Tcaf(_) => b.tcaf(&path, meta, features),
            _ => b.single_image_head(&path, meta, features, tracking),
        }
    }
    b.module("head_nets", "ModuleList", &head_names, json!({}));
    b.module("", "Shell", &["base_net".into(), "head_nets".into()], json!({}));
    let metas = heads.iter().map(untyped).collect();
    Ok(SavedModel::from_parts(path, format!("{basenet} from scratch (seed {seed})"), b.tree, metas, b.tensors)?)
}

/// What a checkpoint's heads become when a training run's datasets have head metas of their own
/// (openpifpaf's `--head-consolidation`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum HeadConsolidation {
    /// The checkpoint's heads as they are (the run fails unless they are the datasets').
    Keep,
    /// Fresh heads for every head meta, on the checkpoint's base network.
    Create,
    /// Per head meta, the checkpoint's head of the same dataset and name, else a fresh one
    /// (openpifpaf's default).
    #[default]
    FilterAndExtend,
}

/// `saved` with the heads of `heads` as `strategy` makes them (fresh ones drawn from `seed`),
/// its base network as it is; `path` is where it will be saved. Fresh TCAF heads are not made
/// (a tracking network is trained from scratch).
pub fn consolidate_heads(
    mut saved: SavedModel,
    heads: &[HeadMeta],
    strategy: HeadConsolidation,
    seed: u64,
    path: &Path,
) -> Result<SavedModel> {
    if strategy == HeadConsolidation::Keep {
        return Ok(saved);
    }
    let existing = saved.heads()?;
    let checkpoint = saved.path().to_owned();
    let fail = |reason: String| Error::Architecture { path: checkpoint.clone(), module: "head_nets".into(), reason };
    let tracking = saved.tree().get("base_net").is_some_and(|m| m.class == "TrackingBase");
    // a single-image head's 1x1 convolution, where a tracking network wraps it
    let single = |i: usize| if tracking { format!("head_nets.{i}.head") } else { format!("head_nets.{i}") };
    let features = existing
        .iter()
        .position(|m| !matches!(m, HeadMeta::Tcaf(_)))
        .and_then(|i| saved.shape(&format!("{}.conv.weight", single(i))))
        .and_then(|shape| shape.get(1).copied())
        .ok_or_else(|| fail("no single-image head to read the base network's features from".into()))?;
    let stride = existing.first().map(|m| m.strides().base());
    if let Some(head) = heads.iter().find(|h| Some(h.strides().base()) != stride) {
        return Err(fail(format!(
            "head {} has base stride {}, the network {stride:?}",
            head.name(),
            head.strides().base()
        )));
    }
    let mut b = Builder {
        tree: ModuleTree::default(),
        tensors: Vec::new(),
        rng: StdRng::seed_from_u64(seed),
        first_tcaf: None,
    };
    let copies: Vec<(usize, usize)> = heads
        .iter()
        .enumerate()
        .filter_map(|(i, meta)| match strategy {
            HeadConsolidation::FilterAndExtend => existing
                .iter()
                .position(|e| (e.dataset(), e.name()) == (meta.dataset(), meta.name()))
                .map(|old| (i, old)),
            _ => None,
        })
        .collect();
    // the base network, and the kept heads under their new index
    let moved = |name: &str| -> Option<String> {
        if name == "base_net" || name.starts_with("base_net.") {
            return Some(name.to_owned());
        }
        copies.iter().find_map(|&(i, old)| {
            let old = format!("head_nets.{old}");
            let rest = name.strip_prefix(&old)?;
            (rest.is_empty() || rest.starts_with('.')).then(|| format!("head_nets.{i}{rest}"))
        })
    };
    for (name, node) in saved.tree().iter() {
        if let Some(new) = moved(name) {
            b.tree.insert(&new, node.clone());
        }
    }
    let tensors: Vec<(String, Vec<usize>)> =
        saved.tensors().into_iter().map(|(name, shape)| (name.to_owned(), shape.to_vec())).collect();
    for (name, shape) in tensors {
        if let Some(new) = moved(&name) {
            let values = saved.read_f32(&name)?;
            b.tensors.push((new, shape, values));
        }
    }
    let mut metas = Vec::with_capacity(heads.len());
    for (i, meta) in heads.iter().enumerate() {
        match copies.iter().find(|&&(new, _)| new == i) {
            Some(&(_, old)) => metas.push(untyped(&existing[old])),
            None if matches!(meta, HeadMeta::Tcaf(_)) => {
                return Err(fail(format!("no fresh TCAF head {} on a checkpoint: train it from scratch", meta.name())));
            }
            None => {
                b.single_image_head(&format!("head_nets.{i}"), meta, features, tracking);
                metas.push(untyped(meta));
            }
        }
    }
    let head_names: Vec<String> = (0..heads.len()).map(|i| i.to_string()).collect();
    b.module("head_nets", "ModuleList", &head_names, json!({}));
    b.module("", "Shell", &["base_net".into(), "head_nets".into()], json!({}));
    let source = format!("{} with heads for {}", saved.source(), head_datasets(heads));
    Ok(SavedModel::from_parts(path, source, b.tree, metas, b.tensors)?)
}

/// The datasets of `heads`, in order, each once.
fn head_datasets(heads: &[HeadMeta]) -> String {
    let mut names: Vec<&str> = Vec::new();
    for head in heads {
        if !names.contains(&head.dataset()) {
            names.push(head.dataset());
        }
    }
    names.join(", ")
}

/// Channels each frame's features are reduced to in the TCAF head (openpifpaf
/// `Tcaf.reduced_features`).
const TCAF_REDUCED: usize = 512;

struct Builder {
    tree: ModuleTree,
    tensors: Vec<(String, Vec<usize>, Vec<f32>)>,
    rng: StdRng,
    /// The path of the first TCAF head, whose features the others share.
    first_tcaf: Option<String>,
}

impl Builder {
    fn module(&mut self, path: &str, class: &str, children: &[String], attributes: Json) {
        let attributes = match attributes {
            Json::Object(map) => map.into_iter().collect(),
            _ => Default::default(),
        };
        self.tree.insert(path, ModuleNode { class: class.to_owned(), children: children.to_vec(), attributes });
    }

    fn sequential(&mut self, path: &str, n: usize) {
        let children: Vec<String> = (0..n).map(|i| i.to_string()).collect();
        self.module(path, "Sequential", &children, json!({}));
    }

    fn uniform(&mut self, name: String, shape: Vec<usize>, bound: f32) {
        let values = (0..shape.iter().product::<usize>()).map(|_| self.rng.random_range(-bound..bound)).collect();
        self.tensors.push((name, shape, values));
    }

    #[allow(clippy::too_many_arguments)]
    fn conv(&mut self, path: &str, inp: usize, out: usize, kernel: usize, stride: usize, groups: usize, bias: bool) {
        let padding = (kernel - 1) / 2;
        self.module(
            path,
            "Conv2d",
            &[],
            json!({
                "in_channels": inp, "out_channels": out, "kernel_size": [kernel, kernel],
                "stride": [stride, stride], "padding": [padding, padding], "dilation": [1, 1],
                "groups": groups, "padding_mode": "zeros",
            }),
        );
        let fan_in = inp / groups * kernel * kernel;
        let bound = 1.0 / (fan_in as f32).sqrt();
        self.uniform(format!("{path}.weight"), vec![out, inp / groups, kernel, kernel], bound);
        if bias {
            self.uniform(format!("{path}.bias"), vec![out], bound);
        }
    }

    fn bn(&mut self, path: &str, channels: usize) {
        self.module(path, "BatchNorm2d", &[], json!({"num_features": channels, "eps": 1e-3, "momentum": 0.01}));
        for (name, value) in [("weight", 1.0), ("bias", 0.0), ("running_mean", 0.0), ("running_var", 1.0)] {
            self.tensors.push((format!("{path}.{name}"), vec![channels], vec![value; channels]));
        }
    }

    fn relu(&mut self, path: &str) {
        self.module(path, "ReLU", &[], json!({"inplace": true}));
    }

    /// openpifpaf's `InvertedResidualK` with a 5x5 depth-wise convolution.
    fn inverted_residual(&mut self, path: &str, inp: usize, out: usize, first: bool, stride: usize) {
        let half = out / 2;
        let mut children = Vec::new();
        if first {
            let p = format!("{path}.branch1");
            self.sequential(&p, 5);
            self.conv(&format!("{p}.0"), inp, inp, KERNEL, stride, inp, false);
            self.bn(&format!("{p}.1"), inp);
            self.conv(&format!("{p}.2"), inp, half, 1, 1, 1, false);
            self.bn(&format!("{p}.3"), half);
            self.relu(&format!("{p}.4"));
            children.push("branch1".to_owned());
        }
        let p = format!("{path}.branch2");
        self.sequential(&p, 8);
        self.conv(&format!("{p}.0"), if first { inp } else { half }, half, 1, 1, 1, false);
        self.bn(&format!("{p}.1"), half);
        self.relu(&format!("{p}.2"));
        self.conv(&format!("{p}.3"), half, half, KERNEL, stride, half, false);
        self.bn(&format!("{p}.4"), half);
        self.conv(&format!("{p}.5"), half, half, 1, 1, 1, false);
        self.bn(&format!("{p}.6"), half);
        self.relu(&format!("{p}.7"));
        children.push("branch2".to_owned());
        self.module(path, "InvertedResidualK", &children, json!({"first_in_stage": first}));
    }

    /// openpifpaf's `ShuffleNetV2K` (no `input_conv2`, `conv5` a 1x1 convolution); returns its
    /// output features.
    fn shufflenetv2k(&mut self, path: &str, name: &str, config: ShuffleNetV2KConfig) -> usize {
        let c = config.channels;
        let input = format!("{path}.input_block");
        self.sequential(&input, 1);
        self.sequential(&format!("{input}.0"), 3);
        self.conv(&format!("{input}.0.0"), 3, c[0], 3, 2, 1, false);
        self.bn(&format!("{input}.0.1"), c[0]);
        self.relu(&format!("{input}.0.2"));
        let mut inp = c[0];
        for (s, (&repeats, &out)) in config.repeats.iter().zip(&c[1..4]).enumerate() {
            let stage = format!("{path}.stage{}", s + 2);
            self.sequential(&stage, repeats);
            for block in 0..repeats {
                let first = block == 0;
                self.inverted_residual(&format!("{stage}.{block}"), inp, out, first, if first { 2 } else { 1 });
                inp = out;
            }
        }
        let conv5 = format!("{path}.conv5");
        self.sequential(&conv5, 3);
        self.conv(&format!("{conv5}.0"), inp, c[4], 1, 1, 1, false);
        self.bn(&format!("{conv5}.1"), c[4]);
        self.relu(&format!("{conv5}.2"));
        let children = ["input_block", "stage2", "stage3", "stage4", "conv5"].map(str::to_owned);
        self.module(
            path,
            "ShuffleNetV2K",
            &children,
            json!({"name": name, "stride": SHUFFLENET_STRIDE, "out_features": c[4]}),
        );
        c[4]
    }

    /// openpifpaf's `Tcaf` head: `feature_reduction` and `feature_compute` (1x1 convolution
    /// and ReLU each) and the composite field over both frames' reduced features. The first
    /// TCAF head draws the first two; the others hold copies, as a pickled network lists a
    /// shared module under every path it is registered at.
    fn tcaf(&mut self, path: &str, meta: &HeadMeta, features: usize) {
        for (part, inp, out) in
            [("feature_reduction", features, TCAF_REDUCED), ("feature_compute", 2 * TCAF_REDUCED, 2 * TCAF_REDUCED)]
        {
            let part = format!("{path}.{part}");
            self.conv(&format!("{part}.0"), inp, out, 1, 1, 1, true);
            self.relu(&format!("{part}.1"));
            self.sequential(&part, 2);
        }
        match &self.first_tcaf {
            None => self.first_tcaf = Some(path.to_owned()),
            Some(first) => {
                let shared: HashMap<String, Vec<f32>> = self
                    .tensors
                    .iter()
                    .filter_map(|(name, _, values)| {
                        Some((name.strip_prefix(first.as_str())?.to_owned(), values.clone()))
                    })
                    .filter(|(rest, _)| rest.starts_with(".feature_"))
                    .collect();
                for (name, _, values) in &mut self.tensors {
                    if let Some(copy) = name.strip_prefix(path).and_then(|rest| shared.get(rest)) {
                        values.clone_from(copy);
                    }
                }
            }
        }
        self.head(&format!("{path}.head"), meta, 2 * TCAF_REDUCED);
        let children = ["feature_reduction", "feature_compute", "head"].map(String::from);
        self.module(path, "Tcaf", &children, json!({}));
    }

    /// A single-image head at `path`: a `CompositeField4`, wrapped as `TBaseSingleImage` in a
    /// tracking network.
    fn single_image_head(&mut self, path: &str, meta: &HeadMeta, features: usize, tracking: bool) {
        if tracking {
            self.head(&format!("{path}.head"), meta, features);
            self.module(path, "TBaseSingleImage", &["head".into()], json!({}));
        } else {
            self.head(path, meta, features);
        }
    }

    /// openpifpaf's `CompositeField4`: dropout (p 0), 1x1 convolution with bias, pixel shuffle.
    fn head(&mut self, path: &str, meta: &HeadMeta, features: usize) {
        let layout = meta.layout();
        let upsample = meta.strides().upsample();
        self.module(&format!("{path}.dropout"), "Dropout2d", &[], json!({"p": 0.0, "inplace": false}));
        let out = layout.n_fields * layout.n_components() * upsample * upsample;
        self.conv(&format!("{path}.conv"), features, out, 1, 1, 1, true);
        let mut children = vec!["dropout".to_owned(), "conv".to_owned()];
        if upsample > 1 {
            self.module(&format!("{path}.upsample_op"), "PixelShuffle", &[], json!({"upscale_factor": upsample}));
            children.push("upsample_op".to_owned());
        }
        self.module(path, "CompositeField4", &children, json!({}));
    }
}
