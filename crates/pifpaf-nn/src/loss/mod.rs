//! The training loss (paper Sec. IV-B, eq. 2-5; openpifpaf `network.losses`): per head a
//! composite loss of confidence (`bce`), localization (`regression`) and scale (`scale`)
//! components, summed over fields and pixels and divided by the batch size; the heads'
//! components weighted by their lambdas into one total.
//!
//! Every function takes the heads' raw training-mode outputs (see
//! [`CompositeField4::forward_raw`](crate::head::CompositeField4::forward_raw)) and the
//! encoders' targets ([`HeadTargets`]) and is differentiable where openpifpaf's is: the focal
//! target of the confidence loss and the imputed scales are detached, as there.

mod bce;
mod regression;
mod scale;
mod targets;

use burn::tensor::Tensor;
use pifpaf::headmeta::{FieldLayout, HeadMeta};

pub use targets::HeadTargets;

use crate::{Error, Result};

/// The loss settings, with openpifpaf's defaults and CLI names.
#[derive(Debug, Clone, PartialEq)]
pub struct LossConfig {
    /// `--focal-alpha`: scale of the focal modification (0: none).
    pub focal_alpha: f64,
    /// `--focal-gamma`: focal exponent (0: plain BCE).
    pub focal_gamma: f64,
    /// `--bce-soft-clamp`.
    pub bce_soft_clamp: Option<f64>,
    /// `--bce-background-clamp`: background logits below this have no loss.
    pub background_clamp: Option<f64>,
    /// `--b-scale`: Laplace width of the scale loss.
    pub b_scale: f64,
    /// `--scale-soft-clamp`.
    pub scale_soft_clamp: Option<f64>,
    /// `--regression-soft-clamp`.
    pub regression_soft_clamp: Option<f64>,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            focal_alpha: 0.5,
            focal_gamma: 1.0,
            bce_soft_clamp: Some(5.0),
            background_clamp: Some(-15.0),
            b_scale: 1.0,
            scale_soft_clamp: Some(5.0),
            regression_soft_clamp: Some(5.0),
        }
    }
}

impl LossConfig {
    fn validate(&self) -> Result<()> {
        let clamps = [self.bce_soft_clamp, self.scale_soft_clamp, self.regression_soft_clamp];
        if !(self.focal_gamma >= 0.0 && self.focal_alpha.is_finite() && self.b_scale > 0.0)
            || clamps.iter().flatten().any(|c| c.is_nan() || *c <= 0.0)
        {
            return Err(Error::Training(format!("invalid loss settings {self:?}")));
        }
        Ok(())
    }
}

/// openpifpaf's `SoftClamp`: above `max`, `max + ln(1 - max + l)`, so the gradient falls off
/// like `1 / l` instead of staying constant.
fn soft_clamp(l: Tensor<5>, max: f64) -> Tensor<5> {
    let above = l.clone().greater_elem(max);
    // clamped below so that the unused branch stays finite
    let clamped = (l.clone() - (max - 1.0)).clamp_min(1.0).log() + max;
    l.mask_where(above, clamped)
}

/// The sum of all elements, as a reduction along one axis: burn's whole-tensor `sum` takes, on
/// CubeCL devices with float atomics, a kernel that crashes lavapipe's shader compiler (Mesa
/// 25.0 on LLVM 15, in `create_compute_pipeline`).
///
/// # Shapes
/// - output: `[1]`
fn sum_all(x: Tensor<5>) -> Tensor<1> {
    let n = x.shape().num_elements();
    x.reshape([n]).sum_dim(0)
}

/// PyTorch's `smooth_l1_loss(d, 0)` with beta 1: `½ d²` inside `|d| < 1`, `|d| - ½` outside.
fn smooth_l1(d: Tensor<5>) -> Tensor<5> {
    let a = d.clone().abs();
    let inside = a.clone().lower_elem(1.0);
    (a - 0.5).mask_where(inside, d.clone() * d * 0.5)
}

/// Softplus `ln(1 + e^x)` (PyTorch's, as openpifpaf's losses use it), with its lower tail
/// `e^x` below -15 (equal to float32 precision): burn's `log1p` becomes `ln(1 + e^x)` on a GPU,
/// which rounds to 0 there, and an imputed scale of 0 divides the localization loss by 0
/// (inf, masked out, and `0 · inf` = NaN in the gradient).
fn softplus(x: Tensor<5>) -> Tensor<5> {
    let tail = x.clone().lower_elem(-15.0);
    burn::tensor::activation::softplus(x.clone(), 1.0).mask_where(tail, x.clamp_max(-15.0).exp())
}

/// The learned spread as openpifpaf bounds it: `3 tanh(b / 3)`.
fn uncertainty(spread: Tensor<5>) -> Tensor<5> {
    (spread / 3.0).tanh() * 3.0
}

/// The composite loss of one head (openpifpaf `CompositeLoss`): three losses, named
/// `<dataset>.<head>.c`, `.vec` and `.scales`.
#[derive(Debug, Clone)]
pub struct CompositeLoss {
    prefix: String,
    layout: FieldLayout,
    weights: Option<Vec<f32>>,
}

impl CompositeLoss {
    /// The loss of `meta`'s head; `weights` per field are openpifpaf's `training_weights`.
    pub fn new(meta: &HeadMeta, weights: Option<Vec<f32>>) -> Result<Self> {
        let layout = meta.layout();
        if weights.as_ref().is_some_and(|w| w.len() != layout.n_fields || w.iter().any(|v| !v.is_finite())) {
            return Err(Error::Training(format!("{}: need {} finite training weights", meta.name(), layout.n_fields)));
        }
        if layout.n_confidences != 1 || layout.n_vectors > layout.n_scales {
            return Err(Error::Training(format!("{}: no loss for this head's layout {layout:?}", meta.name())));
        }
        let prefix = format!("{}.{}", meta.dataset(), meta.name());
        Ok(Self { prefix, layout, weights })
    }

    /// The names of this head's losses, in the order [`forward`](Self::forward) returns them.
    pub fn names(&self) -> [String; 3] {
        [".c", ".vec", ".scales"].map(|suffix| format!("{}{suffix}", self.prefix))
    }

    /// The confidence, localization and scale losses, each summed and divided by the batch size.
    ///
    /// # Shapes
    /// - `x`: `[batch, fields, components, height, width]`, the raw head output
    /// - output: three `[1]`
    pub fn forward(&self, config: &LossConfig, x: Tensor<5>, t: &HeadTargets) -> Result<[Tensor<1>; 3]> {
        let [b, f, c, h, w] = x.dims();
        if [b, f, h, w] != t.field_shape() || c != self.layout.n_components() {
            return Err(Error::Training(format!(
                "{}: a head output of shape {:?} does not fit targets of {:?}",
                self.prefix,
                x.dims(),
                t.field_shape()
            )));
        }
        let component = |i: usize| x.clone().narrow(2, i, 1);
        let spread = component(self.layout.spread());
        let weights = self
            .weights
            .as_ref()
            .map(|w| Tensor::<5>::from_data(burn::tensor::TensorData::new(w.clone(), [1, f, 1, 1, 1]), &x.device()));
        let total = |parts: Vec<Tensor<5>>| {
            let sum = parts.into_iter().map(|l| match &weights {
                Some(w) => sum_all(l * w.clone()),
                None => sum_all(l),
            });
            sum.reduce(|a, b| a + b).unwrap_or_else(|| Tensor::zeros([1], &x.device())) / b as f64
        };

        let confidence = bce::loss(config, component(self.layout.confidence(0)), spread.clone(), &t.confidence);
        let vectors = t
            .vectors
            .iter()
            .enumerate()
            .map(|(i, tv)| {
                let vx = self.layout.vector_x(i);
                let parts = [component(vx), component(vx + 1), component(self.layout.scale(i)), spread.clone()];
                regression::loss(config, parts, tv)
            })
            .collect();
        let scales = t
            .scales
            .iter()
            .enumerate()
            .map(|(i, ts)| scale::loss(config, component(self.layout.scale(i)), ts))
            .collect();
        Ok([total(vec![confidence]), total(vectors), total(scales)])
    }
}

/// The losses of all heads and their weighted total (openpifpaf `MultiHeadLoss`).
#[derive(Debug, Clone)]
pub struct MultiHeadLoss {
    config: LossConfig,
    heads: Vec<CompositeLoss>,
    lambdas: Vec<f64>,
}

/// What [`MultiHeadLoss::forward`] computes.
pub struct Losses {
    /// The weighted total of the losses computed, to back-propagate.
    pub total: Tensor<1>,
    /// Its value.
    pub total_value: f64,
    /// Every head's losses by name, as [`MultiHeadLoss::names`] lists them; `None` for the
    /// heads without targets.
    pub values: Vec<Option<f64>>,
}

impl MultiHeadLoss {
    /// The loss of `heads`, each component weighted by its lambda (`--lambdas` per head
    /// component; `None`: all 1).
    pub fn new(config: LossConfig, heads: Vec<CompositeLoss>, lambdas: Option<Vec<f64>>) -> Result<Self> {
        config.validate()?;
        let n = heads.len() * 3;
        let lambdas = lambdas.unwrap_or_else(|| vec![1.0; n]);
        if lambdas.len() != n || lambdas.iter().any(|l| !(*l >= 0.0 && l.is_finite())) {
            return Err(Error::Training(format!("need {n} non-negative lambdas, one per head loss, got {lambdas:?}")));
        }
        Ok(Self { config, heads, lambdas })
    }

    /// The names of the losses, e.g. `cocokp.cif.c`.
    pub fn names(&self) -> Vec<String> {
        self.heads.iter().flat_map(CompositeLoss::names).collect()
    }

    /// The losses of the raw head outputs `outputs` against `targets`, one of each per head; an
    /// error when a loss is not finite (openpifpaf raises there too).
    ///
    /// A head without targets (a batch of another dataset of a multi-dataset run) has no loss
    /// and adds nothing to the total, whether its output was computed or not (openpifpaf
    /// `MultiHeadLoss` and `CompositeLoss` skip `None` targets); the total needs one head with
    /// targets.
    pub fn forward(&self, outputs: Vec<Option<Tensor<5>>>, targets: &[Option<HeadTargets>]) -> Result<Losses> {
        if outputs.len() != self.heads.len() || targets.len() != self.heads.len() {
            return Err(Error::Training(format!(
                "{} heads, {} outputs and {} targets",
                self.heads.len(),
                outputs.len(),
                targets.len()
            )));
        }
        // per head with targets: its index and its three losses
        let mut parts: Vec<(usize, [Tensor<1>; 3])> = Vec::new();
        for (i, ((head, x), t)) in self.heads.iter().zip(outputs).zip(targets).enumerate() {
            match (x, t) {
                (Some(x), Some(t)) => parts.push((i, head.forward(&self.config, x, t)?)),
                (None, Some(_)) => {
                    return Err(Error::Training(format!("{}: targets for a head not computed", head.prefix)));
                }
                (_, None) => {}
            }
        }
        let computed: Vec<Tensor<1>> = parts.iter().flat_map(|(_, l)| l.iter().map(|p| p.clone().detach())).collect();
        if computed.is_empty() {
            return Err(Error::Training("no head has targets: nothing to train".into()));
        }
        let computed: Vec<f64> = Tensor::cat(computed, 0)
            .into_data()
            .convert::<f64>()
            .try_into_vec()
            .map_err(|e| Error::Training(format!("reading the losses: {e:?}")))?;
        let mut values = vec![None; self.lambdas.len()];
        for ((i, _), three) in parts.iter().zip(computed.chunks(3)) {
            values[3 * i..3 * i + 3].iter_mut().zip(three).for_each(|(v, l)| *v = Some(*l));
        }
        let names = self.names();
        if let Some((name, value)) =
            names.iter().zip(&values).find_map(|(n, v)| v.filter(|v| !v.is_finite()).map(|v| (n, v)))
        {
            return Err(Error::Training(format!("loss {name} is not finite ({value})")));
        }
        let total_value = values.iter().zip(&self.lambdas).filter_map(|(v, l)| v.map(|v| v * l)).sum();
        let total = parts
            .into_iter()
            .flat_map(|(i, three)| three.into_iter().zip(&self.lambdas[3 * i..3 * i + 3]))
            .map(|(l, &lambda)| l * lambda)
            .reduce(|a, b| a + b)
            .ok_or_else(|| Error::Training("no heads to train".into()))?;
        Ok(Losses { total, total_value, values })
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, TensorData};
    use ndarray::Array5;
    use pifpaf::headmeta::{PoseHeads, Strides};
    use pifpaf::metadata::Dataset;

    use super::*;

    /// Every head of `dataset` at stride 16, with its loss.
    fn heads(dataset: Dataset) -> Vec<(HeadMeta, CompositeLoss)> {
        let heads = PoseHeads::new(dataset, Strides::new(16, 1).unwrap(), false).unwrap();
        [HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf)]
            .into_iter()
            .map(|meta| {
                let loss = CompositeLoss::new(&meta, None).unwrap();
                (meta, loss)
            })
            .collect()
    }

    /// Zero outputs and targets of one image of 3 x 4 cells, all background.
    fn output_and_targets(meta: &HeadMeta, device: &Device) -> (Tensor<5>, HeadTargets) {
        let layout = meta.layout();
        let shape = [1, layout.n_fields, layout.n_components(), 3, 4];
        let x = Tensor::<5>::from_data(TensorData::new(vec![0.0f32; shape.iter().product()], shape), device);
        let mut t = Array5::<f32>::from_elem((1, layout.n_fields, layout.target_components(), 3, 4), f32::NAN);
        t.index_axis_mut(ndarray::Axis(2), layout.target_intensity()).fill(0.0);
        (x, HeadTargets::new(layout, t.view(), device).unwrap())
    }

    #[test]
    fn heads_without_targets_have_no_loss() {
        let device = Device::flex();
        let all: Vec<_> = heads(Dataset::COCOKP).into_iter().chain(heads(Dataset::ANIMALPOSE)).collect();
        let loss =
            MultiHeadLoss::new(LossConfig::default(), all.iter().map(|(_, l)| l.clone()).collect(), None).unwrap();
        let (mut outputs, mut targets) = (Vec::new(), Vec::new());
        for (i, (meta, _)) in all.iter().enumerate() {
            let (x, t) = output_and_targets(meta, &device);
            // the animal heads: a batch of people; the person CAF output not computed
            outputs.push((i != 1).then_some(x));
            targets.push((i < 2).then_some(t));
        }
        assert!(loss.forward(outputs.clone(), &targets).is_err(), "targets of a head not computed");
        outputs[1] = Some(output_and_targets(&all[1].0, &device).0);
        let out = loss.forward(outputs.clone(), &targets).unwrap();
        assert_eq!(out.values.len(), 12);
        assert!(out.values[..6].iter().all(|v| v.is_some_and(f64::is_finite)), "{:?}", out.values);
        assert!(out.values[6..].iter().all(Option::is_none), "{:?}", out.values);
        let sum: f64 = out.values.iter().flatten().sum();
        assert!((out.total_value - sum).abs() < 1e-9);
        let none: Vec<Option<HeadTargets>> = (0..4).map(|_| None).collect();
        assert!(loss.forward(outputs, &none).is_err(), "no targets at all");
    }
}
