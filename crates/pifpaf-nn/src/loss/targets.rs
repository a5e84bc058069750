//! The training targets of one head for a batch, turned on the host into what the loss
//! components need: masks where openpifpaf masks with NaN, and NaN replaced by values that keep
//! every element of the loss finite (masked elements are then filled with zeros, so no NaN can
//! reach a sum or a gradient).

use burn::tensor::{Bool, Device, Tensor, TensorData};
use ndarray::{ArrayView5, Axis};
use pifpaf::headmeta::FieldLayout;

use crate::{Error, Result};

/// One target component as a tensor of shape `[batch, fields, 1, height, width]`.
pub(crate) type Component = Tensor<5>;
/// A mask of shape `[batch, fields, 1, height, width]`.
pub(crate) type Mask = Tensor<5, Bool>;

/// The confidence target (openpifpaf `Bce`).
pub(crate) struct ConfidenceTargets {
    /// Where the intensity is known (`t >= 0`; NaN is not).
    pub known: Mask,
    /// Where the intensity is positive: the foreground.
    pub foreground: Mask,
    /// `+1` on the foreground, `-1` elsewhere.
    pub sign: Component,
}

/// The targets of one vector (openpifpaf `Regression`).
pub(crate) struct VectorTargets {
    /// Where both offsets are finite.
    pub known: Mask,
    /// The offsets, 0 where unknown.
    pub dx: Component,
    /// See `dx`.
    pub dy: Component,
    /// `b_min`, 0.1 where NaN (openpifpaf's imputation).
    pub bmin: Component,
    /// The scale, 1 where NaN.
    pub scale: Component,
    /// Where the scale is NaN: it is imputed from the prediction.
    pub scale_missing: Mask,
}

/// The targets of one scale (openpifpaf `Scale`).
pub(crate) struct ScaleTargets {
    /// Where the scale is finite.
    pub known: Mask,
    /// The scale, 1 where unknown.
    pub scale: Component,
}

/// A head's targets for a batch.
pub struct HeadTargets {
    pub(crate) confidence: ConfidenceTargets,
    pub(crate) vectors: Vec<VectorTargets>,
    pub(crate) scales: Vec<ScaleTargets>,
    shape: [usize; 5],
}

impl HeadTargets {
    /// The targets of a batch, `targets` in the encoders' layout for a head of `layout`.
    ///
    /// # Shapes
    /// - `targets`: `[batch, fields, target components, height, width]`
    ///   (see [`FieldLayout::target_components`])
    pub fn new(layout: FieldLayout, targets: ArrayView5<f32>, device: &Device) -> Result<Self> {
        let (b, f, c, h, w) = targets.dim();
        if layout.n_confidences != 1 || layout.n_vectors > layout.n_scales {
            return Err(Error::Training(format!("no targets for a head of layout {layout:?}")));
        }
        if f != layout.n_fields || c != layout.target_components() {
            return Err(Error::Training(format!(
                "targets of shape {:?} do not fit a head of {} fields with {} target components",
                targets.dim(),
                layout.n_fields,
                layout.target_components()
            )));
        }
        let shape = [b, f, 1, h, w];
        let component = |i: usize| targets.index_axis(Axis(2), i);
        let floats = |values: Vec<f32>| Tensor::<5>::from_data(TensorData::new(values, shape), device);
        let mask = |values: Vec<bool>| Tensor::<5, Bool>::from_data(TensorData::new(values, shape), device);
        let map = |i: usize, op: &dyn Fn(f32) -> f32| component(i).iter().map(|&v| op(v)).collect::<Vec<_>>();
        let test = |i: usize, op: &dyn Fn(f32) -> bool| component(i).iter().map(|&v| op(v)).collect::<Vec<_>>();
        let finite_or = |fallback: f32| move |v: f32| if v.is_finite() { v } else { fallback };

        let intensity = layout.target_intensity();
        let confidence = ConfidenceTargets {
            known: mask(test(intensity, &|v| v >= 0.0)),
            foreground: mask(test(intensity, &|v| v > 0.0)),
            sign: floats(map(intensity, &|v| if v > 0.0 { 1.0 } else { -1.0 })),
        };
        let vectors = (0..layout.n_vectors)
            .map(|i| {
                let (x, y) = (layout.target_vector_x(i), layout.target_vector_x(i) + 1);
                let known =
                    component(x).iter().zip(component(y)).map(|(a, b)| a.is_finite() && b.is_finite()).collect();
                // every vector has its scale (CIF: one of each, CAF: two)
                let scale = layout.target_scale(i);
                VectorTargets {
                    known: mask(known),
                    dx: floats(map(x, &finite_or(0.0))),
                    dy: floats(map(y, &finite_or(0.0))),
                    bmin: floats(map(layout.target_bmin(i), &|v| if v.is_nan() { 0.1 } else { v })),
                    scale: floats(map(scale, &finite_or(1.0))),
                    scale_missing: mask(test(scale, &|v| v.is_nan())),
                }
            })
            .collect();
        let scales = (0..layout.n_scales)
            .map(|i| {
                let s = layout.target_scale(i);
                ScaleTargets { known: mask(test(s, &|v| v.is_finite())), scale: floats(map(s, &finite_or(1.0))) }
            })
            .collect();
        Ok(Self { confidence, vectors, scales, shape })
    }

    /// The batch size.
    pub fn batch_size(&self) -> usize {
        self.shape[0]
    }

    /// `[batch, fields, height, width]` of the fields these targets are for.
    pub fn field_shape(&self) -> [usize; 4] {
        [self.shape[0], self.shape[1], self.shape[3], self.shape[4]]
    }
}
