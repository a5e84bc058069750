//! The CIF training targets (openpifpaf `encoder.Cif`): around every keypoint a 4x4 patch of
//! cells with intensity 1, the regression to the keypoint, `b_min` and the joint scale (the
//! instance scale times the keypoint's sigma); a cell between two keypoints of the same type
//! belongs to the closer one. NaN marks what the loss ignores: the regressions, `b_min` and
//! scales away from keypoints, and the intensity over the background mask.

use ndarray::{Array3, Array4, ArrayViewMut3, s};

use super::rescaler::{AnnRescaler, GroundTruth, Suppression};
use crate::headmeta::CifMeta;

/// Side of the patch of cells around a keypoint.
const SIDE: usize = 4;
/// Cells of padding around the field while filling, so that patches may cross the border.
const PADDING: usize = 10;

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
        let (h, w) = bg_mask.dim();
        let mut fields = Fields::new(n, (h + 2 * PADDING, w + 2 * PADDING));
        for ((j, i), &foreground) in bg_mask.indexed_iter() {
            if !foreground {
                for f in 0..n {
                    fields.distance[[f, j + PADDING, i + PADDING]] = 1.0;
                    fields.intensity[[f, j + PADDING, i + PADDING]] = f32::NAN;
                }
            }
        }
        let bmin = (self.bmin / self.rescaler.stride() as f64) as f32;
        for keypoints in self.rescaler.keypoint_sets(annotations) {
            let scale = self.rescaler.scale(&keypoints);
            for (f, &[x, y, v]) in keypoints.iter().enumerate().take(n) {
                if v <= self.v_threshold {
                    continue;
                }
                let joint_scale = (scale * f64::from(self.meta.sigmas[f])) as f32;
                fields.fill(f, x, y, bmin, joint_scale);
            }
        }
        fields.into_targets((h, w), valid_area.map(|va| self.rescaler.valid_area(va)))
    }
}

/// The padded fields being filled.
struct Fields {
    intensity: Array3<f32>,
    /// `[dx, dy]` per field.
    regression: Array4<f32>,
    bmin: Array3<f32>,
    scale: Array3<f32>,
    /// Distance of each cell to the keypoint it belongs to so far.
    distance: Array3<f32>,
}

impl Fields {
    fn new(n: usize, (h, w): (usize, usize)) -> Self {
        Self {
            intensity: Array3::zeros((n, h, w)),
            regression: Array4::from_elem((n, 2, h, w), f32::NAN),
            bmin: Array3::from_elem((n, h, w), f32::NAN),
            scale: Array3::from_elem((n, h, w), f32::NAN),
            distance: Array3::from_elem((n, h, w), f32::INFINITY),
        }
    }

    /// The patch of keypoint type `f` at `(x, y)` (field cells).
    fn fill(&mut self, f: usize, x: f32, y: f32, bmin: f32, scale: f32) {
        let offset = (SIDE as f32 - 1.0) / 2.0;
        // the patch's first cell, in padded cells (numpy rounds half to even)
        let corner = |v: f32| (v - offset).round_ties_even() as i64 + PADDING as i64;
        let (min_x, min_y) = (corner(x), corner(y));
        let (_, h, w) = self.intensity.dim();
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
                let (j, i) = (min_y + r, min_x + c);
                if d >= f64::from(self.distance[[f, j, i]]) {
                    continue;
                }
                self.distance[[f, j, i]] = d as f32;
                self.intensity[[f, j, i]] = 1.0;
                self.regression[[f, 0, j, i]] = dx as f32;
                self.regression[[f, 1, j, i]] = dy as f32;
                self.bmin[[f, j, i]] = bmin;
                self.scale[[f, j, i]] = scale;
            }
        }
    }

    /// The unpadded targets, masked outside `valid_area` (field cells).
    fn into_targets(self, (h, w): (usize, usize), valid_area: Option<[f64; 4]>) -> Array4<f32> {
        let n = self.intensity.dim().0;
        let crop = s![.., PADDING..PADDING + h, PADDING..PADDING + w];
        let mut out = Array4::zeros((n, 5, h, w));
        out.slice_mut(s![.., 0, .., ..]).assign(&self.intensity.slice(crop));
        for d in 0..2 {
            out.slice_mut(s![.., 1 + d, .., ..]).assign(&self.regression.slice(s![
                ..,
                d,
                PADDING..PADDING + h,
                PADDING..PADDING + w
            ]));
        }
        out.slice_mut(s![.., 3, .., ..]).assign(&self.bmin.slice(crop));
        out.slice_mut(s![.., 4, .., ..]).assign(&self.scale.slice(crop));
        if let Some(area) = valid_area {
            for k in 0..5 {
                mask_valid_area(out.slice_mut(s![.., k, .., ..]), area, if k == 0 { 0.0 } else { f32::NAN });
            }
        }
        out
    }
}

/// openpifpaf `mask_valid_area`: `fill` left of and above the area, and from one cell beyond
/// its far edges.
pub(crate) fn mask_valid_area(mut plane: ArrayViewMut3<'_, f32>, [x, y, w, h]: [f64; 4], fill: f32) {
    let (_, rows, cols) = plane.dim();
    if y >= 1.0 {
        plane.slice_mut(s![.., ..(y as usize).min(rows), ..]).fill(fill);
    }
    if x >= 1.0 {
        plane.slice_mut(s![.., .., ..(x as usize).min(cols)]).fill(fill);
    }
    let max_i = (y + h).ceil() as i64 + 1;
    let max_j = (x + w).ceil() as i64 + 1;
    if 0 < max_i && (max_i as usize) < rows {
        plane.slice_mut(s![.., max_i as usize.., ..]).fill(fill);
    }
    if 0 < max_j && (max_j as usize) < cols {
        plane.slice_mut(s![.., .., max_j as usize..]).fill(fill);
    }
}
