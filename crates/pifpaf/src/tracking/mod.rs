//! Online pose tracking with the Temporal Composite Association Field (paper Sec. IV-B;
//! openpifpaf 0.13.11 `decoder.TrackingPose` and `TrackBase`).
//!
//! Each frame, every active track's pose of the previous frame becomes the second half of a
//! *spatio-temporal pose* of `2 K` joints; the frontier decoder completes these poses first,
//! reaching this frame through the TCAF's temporal connections and spreading through the CAF,
//! then grows new poses from the remaining seeds ([`CifCaf::spatio_temporal`]). The current-frame
//! halves extend their tracks, or start new ones; a soft NMS removes keypoints that a better
//! track covers; tracks without a good pose for 33 frames are dropped; the tracks that are
//! *good* in this frame are reported, with ids numbered in order of first report.

pub mod track;

use std::collections::HashMap;

use ndarray::ArrayView4;

use crate::Result;
use crate::annotation::{Annotation, Keypoint};
use crate::decoder::occupancy::Occupancy;
use crate::decoder::{CifCaf, CifCafConfig, InitialPose};
use crate::headmeta::{CafMeta, CifMeta, TcafMeta};
pub use track::Track;
use track::pose_score;

/// Frames a track lives without a pose above [`TrackingConfig::multi_pose_threshold`].
const MAX_GAP: u64 = 33;

/// Previous-frame keypoints below this confidence do not start a spatio-temporal pose.
const INITIAL_KEYPOINT_THRESHOLD: f32 = 0.05;

/// Settings of the tracking decoder, with openpifpaf's defaults and names.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingConfig {
    /// The frontier decoder of the spatio-temporal poses (openpifpaf's `CifCaf` options).
    pub decoder: CifCafConfig,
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
    /// New one-frame tracks take over the most recently lost tracks' ids
    /// (`--trackingpose-track-recovery`).
    pub track_recovery: bool,
    /// Start each spatio-temporal pose from only its best previous keypoint
    /// (`--trackingpose-single-seed`).
    pub single_seed: bool,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        Self {
            decoder: CifCafConfig::default(),
            single_pose_threshold: 0.3,
            multi_pose_threshold: 0.2,
            multi_pose_n: 3,
            minimum_threshold: 0.1,
            track_recovery: false,
            single_seed: false,
        }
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

/// The online tracking decoder: fields of one frame in, tracked poses of that frame out. It
/// keeps the tracks between calls; [`TrackingPose::reset`] starts a new sequence.
#[derive(Debug, Clone)]
pub struct TrackingPose {
    config: TrackingConfig,
    generator: CifCaf,
    n_keypoints: usize,
    /// Keypoints a frame pose never keeps: PoseTrack 2018's ears, which it does not annotate.
    invalid_keypoints: Vec<usize>,
    active: Vec<Track>,
    frame: u64,
    last_track_id: u64,
    /// Reported ids by track id, in order of first report (openpifpaf `simplify_ids`).
    reported_ids: HashMap<u64, u64>,
}

impl TrackingPose {
    /// A tracker over a network's single-frame `cif` and `caf` heads and its `tcaf` head.
    pub fn new(cif: &CifMeta, caf: &CafMeta, tcaf: &TcafMeta, config: TrackingConfig) -> Result<Self> {
        let generator = CifCaf::spatio_temporal(cif, caf, tcaf, config.decoder.clone())?;
        let invalid_keypoints = if cif.dataset == "posetrack2018" {
            let ears = ["left_ear", "right_ear"];
            (0..cif.keypoints.len()).filter(|&i| ears.contains(&cif.keypoints[i].as_str())).collect()
        } else {
            Vec::new()
        };
        Ok(Self {
            config,
            generator,
            n_keypoints: cif.keypoints.len(),
            invalid_keypoints,
            active: Vec::new(),
            frame: 0,
            last_track_id: 0,
            reported_ids: HashMap::new(),
        })
    }

    /// Forgets every track: the next frame starts a new sequence.
    pub fn reset(&mut self) {
        self.active.clear();
        self.frame = 0;
        self.reported_ids.clear();
    }

    /// The tracks alive after the last frame.
    pub fn active(&self) -> &[Track] {
        &self.active
    }

    /// Decodes the next frame from its CIF and CAF fields and the TCAF between it and the
    /// previous frame, and returns the good tracks' poses in this frame.
    ///
    /// # Shapes
    /// - `cif`: `(K, 5, H, W)`
    /// - `caf`: `(n_connections, 8, H, W)`
    /// - `tcaf`: `(K, 8, H, W)`
    pub fn decode_frame(
        &mut self,
        cif: ArrayView4<'_, f32>,
        caf: ArrayView4<'_, f32>,
        tcaf: ArrayView4<'_, f32>,
    ) -> Result<Vec<TrackedPose>> {
        self.frame += 1;
        let frame = self.frame;
        let (track_ids, initial) = self.initial_poses();
        let decoded = self.generator.decode_from(cif, &[caf, tcaf], &initial)?;

        let lost: Vec<(u64, u64)> =
            self.active.iter().filter(|t| t.last_frame() + 1 < frame).map(|t| (t.id, t.last_frame())).collect();
        let k = self.n_keypoints;
        for (mut annotation, origin) in decoded {
            annotation.keypoints.truncate(k);
            match origin {
                Some(i) => {
                    let id = track_ids[i];
                    if let Some(track) = self.active.iter_mut().find(|t| t.id == id) {
                        track.push(frame, annotation);
                    }
                }
                None => {
                    self.last_track_id += 1;
                    self.active.push(Track::new(self.last_track_id, frame, annotation));
                }
            }
        }

        self.soft_nms();
        if self.config.track_recovery {
            self.recover(lost);
        }
        let config = self.config.clone();
        self.active.retain(|t| is_viable(t, frame, &config));
        Ok(self.report())
    }

    /// The spatio-temporal poses that continue the active tracks: the previous frame's pose in
    /// the second half, keypoints below 0.05 cleared, tallest first (openpifpaf sorts by the
    /// height of the box around the keypoints and their scales); with their track ids.
    fn initial_poses(&self) -> (Vec<u64>, Vec<InitialPose>) {
        let k = self.n_keypoints;
        let mut initial: Vec<(u64, InitialPose, f32)> = Vec::new();
        for track in &self.active {
            let mut joints = vec![Keypoint::default(); 2 * k];
            if let Some(previous) = track.pose(self.frame - 1) {
                joints[k..].copy_from_slice(&previous.keypoints);
            }
            if self.config.single_seed {
                let best = joints.iter().map(|j| j.confidence).fold(f32::NEG_INFINITY, f32::max);
                for joint in joints.iter_mut().filter(|j| j.confidence < best) {
                    *joint = Keypoint::default();
                }
            }
            for joint in joints.iter_mut().filter(|j| j.confidence < INITIAL_KEYPOINT_THRESHOLD) {
                *joint = Keypoint { scale: joint.scale, ..Keypoint::default() };
            }
            if !joints.iter().any(|j| j.confidence > 0.0) {
                continue;
            }
            let height = box_height(&joints);
            initial.push((track.id, joints, height));
        }
        initial.sort_by(|a, b| b.2.total_cmp(&a.2));
        initial.into_iter().map(|(id, joints, _)| (id, joints)).unzip()
    }

    /// Soft NMS across tracks (openpifpaf `TrackingPose.soft_nms`): this frame's keypoints below
    /// the keypoint threshold, and the invalid ones, are cleared; then, tracks ranked by their
    /// score with this frame at 1%, a keypoint that a better track's same keypoint covers in the
    /// occupancy map loses its confidence; weak keypoints are cleared again.
    fn soft_nms(&mut self) {
        if self.active.is_empty() {
            return;
        }
        let frame = self.frame;
        let threshold = self.config.decoder.nms.keypoint_threshold as f32;
        let clear_weak = |track: &mut Track| {
            if let Some(pose) = track.pose_mut(frame) {
                for keypoint in pose.keypoints.iter_mut().filter(|kp| kp.confidence < threshold) {
                    *keypoint = Keypoint { scale: keypoint.scale, ..Keypoint::default() };
                }
            }
        };
        for track in &mut self.active {
            clear_weak(track);
            if let Some(pose) = track.pose_mut(frame) {
                for &i in &self.invalid_keypoints {
                    pose.keypoints[i] = Keypoint { scale: pose.keypoints[i].scale, ..Keypoint::default() };
                }
            }
        }

        // The map spans every track's latest keypoints.
        let extent = |coordinate: fn(&Keypoint) -> f32| {
            let max = self
                .active
                .iter()
                .filter_map(Track::last_pose)
                .flat_map(|pose| pose.keypoints.iter().map(coordinate))
                .fold(f32::NEG_INFINITY, f32::max);
            f64::from(max + 1.0).max(1.0) as usize
        };
        let (height, width) = (extent(|kp| kp.y), extent(|kp| kp.x));
        let (reduction, min_scale) = self.config.decoder.occupancy;
        let mut occupancy = Occupancy::new((self.n_keypoints, height, width), reduction, min_scale);

        let mut order: Vec<(usize, f64)> =
            self.active.iter().enumerate().map(|(i, t)| (i, t.score(frame, 0.01))).collect();
        order.sort_by(|a, b| b.1.total_cmp(&a.1));
        for (i, _) in order {
            let Some(pose) = self.active[i].pose_mut(frame) else { continue };
            for (f, keypoint) in pose.keypoints.iter_mut().enumerate() {
                if keypoint.confidence == 0.0 {
                    continue;
                }
                let (x, y) = (f64::from(keypoint.x), f64::from(keypoint.y));
                if occupancy.get(f, x, y) {
                    keypoint.confidence = 0.0;
                } else {
                    occupancy.set(f, x, y, f64::from(keypoint.scale));
                }
            }
        }
        self.active.iter_mut().for_each(clear_weak);
    }

    /// Track recovery: each new one-frame track takes the id of the most recently lost track
    /// (lost: no pose in the previous frame), whose pose it becomes.
    fn recover(&mut self, mut lost: Vec<(u64, u64)>) {
        let frame = self.frame;
        let mut recovered = Vec::new();
        for i in 0..self.active.len() {
            if lost.is_empty() {
                break;
            }
            let track = &self.active[i];
            if track.len() > 1 {
                continue;
            }
            let Some(pose) = track.pose(frame).cloned() else { continue };
            // the most recent loss; on ties the first in track order
            let latest = lost.iter().map(|&(_, last)| last).max().unwrap_or(0);
            let position = lost.iter().position(|&(_, last)| last == latest).unwrap_or(0);
            let (id, _) = lost.remove(position);
            if let Some(target) = self.active.iter_mut().find(|t| t.id == id) {
                target.push(frame, pose);
            }
            recovered.push(self.active[i].id);
        }
        self.active.retain(|t| !recovered.contains(&t.id));
    }

    /// The poses of this frame's good tracks, under their reported ids.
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

/// The height of the box around the confident joints, each widened by its scale (openpifpaf
/// `Annotation.bbox`, in single precision as it computes it).
fn box_height(joints: &[Keypoint]) -> f32 {
    let visible = || joints.iter().filter(|j| j.confidence > 0.0);
    let top = visible().map(|j| j.y - j.scale).fold(f32::INFINITY, f32::min);
    let bottom = visible().map(|j| j.y + j.scale).fold(f32::NEG_INFINITY, f32::max);
    if top.is_finite() { bottom - top } else { 0.0 }
}

/// Whether `track` stays active: a pose above the multi-pose threshold in the last 33 frames
/// (openpifpaf `track_is_viable`).
fn is_viable(track: &Track, frame: u64, config: &TrackingConfig) -> bool {
    frame <= track.last_frame() + MAX_GAP
        && (0..MAX_GAP).any(|back| track.pose_score(frame, back) > config.multi_pose_threshold)
}

/// Whether `track` is reported in `frame` (openpifpaf `track_is_good`, without ignore regions:
/// its tracking decoder leaves them untagged): viable, one of the last 6 poses at least the
/// single-pose threshold or enough above the multi-pose threshold, and a current pose above
/// the minimum.
fn is_good(track: &Track, frame: u64, config: &TrackingConfig) -> bool {
    if !is_viable(track, frame, config) {
        return false;
    }
    let recent = || (0..6).map(|back| track.pose_score(frame, back));
    let single = recent().any(|s| s >= config.single_pose_threshold);
    let multi = recent().filter(|&s| s > config.multi_pose_threshold).count() >= config.multi_pose_n;
    (single || multi) && track.pose_score(frame, 0) > config.minimum_threshold
}
