//! The parts of openpifpaf's tracking networks (paper Sec. IV-B, Fig. 3): the Temporal
//! Composite Association Field head and the feature cache that supplies it with the previous
//! frame (openpifpaf `network.tracking_heads.Tcaf`, `network.running_cache.RunningCache`).
//!
//! A tracking network runs its base network once per frame. Its single-image heads read the
//! current frame's features; the TCAF head reduces both frames' features to 512 channels each,
//! concatenates them (current first) and maps them through one more 1x1 convolution to the
//! composite field. The reduction and that convolution are shared by all TCAF heads of a
//! network (one per tracking dataset it was trained on), each with its own composite field.

use burn::module::Module;
use burn::tensor::Tensor;

use crate::Result;
use crate::layers::ConvBn;
use crate::loader::Loader;

/// The features of openpifpaf's `Tcaf` heads: `feature_reduction` and `feature_compute`, which
/// every TCAF head of a network shares (the class attributes `_global_feature_reduction` and
/// `_global_feature_compute`, `network/tracking_heads.py:50-67`), each head adding its own
/// composite field (`Tcaf.head`) over them.
#[derive(Module, Debug)]
pub struct TcafFeatures {
    /// `feature_reduction`: 1x1 convolution to 512 channels and ReLU, applied to each frame.
    pub feature_reduction: ConvBn,
    /// `feature_compute`: 1x1 convolution over both frames' reduced features and ReLU.
    pub feature_compute: ConvBn,
}

impl TcafFeatures {
    /// Both frames reduced, concatenated (current first) and computed on: the input of every
    /// TCAF head's composite field, whose joint 1 is in the current frame and joint 2 in the
    /// previous one.
    ///
    /// # Shapes
    /// - `current`, `previous`: `[batch, features, height, width]`
    /// - output: `[batch, 2 reduced, height, width]`
    pub fn forward(&self, current: Tensor<4>, previous: Tensor<4>) -> Tensor<4> {
        let reduced =
            Tensor::cat(vec![self.feature_reduction.forward(current), self.feature_reduction.forward(previous)], 1);
        self.feature_compute.forward(reduced)
    }

    /// The features of the TCAF head at `path`, over base-network features of `channels`.
    pub(crate) fn load(loader: &mut Loader, path: &str, channels: usize) -> Result<Self> {
        let mut single = |part: &str, in_channels: usize| -> Result<ConvBn> {
            let part_path = format!("{path}.{part}");
            let mut units = ConvBn::load_sequential(loader, &part_path)?;
            match (units.pop(), units.is_empty()) {
                (Some(unit), true) if unit.relu && unit.geometry.kernel == [1, 1] => {
                    let (input, out) = unit.channels();
                    match in_channels == input {
                        true => Ok(unit),
                        false => Err(loader.fail(
                            &part_path,
                            format!("takes {input} channels where {in_channels} are computed ({out} out)"),
                        )),
                    }
                }
                _ => Err(loader.fail(&part_path, "expected one 1x1 convolution and a ReLU")),
            }
        };
        let feature_reduction = single("feature_reduction", channels)?;
        let reduced = feature_reduction.channels().1;
        let feature_compute = single("feature_compute", 2 * reduced)?;
        Ok(Self { feature_reduction, feature_compute })
    }

    /// The parts a TCAF head shares with the others.
    pub(crate) const PARTS: [&str; 2] = ["feature_reduction", "feature_compute"];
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
