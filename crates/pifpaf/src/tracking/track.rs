//! A track: one person's poses over frames, and the scores that decide whether it is shown and
//! kept (paper Sec. IV-B "From Spatio-Temporal Poses to Tracks"; openpifpaf `TrackAnnotation`).

use crate::annotation::Annotation;

/// Frames a track's score looks back over ([`Track::score`]).
const SCORE_FRAMES: u64 = 12;

/// Weights of a frame pose's sorted keypoint confidences in [`pose_score`], before
/// normalization: the 2nd and 3rd highest count 3 and 5 times, the 6th and lower a tenth, the
/// two lowest not at all (openpifpaf `TrackAnnotation.pose_score`, written for PoseTrack's 17
/// keypoints, of which the ears are never annotated).
fn pose_score_weights(n: usize) -> Vec<f64> {
    let mut weights = vec![1.0; n];
    if let Some(w) = weights.get_mut(1) {
        *w = 3.0;
    }
    if let Some(w) = weights.get_mut(2) {
        *w = 5.0;
    }
    for w in weights.iter_mut().skip(5) {
        *w = 0.1;
    }
    for w in weights.iter_mut().rev().take(2) {
        *w = 0.0;
    }
    let sum = crate::numpy::sum(&weights);
    weights.iter().map(|w| w / sum).collect()
}

/// The score of one frame pose for tracking: 0 unless its second-best keypoint reaches 0.05,
/// else its confidences sorted from highest to lowest and weighted by
/// `pose_score_weights`. This is also the score a tracked pose is reported with.
pub fn pose_score(pose: &Annotation) -> f64 {
    let mut confidences: Vec<f32> = pose.keypoints.iter().map(|k| k.confidence).collect();
    confidences.sort_by(|a, b| b.total_cmp(a));
    if confidences.get(1).is_none_or(|&c| c < 0.05) {
        return 0.0;
    }
    let weighted: Vec<f64> =
        confidences.iter().zip(pose_score_weights(confidences.len())).map(|(&c, w)| f64::from(c) * w).collect();
    crate::numpy::sum(&weighted)
}

/// One person's poses, in increasing frame order, under a track id.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// The decoder's id of the track (before openpifpaf's id simplification).
    pub id: u64,
    /// `(frame number, pose)`, frames increasing.
    frame_poses: Vec<(u64, Annotation)>,
}

impl Track {
    /// A track that starts with `pose` in `frame`.
    pub fn new(id: u64, frame: u64, pose: Annotation) -> Self {
        Self { id, frame_poses: vec![(frame, pose)] }
    }

    /// Appends `pose` in `frame`, which follows every frame the track has.
    pub fn push(&mut self, frame: u64, pose: Annotation) {
        debug_assert!(self.last_frame() < frame);
        self.frame_poses.push((frame, pose));
    }

    /// The number of frames with a pose.
    pub fn len(&self) -> usize {
        self.frame_poses.len()
    }

    /// Whether the track has no pose (never: a track starts with one).
    pub fn is_empty(&self) -> bool {
        self.frame_poses.is_empty()
    }

    /// The frame of the latest pose.
    pub fn last_frame(&self) -> u64 {
        self.frame_poses.last().map_or(0, |(frame, _)| *frame)
    }

    /// The latest pose.
    pub fn last_pose(&self) -> Option<&Annotation> {
        self.frame_poses.last().map(|(_, pose)| pose)
    }

    /// The `n`-th pose from the end, `1` the latest.
    pub fn nth_last_pose(&self, n: usize) -> Option<&Annotation> {
        let i = self.frame_poses.len().checked_sub(n)?;
        self.frame_poses.get(i).filter(|_| n > 0).map(|(_, pose)| pose)
    }

    /// The pose in `frame`, if the track has one there.
    pub fn pose(&self, frame: u64) -> Option<&Annotation> {
        self.index(frame).map(|i| &self.frame_poses[i].1)
    }

    /// The pose in `frame`, mutable.
    pub fn pose_mut(&mut self, frame: u64) -> Option<&mut Annotation> {
        self.index(frame).map(|i| &mut self.frame_poses[i].1)
    }

    fn index(&self, frame: u64) -> Option<usize> {
        self.frame_poses.binary_search_by_key(&frame, |(f, _)| *f).ok()
    }

    /// [`pose_score`] of the pose `back` frames before `frame`; 0 without one.
    pub fn pose_score(&self, frame: u64, back: u64) -> f64 {
        frame.checked_sub(back).and_then(|f| self.pose(f)).map_or(0.0, pose_score)
    }

    /// The weighted mean pose score over the last `SCORE_FRAMES` frames up to `frame`, the
    /// current frame weighing `current_importance` and each earlier one 1 (openpifpaf
    /// `TrackAnnotation.score`; soft NMS ranks tracks with the current frame at 0.01).
    pub fn score(&self, frame: u64, current_importance: f64) -> f64 {
        let weight = |back: u64| if back == 0 { current_importance } else { 1.0 };
        let sum = (0..SCORE_FRAMES).fold(0.0, |acc, back| acc + weight(back) * self.pose_score(frame, back));
        sum / (0..SCORE_FRAMES).fold(0.0, |acc, back| acc + weight(back))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::annotation::Keypoint;

    fn pose(confidences: &[f32]) -> Annotation {
        let keypoints = confidences.iter().map(|&c| Keypoint { confidence: c, ..Keypoint::default() }).collect();
        Annotation { keypoints, score: 0.0, category_id: 1 }
    }

    #[test]
    fn weights_follow_the_reference_for_posetrack() {
        let w = pose_score_weights(17);
        let total = 1.0 + 3.0 + 5.0 + 1.0 + 1.0 + 10.0 * 0.1;
        assert!((w[1] - 3.0 / total).abs() < 1e-15);
        assert!((w[2] - 5.0 / total).abs() < 1e-15);
        assert!((w[14] - 0.1 / total).abs() < 1e-15);
        assert_eq!((w[15], w[16]), (0.0, 0.0));
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn pose_score_needs_two_keypoints() {
        let mut c = [0.0; 17];
        c[4] = 0.9;
        assert_eq!(pose_score(&pose(&c)), 0.0);
        c[7] = 0.05;
        assert!(pose_score(&pose(&c)) > 0.0);
        let full = pose_score(&pose(&[1.0; 17]));
        assert!((full - 1.0).abs() < 1e-12);
    }

    #[test]
    fn track_looks_up_frames() {
        let mut track = Track::new(7, 3, pose(&[1.0; 17]));
        track.push(5, pose(&[0.5; 17]));
        assert!(track.pose(4).is_none());
        assert_eq!(track.nth_last_pose(1), track.pose(5));
        assert_eq!(track.nth_last_pose(2), track.pose(3));
        assert!(track.nth_last_pose(0).is_none() && track.nth_last_pose(3).is_none());
        assert_eq!(track.last_frame(), 5);
        assert!((track.pose_score(5, 2) - 1.0).abs() < 1e-12);
        assert_eq!(track.pose_score(1, 2), 0.0);
        // current frame 0.01, the frame two back 1 of 11.01
        let score = track.score(5, 0.01);
        assert!((score - (0.01 * 0.5 + 1.0) / 11.01).abs() < 1e-12);
    }
}
