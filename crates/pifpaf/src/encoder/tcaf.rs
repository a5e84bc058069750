//! The TCAF training targets (paper Sec. IV-B; openpifpaf `encoder.Tcaf`): for a pair of frames,
//! per keypoint type `k` the association from a person's keypoint `k` in the current frame A
//! (joint 1) to the same person's keypoint `k` in the previous frame B (joint 2), in the CAF
//! target layout.
//!
//! openpifpaf runs its CAF encoder (`CafGenerator`) on "spatio-temporal" annotations — frame
//! A's keypoints followed by frame B's, `2 K` joints, skeleton `(k, K + k)` — read by its
//! `TrackingAnnRescaler`. So does [`TcafEncoder`], through [`CafEncoder`]'s painting. What
//! differs from a single-frame CAF, as openpifpaf 0.13.11 does it:
//!
//! - people pair by `track_id`: one spatio-temporal annotation per person of frame B that is no
//!   crowd and whose track is in frame A, in frame B's order; a person in only one of the frames
//!   is not encoded at all (its cells keep intensity 0, not ignored);
//! - no self-hidden suppression (the tracking rescaler's `keypoint_sets` skips it);
//! - the background mask is one rectangle, the bounding box of the (widened) boxes of the crowds
//!   and keypoint-less people of both frames, rather than each box;
//! - the instance scale is that of the joints of both frames together (with the upright pose
//!   doubled), and both joints of a field get the same sigma;
//! - only the 3x3 cells around the segment's midpoint are painted (`fixed_size`);
//! - only associations with both joints inside the field are encoded (`only_in_field_of_view`,
//!   as openpifpaf's `Posetrack2018` sets it on the meta);
//! - no valid-area masking: openpifpaf hands the encoder the list of both frames' metas, and
//!   `AnnRescaler.valid_area` finds no `valid_area` key in a list.

use std::collections::HashMap;

use ndarray::{Array2, Array4, s};

use super::caf::CafEncoder;
use super::rescaler::{AnnRescaler, GroundTruth, Suppression};
use crate::headmeta::{CafMeta, TcafMeta};

/// A ground-truth annotation of one frame with the track it belongs to.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedGroundTruth {
    /// The person's track (PoseTrack's `track_id`; its crowd regions have -1).
    pub track_id: i64,
    /// The annotation in image pixels (after the data transforms).
    pub truth: GroundTruth,
}

/// TCAF encoder settings: a CAF encoder over spatio-temporal poses.
#[derive(Debug, Clone)]
pub struct TcafEncoder {
    caf: CafEncoder,
    n_keypoints: usize,
}

impl TcafEncoder {
    /// The encoder of the head `meta` of a dataset whose single-frame upright pose is `pose`,
    /// with openpifpaf's defaults (`bmin` 0.1 px, visibility threshold 0, `min_size` 3,
    /// `fixed_size`, `aspect_ratio` 0) and `only_in_field_of_view` as `Posetrack2018` sets it.
    pub fn new(meta: &TcafMeta, pose: &[[f32; 3]]) -> Self {
        let spatio_temporal = CafMeta {
            name: meta.name.clone(),
            dataset: meta.dataset.clone(),
            keypoints: doubled(&meta.keypoints),
            sigmas: doubled(&meta.sigmas),
            skeleton: meta.skeleton(),
            strides: meta.strides,
        };
        // openpifpaf's TrackingAnnRescaler: the doubled pose for the instance scale, and of
        // the suppressions only the class-wide `suppress_invisible` / `suppress_collision`
        // (both off by default)
        let suppression = Suppression { self_hidden: false, invisible: false, collision: false };
        let rescaler = AnnRescaler::new(meta.strides.stride(), &doubled(pose), suppression);
        let mut caf = CafEncoder::with_rescaler(spatio_temporal, rescaler);
        caf.fixed_size = true;
        caf.only_in_field_of_view = true;
        Self { caf, n_keypoints: meta.keypoints.len() }
    }

    /// The targets between the annotations of the `current` frame A and of the `previous`
    /// frame B, on frame A's image of `(width, height)` pixels.
    ///
    /// # Shapes
    /// - output: `(n_keypoints, 9, (height - 1) / stride + 1, (width - 1) / stride + 1)` with
    ///   components `[intensity, dx1, dy1, dx2, dy2, b_min1, b_min2, scale1, scale2]`; vector 1
    ///   points to the keypoint in frame A, vector 2 to the one in frame B
    pub fn encode(
        &self,
        current: &[TrackedGroundTruth],
        previous: &[TrackedGroundTruth],
        size: (usize, usize),
    ) -> Array4<f32> {
        let rescaler = self.caf.rescaler();
        let pairs = self.spatio_temporal(current, previous);
        let frames: Vec<GroundTruth> = current.iter().chain(previous).map(|a| a.truth.clone()).collect();
        let bg_mask = union_mask(&rescaler.bg_mask(&frames, size, self.caf.crowd_margin()));
        self.caf.paint(&rescaler.keypoint_sets(&pairs), &bg_mask, None)
    }

    /// openpifpaf `TrackingAnnRescaler.keypoint_sets` before the rescale: per person of frame
    /// B that is no crowd and whose track is in frame A (the last annotation of frame A with
    /// that track), frame A's keypoints then frame B's, with frame B's box. A pair without
    /// `K` keypoints on either side (not a person) is left out.
    fn spatio_temporal(&self, current: &[TrackedGroundTruth], previous: &[TrackedGroundTruth]) -> Vec<GroundTruth> {
        let by_track: HashMap<i64, &GroundTruth> = current.iter().map(|a| (a.track_id, &a.truth)).collect();
        previous
            .iter()
            .filter(|b| !b.truth.iscrowd)
            .filter_map(|b| by_track.get(&b.track_id).map(|a| (*a, &b.truth)))
            .filter(|(a, b)| a.keypoints.len() == self.n_keypoints && b.keypoints.len() == self.n_keypoints)
            .map(|(a, b)| GroundTruth {
                keypoints: [&a.keypoints[..], &b.keypoints].concat(),
                bbox: b.bbox,
                iscrowd: false,
            })
            .collect()
    }
}

/// `v` twice: per joint of a spatio-temporal pose (openpifpaf's `Tcaf` meta doubles the
/// keypoints, sigmas and pose of one frame).
fn doubled<T: Clone>(v: &[T]) -> Vec<T> {
    [v, v].concat()
}

/// openpifpaf `TrackingAnnRescaler.bg_mask`: the one rectangle that bounds every masked cell of
/// `mask` masked, the rest not (each box of the single-frame mask is a non-empty rectangle, so
/// this is the bounding box of those rectangles).
fn union_mask(mask: &Array2<bool>) -> Array2<bool> {
    let mut bounds: Option<[usize; 4]> = None;
    for ((j, i), _) in mask.indexed_iter().filter(|(_, foreground)| !**foreground) {
        let b = bounds.get_or_insert([j, i, j, i]);
        *b = [b[0].min(j), b[1].min(i), b[2].max(j), b[3].max(i)];
    }
    let mut union = Array2::from_elem(mask.dim(), true);
    if let Some([top, left, bottom, right]) = bounds {
        union.slice_mut(s![top..=bottom, left..=right]).fill(false);
    }
    union
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::headmeta::{Strides, TrackingHeads};
    use crate::metadata::Dataset;

    fn encoder() -> (TcafEncoder, usize) {
        let heads = TrackingHeads::new(Dataset::POSETRACK, Strides::new(16, 2).unwrap());
        (TcafEncoder::new(&heads.tcaf, &heads.cif.pose), heads.tcaf.keypoints.len())
    }

    /// A person of every keypoint visible around `(x, y)` pixels.
    fn person(track_id: i64, x: f32, y: f32) -> TrackedGroundTruth {
        let keypoints = (0..17).map(|k| [x + 4.0 * (k % 4) as f32, y + 6.0 * (k / 4) as f32, 2.0]).collect();
        TrackedGroundTruth { track_id, truth: GroundTruth { keypoints, bbox: [x, y, 16.0, 30.0], iscrowd: false } }
    }

    fn crowd(x: f32, y: f32) -> TrackedGroundTruth {
        let truth = GroundTruth { keypoints: vec![[0.0, 0.0, 0.0]; 17], bbox: [x, y, 16.0, 16.0], iscrowd: true };
        TrackedGroundTruth { track_id: -1, truth }
    }

    fn encoded_cells(targets: &Array4<f32>) -> usize {
        targets.slice(s![.., 0, .., ..]).iter().filter(|&&v| v == 1.0).count()
    }

    #[test]
    fn a_tracked_person_gets_the_cells_around_each_midpoint() {
        let (encoder, k) = encoder();
        let targets = encoder.encode(&[person(7, 100.0, 80.0)], &[person(7, 110.0, 84.0)], (241, 201));
        assert_eq!(targets.dim(), (k, 9, 26, 31));
        // 3x3 cells per keypoint type, all inside the field, but for the four keypoints of the
        // fourth row, whose midpoints are at y = 12.5 cells: 11.5 and 12.5 both round to 12
        // (half to even, as numpy), so they get 2x3
        assert_eq!(encoded_cells(&targets), 9 * k - 4 * 3);
        // the nose moved from (110, 84) to (100, 80): its midpoint (105, 82) px, cell (13, 10)
        let cell = targets.slice(s![0, .., 10, 13]).to_vec();
        assert_eq!(cell[..5], [1.0, 100.0 / 8.0 - 13.0, 80.0 / 8.0 - 10.0, 110.0 / 8.0 - 13.0, 84.0 / 8.0 - 10.0]);
    }

    #[test]
    fn a_person_in_only_one_frame_is_not_encoded_nor_ignored() {
        let (encoder, _) = encoder();
        let targets = encoder.encode(&[person(7, 100.0, 80.0)], &[person(8, 110.0, 84.0)], (241, 201));
        assert_eq!(encoded_cells(&targets), 0);
        assert!(targets.slice(s![.., 0, .., ..]).iter().all(|&v| v == 0.0));
    }

    #[test]
    fn crowds_of_both_frames_mask_their_bounding_rectangle() {
        let (encoder, _) = encoder();
        let targets = encoder.encode(&[crowd(16.0, 16.0)], &[crowd(160.0, 120.0)], (241, 201));
        let ignored = |j: usize, i: usize| targets[[0, 0, j, i]].is_nan();
        // x from int(2 - 1) = 1 to ceil(22 + 1) + 1 = 24 (exclusive), y from 1 to
        // ceil(17 + 1) + 1 = 19, between the crowds too
        assert!(ignored(1, 1) && ignored(18, 23) && ignored(2, 20) && ignored(15, 3));
        assert!(!ignored(0, 0) && !ignored(19, 23) && !ignored(18, 24));
    }
}
