//! Tracking with the Temporal Composite Association Field (paper Sec. IV-B "Spatio-Temporal
//! Poses"; openpifpaf `decoder.TrackingPose`).
//!
//! Each frame, every active track's pose of the previous frame becomes the second half of a
//! spatio-temporal pose of `2 K` joints; the frontier decoder completes these poses first,
//! reaching this frame through the TCAF's temporal connections and spreading through the CAF,
//! then grows new poses from the remaining seeds ([`CifCaf::spatio_temporal`]). The
//! current-frame halves extend their tracks, or start new ones; a soft NMS then removes
//! keypoints that a better track covers.

use ndarray::ArrayView4;

use super::{TrackConfig, TrackedPose, Tracks, invalid_keypoints};
use crate::Result;
use crate::annotation::{Keypoint, keypoint_box};
use crate::decoder::occupancy::Occupancy;
use crate::decoder::{CifCaf, CifCafConfig, InitialPose};
use crate::headmeta::{CafMeta, CifMeta, TcafMeta};
use crate::tracking::Track;

/// Previous-frame keypoints below this confidence do not start a spatio-temporal pose.
const INITIAL_KEYPOINT_THRESHOLD: f32 = 0.05;

/// Settings of the TCAF tracking decoder, with openpifpaf's defaults and names.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrackingConfig {
    /// The frontier decoder of the spatio-temporal poses (openpifpaf's `CifCaf` options).
    pub decoder: CifCafConfig,
    /// When tracks are reported and kept.
    pub tracks: TrackConfig,
    /// New one-frame tracks take over the most recently lost tracks' ids
    /// (`--trackingpose-track-recovery`).
    pub track_recovery: bool,
    /// Start each spatio-temporal pose from only its best previous keypoint
    /// (`--trackingpose-single-seed`).
    pub single_seed: bool,
}

/// The online TCAF tracking decoder. It keeps the tracks between calls;
/// [`TrackingPose::reset`] starts a new sequence.
#[derive(Debug, Clone)]
pub struct TrackingPose {
    config: TrackingConfig,
    generator: CifCaf,
    n_keypoints: usize,
    invalid_keypoints: Vec<usize>,
    tracks: Tracks,
}

impl TrackingPose {
    /// A tracker over a network's single-frame `cif` and `caf` heads and its `tcaf` head.
    pub fn new(cif: &CifMeta, caf: &CafMeta, tcaf: &TcafMeta, config: TrackingConfig) -> Result<Self> {
        config.tracks.validated()?;
        Ok(Self {
            generator: CifCaf::spatio_temporal(cif, caf, tcaf, config.decoder.clone())?,
            n_keypoints: cif.keypoints.len(),
            invalid_keypoints: invalid_keypoints(&cif.dataset, &cif.keypoints),
            tracks: Tracks::new(config.tracks),
            config,
        })
    }

    /// Forgets every track: the next frame starts a new sequence.
    pub fn reset(&mut self) {
        self.tracks.reset();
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
        let frame = self.tracks.next_frame();
        let (track_ids, initial) = self.initial_poses();
        let decoded = self.generator.decode_from(cif, &[caf, tcaf], &initial)?;

        let lost: Vec<(u64, u64)> =
            self.tracks.active.iter().filter(|t| t.last_frame() + 1 < frame).map(|t| (t.id, t.last_frame())).collect();
        for (mut pose, origin) in decoded {
            pose.keypoints.truncate(self.n_keypoints);
            match origin {
                Some(i) => self.tracks.extend(track_ids[i], pose),
                None => self.tracks.start(pose),
            }
        }
        self.soft_nms();
        if self.config.track_recovery {
            self.recover(lost);
        }
        self.tracks.retain_viable();
        Ok(self.tracks.report())
    }

    /// The spatio-temporal poses that continue the active tracks: the previous frame's pose in
    /// the second half, keypoints below 0.05 cleared, tallest first (openpifpaf sorts by the
    /// height of the box around the keypoints and their scales); with their track ids.
    fn initial_poses(&self) -> (Vec<u64>, Vec<InitialPose>) {
        let k = self.n_keypoints;
        let previous_frame = self.tracks.frame - 1;
        let mut initial: Vec<(u64, InitialPose, f32)> = Vec::new();
        for track in &self.tracks.active {
            let mut joints = vec![Keypoint::default(); 2 * k];
            if let Some(previous) = track.pose(previous_frame) {
                joints[k..].copy_from_slice(&previous.keypoints);
            }
            if self.config.single_seed {
                let best = joints.iter().map(|j| j.confidence).fold(f32::NEG_INFINITY, f32::max);
                for joint in joints.iter_mut().filter(|j| j.confidence < best) {
                    *joint = Keypoint::default();
                }
            }
            for joint in joints.iter_mut().filter(|j| j.confidence < INITIAL_KEYPOINT_THRESHOLD) {
                clear(joint);
            }
            if !joints.iter().any(|j| j.confidence > 0.0) {
                continue;
            }
            // openpifpaf sorts by the height of `Annotation.bbox`
            let height = keypoint_box(&joints)[3];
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
        let active = &mut self.tracks.active;
        if active.is_empty() {
            return;
        }
        let frame = self.tracks.frame;
        let threshold = self.config.decoder.nms.keypoint_threshold as f32;
        let clear_weak = |track: &mut Track| {
            if let Some(pose) = track.pose_mut(frame) {
                pose.keypoints.iter_mut().filter(|kp| kp.confidence < threshold).for_each(clear);
            }
        };
        for track in active.iter_mut() {
            clear_weak(track);
            if let Some(pose) = track.pose_mut(frame) {
                self.invalid_keypoints.iter().for_each(|&i| clear(&mut pose.keypoints[i]));
            }
        }

        // The map spans every track's latest keypoints.
        let extent = |coordinate: fn(&Keypoint) -> f32| {
            let max = active
                .iter()
                .filter_map(Track::last_pose)
                .flat_map(|pose| pose.keypoints.iter().map(coordinate))
                .fold(f32::NEG_INFINITY, f32::max);
            f64::from(max + 1.0).max(1.0) as usize
        };
        let (height, width) = (extent(|kp| kp.y), extent(|kp| kp.x));
        let (reduction, min_scale) = self.config.decoder.occupancy;
        let mut occupancy = Occupancy::new((self.n_keypoints, height, width), reduction, min_scale);

        let mut order: Vec<(usize, f64)> = active.iter().enumerate().map(|(i, t)| (i, t.score(frame, 0.01))).collect();
        order.sort_by(|a, b| b.1.total_cmp(&a.1));
        for (i, _) in order {
            let Some(pose) = active[i].pose_mut(frame) else { continue };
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
        active.iter_mut().for_each(clear_weak);
    }

    /// Track recovery: each new one-frame track hands its pose to the most recently lost track
    /// (lost: no pose in the previous frame) and is dropped.
    fn recover(&mut self, mut lost: Vec<(u64, u64)>) {
        let frame = self.tracks.frame;
        let mut recovered = Vec::new();
        for i in 0..self.tracks.active.len() {
            if lost.is_empty() {
                break;
            }
            let track = &self.tracks.active[i];
            if track.len() > 1 {
                continue;
            }
            let Some(pose) = track.pose(frame).cloned() else { continue };
            // the most recent loss; on ties the first in track order
            let latest = lost.iter().map(|&(_, last)| last).max().unwrap_or(0);
            let position = lost.iter().position(|&(_, last)| last == latest).unwrap_or(0);
            recovered.push(track.id);
            let (id, _) = lost.remove(position);
            self.tracks.extend(id, pose);
        }
        self.tracks.active.retain(|t| !recovered.contains(&t.id));
    }
}

/// Clears a keypoint's position and confidence; its scale stays, as openpifpaf clears the rows
/// of `data` but not `joint_scales`.
fn clear(keypoint: &mut Keypoint) {
    *keypoint = Keypoint { scale: keypoint.scale, ..Keypoint::default() };
}
