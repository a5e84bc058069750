//! The scale loss (paper eq. 5, openpifpaf `components.Scale`): `|softplus(ŝ) - s| / (b (0.1 +
//! s))`, soft-clamped, through a smooth L1.

use burn::tensor::Tensor;

use super::targets::ScaleTargets;
use super::{LossConfig, smooth_l1, soft_clamp, softplus};

/// The elementwise loss of one scale, 0 where its target is unknown.
///
/// # Shapes
/// - `scale`: `[batch, fields, 1, height, width]` (raw head output)
/// - output: the same
pub(crate) fn loss(config: &LossConfig, scale: Tensor<5>, t: &ScaleTargets) -> Tensor<5> {
    let d = (softplus(scale) - t.scale.clone()).abs();
    let mut d = d / ((t.scale.clone() + 0.1) * config.b_scale);
    if let Some(max) = config.scale_soft_clamp {
        d = soft_clamp(d, max);
    }
    smooth_l1(d).mask_fill(t.known.clone().bool_not(), 0.0)
}
