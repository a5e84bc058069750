//! Online pose tracking (paper Sec. IV-B; openpifpaf 0.13.11 `decoder.TrackBase` and its two
//! decoders): fields of one frame in, the poses of that frame with their track ids out, no
//! future frames used.
//!
//! - [`TrackingPose`] is the paper's method: every active track's pose of the previous frame
//!   starts a *spatio-temporal pose* that the frontier decoder completes into this frame
//!   through the Temporal Composite Association Field.
//! - [`PoseSimilarity`] is the baseline of paper Table V: single-image poses assigned to tracks
//!   frame by frame, Hungarian-optimally, by a Euclidean or an OKS pose distance.
//!
//! Both keep their tracks in [`Tracks`], which decides what is reported: a track is dropped
//! after 33 frames without a pose above the multi-pose threshold, and reported in a frame when
//! it is *good* there; reported ids count from 1 in order of first report.

pub mod similarity;
pub mod tcaf;
pub mod track;

use std::collections::HashMap;

use crate::annotation::Annotation;
use crate::{Error, Result};
pub use similarity::{PoseDistance, PoseSimilarity, PoseSimilarityConfig};
pub use tcaf::{TrackingConfig, TrackingPose};
pub use track::Track;
use track::pose_score;

/// Frames a track lives without a pose above [`TrackConfig::multi_pose_threshold`].
const MAX_GAP: u64 = 33;

/// When a track is reported and kept, with openpifpaf's defaults and names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackConfig {
    /// A track is good when one of its last 6 poses scores at least this
    /// (`--tr-single-pose-threshold`, 0.3) ...
    pub single_pose_threshold: f64,
    /// ... or at least [`Self::multi_pose_n`] of them score above this
    /// (`--tr-multi-pose-threshold`, 0.2); a track without such a pose in 33 frames ends.
    pub multi_pose_threshold: f64,
    /// (`--tr-multi-pose-n`, 3).
    pub multi_pose_n: usize,
    /// A good track's current pose scores above this (`--tr-minimum-threshold`, 0.1).
    pub minimum_threshold: f64,
}

impl TrackConfig {
    /// Checks that the thresholds are scores (in `[0, 1]`; openpifpaf asserts the minimum is
    /// not negative, so that a missing pose is never good).
    pub fn validated(&self) -> Result<()> {
        let thresholds = [
            ("single-pose threshold", self.single_pose_threshold),
            ("multi-pose threshold", self.multi_pose_threshold),
            ("minimum threshold", self.minimum_threshold),
        ];
        match thresholds.iter().find(|(_, v)| !(0.0..=1.0).contains(v)) {
            Some((what, value)) => Err(Error::invalid(*what, format!("{value} is not in [0, 1]"))),
            None => Ok(()),
        }
    }
}

impl Default for TrackConfig {
    fn default() -> Self {
        Self { single_pose_threshold: 0.3, multi_pose_threshold: 0.2, multi_pose_n: 3, minimum_threshold: 0.1 }
    }
}

/// A pose of the current frame and its track.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedPose {
    /// The track's id: 1 for the first track ever reported, then counting up.
    pub track_id: u64,
    /// The pose in field-input pixels; its score is the tracking [`pose_score`].
    pub annotation: Annotation,
}

/// The tracks of a sequence and the frame count: what openpifpaf's `TrackBase` keeps.
#[derive(Debug, Clone, Default)]
pub struct Tracks {
    config: TrackConfig,
    active: Vec<Track>,
    frame: u64,
    last_track_id: u64,
    /// Reported ids by track id, in order of first report (openpifpaf `simplify_ids`).
    reported_ids: HashMap<u64, u64>,
}

impl Tracks {
    /// No tracks yet.
    pub fn new(config: TrackConfig) -> Self {
        Self { config, ..Self::default() }
    }

    /// Forgets every track: the next frame starts a new sequence.
    pub fn reset(&mut self) {
        *self = Self::new(self.config);
    }

    /// Moves on to the next frame and returns its number.
    fn next_frame(&mut self) -> u64 {
        self.frame += 1;
        self.frame
    }

    /// Starts a track with `pose` in the current frame.
    fn start(&mut self, pose: Annotation) {
        self.last_track_id += 1;
        self.active.push(Track::new(self.last_track_id, self.frame, pose));
    }

    /// Extends the track `id` with `pose` in the current frame.
    fn extend(&mut self, id: u64, pose: Annotation) {
        let frame = self.frame;
        if let Some(track) = self.active.iter_mut().find(|t| t.id == id) {
            track.push(frame, pose);
        }
    }

    /// Drops the tracks that are no longer viable (openpifpaf's pruning after each frame).
    fn retain_viable(&mut self) {
        let (frame, config) = (self.frame, self.config);
        self.active.retain(|t| is_viable(t, frame, &config));
    }

    /// The poses of this frame's good tracks, under their reported ids (openpifpaf
    /// `TrackBase.annotations`).
    fn report(&mut self) -> Vec<TrackedPose> {
        let frame = self.frame;
        let mut out = Vec::new();
        for track in &self.active {
            if track.last_frame() != frame || !is_good(track, frame, &self.config) {
                continue;
            }
            let Some(pose) = track.last_pose() else { continue };
            let next = self.reported_ids.len() as u64 + 1;
            let track_id = *self.reported_ids.entry(track.id).or_insert(next);
            let annotation = Annotation { score: pose_score(pose) as f32, ..pose.clone() };
            out.push(TrackedPose { track_id, annotation });
        }
        out
    }
}

/// Whether `track` stays active: a pose above the multi-pose threshold in the last 33 frames
/// (openpifpaf `track_is_viable`).
fn is_viable(track: &Track, frame: u64, config: &TrackConfig) -> bool {
    frame <= track.last_frame() + MAX_GAP
        && (0..MAX_GAP).any(|back| track.pose_score(frame, back) > config.multi_pose_threshold)
}

/// Whether `track` is reported in `frame` (openpifpaf `track_is_good`, without ignore regions:
/// its decoders leave them untagged): viable, one of the last 6 poses at least the single-pose
/// threshold or enough above the multi-pose threshold, and a current pose above the minimum.
fn is_good(track: &Track, frame: u64, config: &TrackConfig) -> bool {
    if !is_viable(track, frame, config) {
        return false;
    }
    let recent = || (0..6).map(|back| track.pose_score(frame, back));
    let single = recent().any(|s| s >= config.single_pose_threshold);
    let multi = recent().filter(|&s| s > config.multi_pose_threshold).count() >= config.multi_pose_n;
    (single || multi) && track.pose_score(frame, 0) > config.minimum_threshold
}

/// The indices of keypoints a tracker ignores: PoseTrack 2018's ears, which it never annotates
/// (openpifpaf selects them by name for the `posetrack2018` dataset only).
fn invalid_keypoints(dataset: &str, keypoints: &[String]) -> Vec<usize> {
    if dataset != "posetrack2018" {
        return Vec::new();
    }
    (0..keypoints.len()).filter(|&i| matches!(keypoints[i].as_str(), "left_ear" | "right_ear")).collect()
}
