//! The CIF training targets (openpifpaf `encoder.Cif`): around every keypoint a 4x4 patch of
//! cells with intensity 1, the regression to the keypoint, `b_min` and the joint scale (the
//! instance scale times the keypoint's sigma); a cell between two keypoints of the same type
//! belongs to the closer one. NaN marks what the loss ignores: the regressions, `b_min` and
//! scales away from keypoints, and the intensity over the background mask.

use ndarray::Array4;

use super::rescaler::{AnnRescaler, GroundTruth, Suppression};
use super::{PADDING, PaddedTargets};
use crate::headmeta::CifMeta;

/// Side of the patch of cells around a keypoint.
const SIDE: usize = 4;

/// CIF encoder settings.
#[derive(Debug, Clone)]
pub struct CifEncoder {
    meta: CifMeta,
    rescaler: AnnRescaler,
    /// Keypoints of visibility at most this are not encoded (0).
    pub v_threshold: f32,
    /// `b_min` in pixels (`--cocokp-bmin`, 0.1).
    pub bmin: f64,
}

impl CifEncoder {
    /// The encoder of the head `meta`, with openpifpaf's defaults.
    pub fn new(meta: &CifMeta) -> Self {
        let rescaler = AnnRescaler::new(meta.strides.stride(), &meta.pose, Suppression::default());
        Self { meta: meta.clone(), rescaler, v_threshold: 0.0, bmin: 0.1 }
    }

    /// The targets for `annotations` on an image of `(width, height)` pixels whose content
    /// covers `valid_area` (`[x, y, w, h]`, pixels; outside it the targets are masked).
    ///
    /// # Shapes
    /// - output: `(n_keypoints, 5, (height - 1) / stride + 1, (width - 1) / stride + 1)` with
    ///   components `[intensity, dx, dy, b_min, scale]`
    pub fn encode(
        &self,
        annotations: &[GroundTruth],
        size: (usize, usize),
        valid_area: Option<[f64; 4]>,
    ) -> Array4<f32> {
        let n = self.meta.keypoints.len();
        let bg_mask = self.rescaler.bg_mask(annotations, size, (SIDE as f32 - 1.0) / 2.0);
        let mut targets = PaddedTargets::new(n, self.meta.layout().target_components(), &bg_mask);
        let bmin = (self.bmin / self.rescaler.stride() as f64) as f32;
        for keypoints in self.rescaler.keypoint_sets(annotations) {
            let scale = self.rescaler.scale(&keypoints);
            for (f, &[x, y, v]) in keypoints.iter().enumerate().take(n) {
                if v <= self.v_threshold {
                    continue;
                }
                let joint_scale = (scale * f64::from(self.meta.sigmas[f])) as f32;
                fill(&mut targets, f, x, y, bmin, joint_scale);
            }
        }
        targets.into_targets(valid_area.map(|va| self.rescaler.valid_area(va)))
    }
}

/// The patch of keypoint type `f` at `(x, y)` (field cells).
fn fill(targets: &mut PaddedTargets, f: usize, x: f32, y: f32, bmin: f32, scale: f32) {
    let offset = (SIDE as f32 - 1.0) / 2.0;
    // the patch's first cell, in padded cells (numpy rounds half to even)
    let corner = |v: f32| (v - offset).round_ties_even() as i64 + PADDING as i64;
    let (min_x, min_y) = (corner(x), corner(y));
    let (h, w) = targets.padded_dim();
    if min_x < 0 || min_y < 0 || min_x as usize + SIDE > w || min_y as usize + SIDE > h {
        return;
    }
    let (min_x, min_y) = (min_x as usize, min_y as usize);
    // the keypoint relative to the patch centre, in double precision as openpifpaf
    let centre = |min: usize| min as f64 + f64::from(offset) - PADDING as f64;
    let (ox, oy) = (f64::from(x) - centre(min_x), f64::from(y) - centre(min_y));
    for r in 0..SIDE {
        for c in 0..SIDE {
            // the sink: the vector from each cell of the patch to its centre
            let sink = |k: usize| f64::from(offset - k as f32);
            let (dx, dy) = (sink(c) + ox, sink(r) + oy);
            // as numpy's norm
            let d = (dx * dx + dy * dy).sqrt();
            targets.claim(f, (min_y + r, min_x + c), d, false, &[1.0, dx as f32, dy as f32, bmin, scale]);
        }
    }
}
