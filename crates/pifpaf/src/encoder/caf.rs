//! The CAF training targets (openpifpaf `encoder.Caf`): along every skeleton connection of a
//! person, the cells within a 3x3 neighbourhood of the points of the segment between its two
//! keypoints get intensity 1, the regressions to both keypoints, `b_min` and both joint scales;
//! a cell near two segments of the same connection belongs to the closer one (perpendicular
//! distance). NaN marks what the loss ignores.

use ndarray::{Array2, Array4};

use super::rescaler::{AnnRescaler, GroundTruth, Suppression};
use super::{PADDING, PaddedTargets};
use crate::headmeta::CafMeta;
use crate::metadata::Connection;

/// The dense-skeleton rule (openpifpaf `sparse_skeleton`, `dense_to_sparse_radius`): a dense
/// connection is left out where both its keypoints have a shorter sparse connection than its
/// length divided by the radius.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseSkeleton {
    /// The sparse connections, 0-based.
    pub connections: Vec<Connection>,
    /// The radius.
    pub radius: f64,
}

/// CAF encoder settings.
#[derive(Debug, Clone)]
pub struct CafEncoder {
    meta: CafMeta,
    rescaler: AnnRescaler,
    /// Keypoints of visibility at most this are not encoded (0).
    pub v_threshold: f32,
    /// `b_min` in pixels (`--cocokp-bmin`, 0.1).
    pub bmin: f64,
    /// Side of the neighbourhood of every segment point (openpifpaf `min_size`, 3).
    pub min_size: usize,
    /// For a dense skeleton.
    pub sparse: Option<SparseSkeleton>,
    /// Skip connections with a keypoint outside the image (`only_in_field_of_view`).
    pub only_in_field_of_view: bool,
    /// Only the neighbourhood of the segment's midpoint rather than of points all along it
    /// (openpifpaf `fixed_size`: false for the CAF, true for the TCAF).
    pub fixed_size: bool,
}

impl CafEncoder {
    /// The encoder of the head `meta` of a dataset whose upright pose is `pose` (the instance
    /// scale is corrected with it, as for the CIF), with openpifpaf's defaults.
    pub fn new(meta: &CafMeta, pose: &[[f32; 3]]) -> Self {
        let rescaler = AnnRescaler::new(meta.strides.stride(), pose, Suppression::default());
        Self::with_rescaler(meta.clone(), rescaler)
    }

    /// The encoder of `meta` reading annotations through `rescaler`, with openpifpaf's defaults.
    pub(super) fn with_rescaler(meta: CafMeta, rescaler: AnnRescaler) -> Self {
        Self {
            meta,
            rescaler,
            v_threshold: 0.0,
            bmin: 0.1,
            min_size: 3,
            sparse: None,
            only_in_field_of_view: false,
            fixed_size: false,
        }
    }

    /// How annotations become field coordinates.
    pub(super) fn rescaler(&self) -> &AnnRescaler {
        &self.rescaler
    }

    /// How far (field cells) crowd boxes are widened in the background mask (openpifpaf
    /// `(min_size - 1) / 2`).
    pub(super) fn crowd_margin(&self) -> f32 {
        (self.min_size as f32 - 1.0) / 2.0
    }

    /// The encoder of the dense-connection head `dense` (openpifpaf's `caf25`) beside the
    /// sparse head `sparse`: as openpifpaf's CocoKp configures it, only connections inside the
    /// image are encoded, and a dense connection is left out where both its keypoints have a
    /// sparse one shorter than half its length (`dense_to_sparse_radius` 2).
    pub fn dense(dense: &CafMeta, sparse: &CafMeta, pose: &[[f32; 3]]) -> Self {
        Self {
            sparse: Some(SparseSkeleton { connections: sparse.skeleton.clone(), radius: 2.0 }),
            only_in_field_of_view: true,
            ..Self::new(dense, pose)
        }
    }

    /// The targets for `annotations` on an image of `(width, height)` pixels whose content
    /// covers `valid_area` (`[x, y, w, h]`, pixels).
    ///
    /// # Shapes
    /// - output: `(n_connections, 9, (height - 1) / stride + 1, (width - 1) / stride + 1)` with
    ///   components `[intensity, dx1, dy1, dx2, dy2, b_min1, b_min2, scale1, scale2]`
    pub fn encode(
        &self,
        annotations: &[GroundTruth],
        size: (usize, usize),
        valid_area: Option<[f64; 4]>,
    ) -> Array4<f32> {
        let bg_mask = self.rescaler.bg_mask(annotations, size, self.crowd_margin());
        self.paint(&self.rescaler.keypoint_sets(annotations), &bg_mask, valid_area)
    }

    /// The targets of `keypoint_sets` (field cells, one set per person; openpifpaf
    /// `AssociationFiller.fill` and `CafGenerator`) over the background mask `bg_mask` (field
    /// cells, `false` where the loss ignores the intensity), masked outside `valid_area`
    /// (pixels).
    pub(super) fn paint(
        &self,
        keypoint_sets: &[Vec<[f32; 3]>],
        bg_mask: &Array2<bool>,
        valid_area: Option<[f64; 4]>,
    ) -> Array4<f32> {
        let n = self.meta.skeleton.len();
        let (h, w) = bg_mask.dim();
        let mut targets = PaddedTargets::new(n, self.meta.layout().target_components(), bg_mask);
        let bmin = (self.bmin / self.rescaler.stride() as f64) as f32;
        let visible = |k: &[f32; 3]| k[2] > self.v_threshold;
        let outside = |k: &[f32; 3]| k[0] < 0.0 || k[1] < 0.0 || k[0] > (w - 1) as f32 || k[1] > (h - 1) as f32;
        let shape = Shape { size: self.min_size, fixed: self.fixed_size };
        for keypoints in keypoint_sets {
            let keypoints = keypoints.as_slice();
            let scale = self.rescaler.scale(keypoints);
            for (field, &(a, b)) in self.meta.skeleton.iter().enumerate() {
                let (ka, kb) = (&keypoints[a], &keypoints[b]);
                if !visible(ka) || !visible(kb) {
                    continue;
                }
                if let Some(sparse) = &self.sparse {
                    let d = f64::from(distance(ka, kb)) / sparse.radius;
                    let shortest = |k: usize| self.shortest_sparse(sparse, k, keypoints);
                    if shortest(a) < d && shortest(b) < d {
                        continue;
                    }
                }
                let (out_a, out_b) = (outside(ka), outside(kb));
                if (out_a && out_b) || (self.only_in_field_of_view && (out_a || out_b)) {
                    continue;
                }
                let scales = [a, b].map(|k| (scale * f64::from(self.meta.sigmas[k])) as f32);
                fill(&mut targets, field, ka, kb, shape, &Values { bmin, scales });
            }
        }
        targets.into_targets(valid_area.map(|va| self.rescaler.valid_area(va)))
    }

    /// The length of the shortest sparse connection of keypoint `k` between visible keypoints.
    fn shortest_sparse(&self, sparse: &SparseSkeleton, k: usize, keypoints: &[[f32; 3]]) -> f64 {
        sparse
            .connections
            .iter()
            .filter(|&&(a, b)| a == k || b == k)
            .filter(|&&(a, b)| keypoints[a][2] > self.v_threshold && keypoints[b][2] > self.v_threshold)
            .map(|&(a, b)| f64::from(distance(&keypoints[a], &keypoints[b])))
            .fold(f64::INFINITY, f64::min)
    }
}

/// The distance of two keypoints in single precision (numpy's norm of a float32 vector).
fn distance(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    (dx * dx + dy * dy).sqrt()
}

/// The cells an association covers: the `size` x `size` neighbourhoods of points of its
/// segment, all along it or (`fixed`) only at its midpoint.
#[derive(Clone, Copy)]
struct Shape {
    size: usize,
    fixed: bool,
}

/// What a filled cell gets besides the regressions.
struct Values {
    bmin: f32,
    scales: [f32; 2],
}

/// numpy's `linspace(start, stop, num)`: `start + k * step`, the last one exactly `stop`.
fn linspace(start: f64, stop: f64, num: usize) -> impl Iterator<Item = f64> {
    let step = (stop - start) / (num - 1) as f64;
    (0..num).map(move |k| if k + 1 == num { stop } else { k as f64 * step + start })
}

/// The association of connection `field` from `a` to `b` (field cells).
fn fill(targets: &mut PaddedTargets, field: usize, a: &[f32; 3], b: &[f32; 3], shape: Shape, values: &Values) {
    let size = shape.size;
    let (h, w) = targets.padded_dim();
    let offset = [b[0] - a[0], b[1] - a[1]];
    let offset_d = distance(a, b);
    // the neighbourhood of a segment point, x fastest (numpy's meshgrid)
    let half = 0.5 * (size as f64 - 1.0);
    let grid: Vec<f64> = linspace(-half, half, size).collect();
    let num = 2.max(offset_d.ceil() as usize);
    let margin = ((size as f64 / 2.0) / (f64::from(offset_d) + f64::EPSILON)).clamp(0.25, 0.4);
    let mut filled: Vec<(usize, usize)> = Vec::with_capacity(num * size * size);
    let fractions: Vec<f64> = if shape.fixed { vec![0.5] } else { linspace(margin, 1.0 - margin, num).collect() };
    for f in fractions {
        // numpy multiplies the float32 offset by the scalar in single precision
        let point = [0, 1].map(|d| a[d] + f as f32 * offset[d]);
        for &gy in &grid {
            for &gx in &grid {
                let cell = |v: f32, g: f64| (f64::from(v) + g).round_ties_even() as i64 + PADDING as i64;
                let (i, j) = (cell(point[0], gx), cell(point[1], gy));
                if i < 0 || j < 0 || i as usize >= w || j as usize >= h {
                    continue;
                }
                let (i, j) = (i as usize, j as usize);
                if filled.contains(&(i, j)) {
                    continue;
                }
                filled.push((i, j));
                // the cell's perpendicular distance to the line through a and b
                let (fx, fy) = (i as f64 - PADDING as f64, j as f64 - PADDING as f64);
                let (ox, oy) = (fx - f64::from(a[0]), fy - f64::from(a[1]));
                let d = (f64::from(offset[1]) * ox - f64::from(offset[0]) * oy).abs() / (f64::from(offset_d) + 0.01);
                let cell_values = [
                    1.0,
                    (f64::from(a[0]) - fx) as f32,
                    (f64::from(a[1]) - fy) as f32,
                    (f64::from(b[0]) - fx) as f32,
                    (f64::from(b[1]) - fy) as f32,
                    values.bmin,
                    values.bmin,
                    values.scales[0],
                    values.scales[1],
                ];
                targets.claim(field, (j, i), d, true, &cell_values);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use ndarray::s;

    use super::*;
    use crate::headmeta::{PoseHeads, Strides};
    use crate::metadata::Dataset;

    #[test]
    fn only_in_field_of_view_leaves_out_connections_leaving_the_image() {
        let heads = PoseHeads::new(Dataset::COCOKP, Strides::new(16, 2).unwrap(), false).unwrap();
        // a person whose first connection (left ankle - left knee) leaves the image at the
        // bottom; every keypoint visible
        let mut keypoints = vec![[40.0f32, 40.0, 2.0]; 17];
        for (k, kp) in keypoints.iter_mut().enumerate() {
            kp[0] += 4.0 * k as f32;
        }
        let (a, b) = heads.caf.skeleton[0];
        keypoints[a] = [60.0, 90.0, 2.0];
        keypoints[b] = [60.0, 70.0, 2.0];
        let person = GroundTruth { keypoints, bbox: [30.0, 30.0, 80.0, 60.0], iscrowd: false };
        let mut encoder = CafEncoder::new(&heads.caf, &heads.cif.pose);
        let encoded = |encoder: &CafEncoder| {
            let targets = encoder.encode(std::slice::from_ref(&person), (81, 81), None);
            targets.slice(s![0, 0, .., ..]).iter().filter(|&&v| v == 1.0).count()
        };
        assert!(encoded(&encoder) > 0);
        encoder.only_in_field_of_view = true;
        assert_eq!(encoded(&encoder), 0);
    }
}
