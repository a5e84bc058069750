//! The parts of openpifpaf's tracking networks (paper Sec. IV-B, Fig. 3): the Temporal
//! Composite Association Field head and the feature cache that supplies it with the previous
//! frame (openpifpaf `network.tracking_heads.Tcaf`, `network.running_cache.RunningCache`).
//!
//! A tracking network runs its base network once per frame. Its single-image heads read the
//! current frame's features; the TCAF head reduces both frames' features to 512 channels each,
//! concatenates them (current first) and maps them through one more 1x1 convolution to the
//! composite field.

use burn::module::Module;
use burn::tensor::Tensor;
use pifpaf::headmeta::HeadMeta;

use crate::Result;
use crate::head::CompositeField4;
use crate::layers::ConvBn;
use crate::loader::Loader;

/// openpifpaf's `Tcaf` head.
#[derive(Module, Debug)]
pub struct Tcaf {
    /// `feature_reduction`: 1x1 convolution to 512 channels and ReLU, applied to each frame.
    pub feature_reduction: ConvBn,
    /// `feature_compute`: 1x1 convolution over both frames' reduced features and ReLU.
    pub feature_compute: ConvBn,
    /// The composite field of the temporal associations.
    pub head: CompositeField4,
}

impl Tcaf {
    /// The TCAF fields in eval layout, joint 1 of each association in the current frame and
    /// joint 2 in the previous one.
    ///
    /// # Shapes
    /// - `current`, `previous`: `[batch, features, height, width]`
    /// - output: `[batch, keypoints, 8, height', width']`
    pub fn forward(&self, current: Tensor<4>, previous: Tensor<4>) -> Tensor<5> {
        self.head.forward(self.features(current, previous))
    }

    /// The raw TCAF output as in training ([`CompositeField4::forward_raw`]).
    ///
    /// # Shapes
    /// - `current`, `previous`: `[batch, features, height, width]`
    /// - output: `[batch, keypoints, 8, height', width']`
    pub fn forward_raw(&self, current: Tensor<4>, previous: Tensor<4>) -> Tensor<5> {
        self.head.forward_raw(self.features(current, previous))
    }

    /// Both frames reduced, concatenated (current first) and computed on.
    fn features(&self, current: Tensor<4>, previous: Tensor<4>) -> Tensor<4> {
        let reduced =
            Tensor::cat(vec![self.feature_reduction.forward(current), self.feature_reduction.forward(previous)], 1);
        self.feature_compute.forward(reduced)
    }

    pub(crate) fn load(loader: &mut Loader, path: &str, meta: &HeadMeta) -> Result<Self> {
        let mut single = |part: &str, in_channels: Option<usize>| -> Result<ConvBn> {
            let part_path = format!("{path}.{part}");
            let mut units = ConvBn::load_sequential(loader, &part_path)?;
            match (units.pop(), units.is_empty()) {
                (Some(unit), true) if unit.relu && unit.conv.kernel_size == [1, 1] => {
                    let [out, input, ..] = unit.conv.weight.dims();
                    match in_channels {
                        Some(expected) if expected != input => Err(loader.fail(
                            &part_path,
                            format!("takes {input} channels where {expected} are computed ({out} out)"),
                        )),
                        _ => Ok(unit),
                    }
                }
                _ => Err(loader.fail(&part_path, "expected one 1x1 convolution and a ReLU")),
            }
        };
        let feature_reduction = single("feature_reduction", None)?;
        let [reduced, ..] = feature_reduction.conv.weight.dims();
        let feature_compute = single("feature_compute", Some(2 * reduced))?;
        let head = CompositeField4::load(loader, &format!("{path}.head"), meta)?;
        Ok(Self { feature_reduction, feature_compute, head })
    }
}

/// The previous frame's base-network features: openpifpaf's `RunningCache` with
/// `cached_items = [0, -1]`, as a tracking network keeps it in evaluation.
#[derive(Debug, Default)]
pub struct FeatureCache {
    previous: Option<Tensor<4>>,
}

impl FeatureCache {
    /// An empty cache: the next frame is the first of a sequence.
    pub fn new() -> Self {
        Self::default()
    }

    /// The features to pair with `current`, which then become the previous frame's: the
    /// cached ones, or `current` itself on the first frame or when the frame size changed (the
    /// running cache substitutes the current frame for a missing or odd-sized one).
    pub fn exchange(&mut self, current: &Tensor<4>) -> Tensor<4> {
        let previous = self.previous.replace(current.clone());
        previous.filter(|p| p.dims() == current.dims()).unwrap_or_else(|| current.clone())
    }
}
