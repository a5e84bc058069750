//! The localization loss (paper eq. 4, openpifpaf `components.Regression`): a Laplace loss on
//! the L2 distance of the vector to its target with `b_min` inside the norm, relative to half
//! the target's scale, soft-clamped, with the learned spread `b`.

use burn::tensor::Tensor;

use super::targets::VectorTargets;
use super::{LossConfig, soft_clamp, softplus, uncertainty};

/// ln 2 as openpifpaf writes it (to five digits), kept for equal loss values.
#[allow(clippy::approx_constant)]
const LN_2_AS_OPENPIFPAF: f64 = 0.69314;

/// The elementwise loss of one vector, 0 where its target is unknown.
///
/// # Shapes
/// - `x`, `y`, `scale`, `spread`: `[batch, fields, 1, height, width]` (raw head outputs)
/// - output: the same
pub(crate) fn loss(config: &LossConfig, [x, y, scale, spread]: [Tensor<5>; 4], t: &VectorTargets) -> Tensor<5> {
    // a missing target scale is imputed with the (detached) predicted one
    let t_scale = t.scale.clone().mask_where(t.scale_missing.clone(), softplus(scale.detach()));
    let dx = x - t.dx.clone();
    let dy = y - t.dy.clone();
    let d = (dx.clone() * dx + dy.clone() * dy + t.bmin.clone() * t.bmin.clone()).sqrt();
    // 68% inside sigma = scale / 2
    let mut l = d / (t_scale * 0.5);
    if let Some(max) = config.regression_soft_clamp {
        l = soft_clamp(l, max);
    }
    // log b = ½ log s² + ln 2: sigma = b / 2
    let log_b = uncertainty(spread) * 0.5 + LN_2_AS_OPENPIFPAF;
    let l = l * log_b.clone().neg().exp() + log_b;
    l.mask_fill(t.known.clone().bool_not(), 0.0)
}
