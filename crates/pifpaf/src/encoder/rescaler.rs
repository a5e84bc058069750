//! Ground-truth annotations in field coordinates, as the encoders read them (openpifpaf
//! `encoder.AnnRescaler`): keypoints scaled by the stride after self-hidden suppression (paper
//! Sec. IV-A, Fig. 6), the background mask of crowds and of people without keypoints, the
//! instance scale and the valid area.

use ndarray::Array2;

/// One ground-truth annotation in image pixels (after the data transforms).
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    /// `[x, y, v]` per keypoint; `v` is COCO's visibility (0 absent, 1 hidden, 2 visible).
    pub keypoints: Vec<[f32; 3]>,
    /// `[x, y, width, height]`.
    pub bbox: [f32; 4],
    /// A crowd region rather than one person.
    pub iscrowd: bool,
}

impl GroundTruth {
    /// The annotation after a preprocessing's rescale and padding (openpifpaf `_scale` and
    /// `CenterPadTight` on annotations).
    pub fn transformed(&self, geometry: &crate::preprocess::Geometry) -> Self {
        let keypoints = self
            .keypoints
            .iter()
            .map(|&[x, y, v]| {
                let [x, y] = geometry.point([x, y]);
                [x, y, v]
            })
            .collect();
        let [x, y] = geometry.point([self.bbox[0], self.bbox[1]]);
        let [w, h] = [0, 1].map(|d| (f64::from(self.bbox[2 + d]) * geometry.scale[d]) as f32);
        Self { keypoints, bbox: [x, y, w, h], iscrowd: self.iscrowd }
    }
}

/// Which keypoints the encoders leave out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Suppression {
    /// A hidden keypoint within 32 px of a visible keypoint of the same type of another person
    /// (paper Fig. 6; openpifpaf's default).
    pub self_hidden: bool,
    /// Every hidden keypoint (instead of only the self-hidden ones).
    pub invisible: bool,
    /// Keypoints of the same type of two people closer than the collision distance.
    pub collision: bool,
}

impl Default for Suppression {
    fn default() -> Self {
        Self { self_hidden: true, invisible: false, collision: false }
    }
}

/// Self-hidden keypoints are those within this distance (pixels, per axis) of a visible one.
const SELF_HIDDEN_DISTANCE: f32 = 32.0;

/// Annotations in the coordinates of a field of `stride`.
#[derive(Debug, Clone)]
pub struct AnnRescaler {
    stride: usize,
    /// The upright pose (`[x, y]`), and turned by 45 degrees, with their bounding box areas.
    pose: Vec<[f64; 2]>,
    pose_area: f64,
    pose_45: Vec<[f64; 2]>,
    pose_45_area: f64,
    suppression: Suppression,
}

/// Area of the bounding box of `points`.
fn box_area(points: impl Iterator<Item = [f64; 2]>) -> f64 {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in points {
        for d in 0..2 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    (hi[0] - lo[0]) * (hi[1] - lo[1])
}

impl AnnRescaler {
    /// For fields of `stride` of the dataset whose upright pose is `pose`.
    pub fn new(stride: usize, pose: &[[f32; 3]], suppression: Suppression) -> Self {
        let pose: Vec<[f64; 2]> = pose.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]).collect();
        let (c, s) = (45f64.to_radians().cos(), 45f64.to_radians().sin());
        let pose_45: Vec<[f64; 2]> = pose.iter().map(|&[x, y]| [c * x - s * y, s * x + c * y]).collect();
        Self {
            stride,
            pose_area: box_area(pose.iter().copied()),
            pose_45_area: box_area(pose_45.iter().copied()),
            pose,
            pose_45,
            suppression,
        }
    }

    /// The field stride.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// `valid_area` (`[x, y, w, h]` in image pixels) in field cells.
    pub fn valid_area(&self, valid_area: [f64; 4]) -> [f64; 4] {
        valid_area.map(|v| v / self.stride as f64)
    }

    /// The keypoints of every annotation that is not a crowd, suppressed as configured and
    /// divided by the stride.
    pub fn keypoint_sets(&self, annotations: &[GroundTruth]) -> Vec<Vec<[f32; 3]>> {
        let people: Vec<&GroundTruth> = annotations.iter().filter(|a| !a.iscrowd).collect();
        let mut sets: Vec<Vec<[f32; 3]>> = people.iter().map(|a| a.keypoints.clone()).collect();
        if self.suppression.collision {
            suppress_collisions(&mut sets, &people.iter().map(|a| a.bbox).collect::<Vec<_>>());
        }
        if self.suppression.invisible {
            for kp in sets.iter_mut().flatten() {
                if kp[2] < 2.0 {
                    kp[2] = 0.0;
                }
            }
        } else if self.suppression.self_hidden {
            suppress_self_hidden(&mut sets);
        }
        let stride = self.stride as f32;
        for kp in sets.iter_mut().flatten() {
            kp[0] /= stride;
            kp[1] /= stride;
        }
        sets
    }

    /// The background mask of an image of `(width, height)` pixels in field cells: `false`
    /// (ignored in the loss) over the boxes, widened by `crowd_margin` cells, of crowds and of
    /// people without a visible keypoint.
    pub fn bg_mask(
        &self,
        annotations: &[GroundTruth],
        (width, height): (usize, usize),
        crowd_margin: f32,
    ) -> Array2<bool> {
        let shape = (height.saturating_sub(1) / self.stride + 1, width.saturating_sub(1) / self.stride + 1);
        let mut mask = Array2::from_elem(shape, true);
        let stride = self.stride as f32;
        for a in annotations {
            if !a.iscrowd && a.keypoints.iter().any(|k| k[2] > 0.0) {
                continue;
            }
            let [x, y, w, h] = a.bbox.map(|v| v / stride);
            let (x2, y2) = (x + w, y + h);
            let clamp = |v: f32, lo: i64, hi: i64| (v as i64).clamp(lo, hi.max(lo)) as usize;
            let left = clamp(x - crowd_margin, 0, shape.1 as i64 - 1);
            let top = clamp(y - crowd_margin, 0, shape.0 as i64 - 1);
            let right = clamp((x2 + crowd_margin).ceil() + 1.0, left as i64 + 1, shape.1 as i64);
            let bottom = clamp((y2 + crowd_margin).ceil() + 1.0, top as i64 + 1, shape.0 as i64);
            mask.slice_mut(ndarray::s![top..bottom, left..right]).fill(false);
        }
        mask
    }

    /// The instance scale of `keypoints` (field cells): the square root of their bounding box
    /// area, corrected for the keypoints that are missing by the upright pose's areas (also
    /// turned by 45 degrees), the correction at most 5x; NaN for fewer than three visible
    /// keypoints or a scale below 0.1.
    pub fn scale(&self, keypoints: &[[f32; 3]]) -> f64 {
        let visible: Vec<usize> = (0..keypoints.len()).filter(|&i| keypoints[i][2] > 0.0).collect();
        if visible.len() < 3 {
            return f64::NAN;
        }
        // openpifpaf computes the area in single precision
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for &i in &visible {
            for d in 0..2 {
                lo[d] = lo[d].min(keypoints[i][d]);
                hi[d] = hi[d].max(keypoints[i][d]);
            }
        }
        let area = (hi[0] - lo[0]) * (hi[1] - lo[1]);
        let mut factor = 1.0f64;
        if !self.pose.is_empty() {
            let area_ref = box_area(visible.iter().map(|&i| self.pose[i]));
            let area_ref_45 = box_area(visible.iter().map(|&i| self.pose_45[i]));
            let ratio = |total: f64, part: f64| if part > 0.1 { total / part } else { f64::INFINITY };
            factor = ratio(self.pose_area, area_ref).min(ratio(self.pose_45_area, area_ref_45)).sqrt();
            if factor.is_infinite() {
                return f64::NAN;
            }
        }
        // the square root in single precision too
        let scale = f64::from(area.sqrt()) * factor.min(5.0);
        if scale < 0.1 { f64::NAN } else { scale }
    }
}

/// openpifpaf `suppress_selfhidden_`: per keypoint type, people ordered by visibility (stable);
/// a hidden keypoint is suppressed when a visible one of an earlier person is within 32 px on
/// both axes.
fn suppress_self_hidden(sets: &mut [Vec<[f32; 3]>]) {
    let n_keypoints = sets.first().map_or(0, Vec::len);
    for k in 0..n_keypoints {
        let mut order: Vec<usize> = (0..sets.len()).collect();
        order.sort_by(|&a, &b| sets[b][k][2].total_cmp(&sets[a][k][2]));
        for i in 1..order.len() {
            let v = sets[order[i]][k][2];
            if v > 1.0 {
                continue;
            }
            if v < 1.0 {
                break;
            }
            let [x, y, _] = sets[order[i]][k];
            for &earlier in &order[..i] {
                let [px, py, pv] = sets[earlier][k];
                if pv <= 1.0 {
                    break;
                }
                if (px - x).abs() > SELF_HIDDEN_DISTANCE || (py - y).abs() > SELF_HIDDEN_DISTANCE {
                    continue;
                }
                sets[order[i]][k][2] = 0.0;
                break;
            }
        }
    }
}

/// openpifpaf `suppress_collision_`: keypoints of the same type of two people closer than a
/// fifth of the larger box side (at least 16 px) on both axes are both suppressed.
fn suppress_collisions(sets: &mut [Vec<[f32; 3]>], boxes: &[[f32; 4]]) {
    for p in 0..sets.len() {
        for q in p + 1..sets.len() {
            let threshold = (0.2 * boxes[p][2].max(boxes[p][3]).max(boxes[q][2]).max(boxes[q][3])).max(16.0);
            for k in 0..sets[p].len().min(sets[q].len()) {
                let (a, b) = (sets[p][k], sets[q][k]);
                let collide =
                    a[2] > 0.0 && b[2] > 0.0 && (a[0] - b[0]).abs() < threshold && (a[1] - b[1]).abs() < threshold;
                if collide {
                    sets[p][k][2] = 0.0;
                    sets[q][k][2] = 0.0;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn person(keypoints: &[[f32; 3]]) -> GroundTruth {
        GroundTruth { keypoints: keypoints.to_vec(), bbox: [0.0, 0.0, 10.0, 10.0], iscrowd: false }
    }

    #[test]
    fn a_hidden_keypoint_near_a_visible_one_of_another_person_is_suppressed() {
        let rescaler = AnnRescaler::new(8, &[], Suppression::default());
        let anns = [person(&[[100.0, 100.0, 2.0]]), person(&[[120.0, 90.0, 1.0]]), person(&[[300.0, 90.0, 1.0]])];
        let sets = rescaler.keypoint_sets(&anns);
        assert_eq!(sets[0][0], [12.5, 12.5, 2.0]);
        assert_eq!(sets[1][0][2], 0.0, "within 32 px of the visible one");
        assert_eq!(sets[2][0][2], 1.0, "far from it");
    }

    #[test]
    fn crowds_and_people_without_keypoints_mask_the_background() {
        let rescaler = AnnRescaler::new(8, &[], Suppression::default());
        let crowd = GroundTruth { keypoints: vec![], bbox: [16.0, 16.0, 16.0, 8.0], iscrowd: true };
        let mask = rescaler.bg_mask(&[crowd, person(&[[5.0, 5.0, 2.0]])], (81, 49), 1.5);
        assert_eq!(mask.dim(), (7, 11));
        // x from int(2 - 1.5) = 0 to ceil(4 + 1.5) + 1 = 7, y from 0 to ceil(3 + 1.5) + 1 = 6
        assert!(!mask[[0, 0]] && !mask[[5, 6]] && mask[[6, 6]] && mask[[5, 7]]);
    }
}
