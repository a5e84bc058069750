//! The confidence loss (paper eq. 3, openpifpaf `components.Bce`): binary cross-entropy with the
//! focal modification, written as a smooth-L1 pull of the logit towards a detached target so
//! that its gradient is the focal BCE gradient, with the background clamp, the soft clamp, the
//! foreground's learned uncertainty and the per-field weights.

use burn::tensor::Tensor;
use burn::tensor::activation::sigmoid;

use super::targets::ConfidenceTargets;
use super::{LossConfig, smooth_l1, soft_clamp, softplus, uncertainty};

/// The elementwise confidence loss, 0 where the intensity is unknown.
///
/// # Shapes
/// - `logit`, `spread`: `[batch, fields, 1, height, width]` (raw head outputs)
/// - output: the same
pub(crate) fn loss(config: &LossConfig, logit: Tensor<5>, spread: Tensor<5>, t: &ConfidenceTargets) -> Tensor<5> {
    let detached = logit.clone().detach();
    let signed = t.sign.clone() * detached.clone();
    // p̄: the probability the prediction gives to the wrong class
    let p_bar = sigmoid(-signed.clone());
    let mut focal = Tensor::ones_like(&p_bar);
    if config.focal_alpha != 0.0 {
        focal = focal * config.focal_alpha;
    }
    if config.focal_gamma > 0.0 {
        let p = -p_bar.clone() + 1.0;
        let neg_ln_p = softplus(-signed);
        let gamma = config.focal_gamma;
        let modification = power(p_bar.clone(), gamma) + power(p_bar.clone(), gamma - 1.0) * p * neg_ln_p * gamma;
        focal = focal * modification;
    }
    let target = detached.clone() + t.sign.clone() * p_bar * focal;
    let mut l = smooth_l1(logit - target);
    if let Some(clamp) = config.background_clamp {
        let background = detached.lower_elem(clamp).bool_and(t.foreground.clone().bool_not());
        l = l.mask_fill(background, 0.0);
    }
    if let Some(max) = config.bce_soft_clamp {
        l = soft_clamp(l, max);
    }
    // the foreground's uncertainty: ½ l e^{-s} + ½ s with s = 3 tanh(spread / 3)
    let s = uncertainty(spread);
    let modified = l.clone() * s.clone().neg().exp() * 0.5 + s * 0.5;
    l.mask_where(t.foreground.clone(), modified).mask_fill(t.known.clone().bool_not(), 0.0)
}

/// `x^e`, exactly 1 for `e = 0` and `x` for `e = 1` (openpifpaf's default `--focal-gamma 1`):
/// a GPU's `pow` is undefined at `0^0` (SPIR-V's `Pow`), and `p̄` is 0 wherever the sigmoid
/// underflows, at the very negative background logits the background clamp masks out; a NaN
/// there reaches the gradient even through the mask (`0 · NaN`).
fn power(x: Tensor<5>, e: f64) -> Tensor<5> {
    if e == 0.0 {
        Tensor::ones_like(&x)
    } else if e == 1.0 {
        x
    } else {
        x.powf_scalar(e)
    }
}
