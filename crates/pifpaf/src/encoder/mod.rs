//! Training targets from ground-truth annotations, as openpifpaf 0.13.11's encoders make them:
//! the annotations in field coordinates ([`rescaler`]), the CIF targets ([`cif`]), the CAF
//! targets ([`caf`]) and the TCAF targets between two frames ([`tcaf`]).

pub mod caf;
pub mod cif;
pub mod rescaler;
pub mod tcaf;

pub use caf::{CafEncoder, SparseSkeleton};
pub use cif::CifEncoder;
pub use rescaler::{AnnRescaler, GroundTruth, Suppression};
pub use tcaf::{TcafEncoder, TrackedGroundTruth};

use ndarray::{Array2, Array3, Array4, ArrayViewMut3, s};

/// Cells of padding around a field while it is filled, so that patches may cross its border.
const PADDING: usize = 10;

/// Targets being filled, padded: `(field, component, y, x)` with the intensity as component 0,
/// and per cell the distance to the keypoint or connection it belongs to so far.
struct PaddedTargets {
    planes: Array4<f32>,
    distance: Array3<f32>,
}

impl PaddedTargets {
    /// Intensity 0 and the other components NaN; over the background mask's `false` cells the
    /// intensity is NaN and only what comes closer than one cell claims them.
    fn new(n_fields: usize, n_components: usize, bg_mask: &Array2<bool>) -> Self {
        let (h, w) = bg_mask.dim();
        let (ph, pw) = (h + 2 * PADDING, w + 2 * PADDING);
        let mut planes = Array4::from_elem((n_fields, n_components, ph, pw), f32::NAN);
        planes.slice_mut(s![.., 0, .., ..]).fill(0.0);
        let mut distance = Array3::from_elem((n_fields, ph, pw), f32::INFINITY);
        for ((j, i), &foreground) in bg_mask.indexed_iter() {
            if !foreground {
                planes.slice_mut(s![.., 0, j + PADDING, i + PADDING]).fill(f32::NAN);
                distance.slice_mut(s![.., j + PADDING, i + PADDING]).fill(1.0);
            }
        }
        Self { planes, distance }
    }

    /// `(height, width)` with padding.
    fn padded_dim(&self) -> (usize, usize) {
        let (_, _, h, w) = self.planes.dim();
        (h, w)
    }

    /// Gives padded cell `(j, i)` of `field` the `values` if `d` is below its distance (or
    /// equal to it, with `ties`).
    fn claim(&mut self, field: usize, (j, i): (usize, usize), d: f64, ties: bool, values: &[f32]) {
        let current = f64::from(self.distance[[field, j, i]]);
        if d < current || (ties && d == current) {
            self.distance[[field, j, i]] = d as f32;
            for (k, &v) in values.iter().enumerate() {
                self.planes[[field, k, j, i]] = v;
            }
        }
    }

    /// The unpadded targets, masked outside `valid_area` (field cells).
    fn into_targets(self, valid_area: Option<[f64; 4]>) -> Array4<f32> {
        let (ph, pw) = self.padded_dim();
        let mut out = self.planes.slice(s![.., .., PADDING..ph - PADDING, PADDING..pw - PADDING]).to_owned();
        if let Some(area) = valid_area {
            for k in 0..out.dim().1 {
                mask_valid_area(out.slice_mut(s![.., k, .., ..]), area, if k == 0 { 0.0 } else { f32::NAN });
            }
        }
        out
    }
}

/// openpifpaf `mask_valid_area`: `fill` left of and above the area, and from one cell beyond
/// its far edges.
fn mask_valid_area(mut plane: ArrayViewMut3<'_, f32>, [x, y, w, h]: [f64; 4], fill: f32) {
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
