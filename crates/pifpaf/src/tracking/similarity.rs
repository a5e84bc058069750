//! The tracking baseline of paper Table V (openpifpaf `decoder.PoseSimilarity`): single-image
//! poses from the frontier decoder, assigned to the active tracks by a minimum-cost assignment
//! of a pose distance (scipy's `linear_sum_assignment`, here the `lsap` crate's port of the
//! same algorithm).

use ndarray::ArrayView4;

use super::{TrackConfig, TrackedPose, Tracks, invalid_keypoints};
use crate::annotation::{Annotation, Keypoint};
use crate::decoder::{CifCaf, CifCafConfig};
use crate::headmeta::{CafMeta, CifMeta};
use crate::tracking::Track;
use crate::{Error, Result};

/// The cost of a pair that cannot match: a track too old, or with no pose to compare.
const NO_MATCH: f64 = 1000.0;

/// The cost of leaving a track without a pose this frame (occlusion).
const LOSE_TRACK: f64 = 100.0;

/// Tracks older than this many skipped frames match nothing.
const MAX_SKIPPED: u64 = 12;

/// Keypoints below this confidence count as invisible to the Euclidean distance.
const VISIBLE: f32 = 0.05;

/// How far a new pose is from a track (openpifpaf `decoder.pose_distance`).
#[derive(Debug, Clone, PartialEq)]
pub enum PoseDistance {
    /// The mean distance in pixels between corresponding keypoints, each clipped at 110 and
    /// 110 where either is invisible (`--posesimilarity-distance euclidean`).
    Euclidean {
        /// Which poses of the track to compare with, counted back from its latest pose
        /// (`1` the latest); the smallest distance counts. openpifpaf's `euclidean` uses
        /// `[1]`, `euclidean4` `[1, 4, 8, 12]`.
        track_poses: Vec<usize>,
    },
    /// `110 (1 - OKS)` over the keypoints visible in both, with the OKS sigmas times `inflate`
    /// and the mean of the two poses' box scales (`--posesimilarity-distance oks`,
    /// `--posesimilarity-oks-inflate`, 1).
    Oks {
        /// As for [`PoseDistance::Euclidean`].
        track_poses: Vec<usize>,
        /// Factor on the sigmas.
        inflate: f64,
    },
}

impl PoseDistance {
    /// openpifpaf's `euclidean` distance.
    pub fn euclidean() -> Self {
        Self::Euclidean { track_poses: vec![1] }
    }

    /// openpifpaf's `euclidean4` distance.
    pub fn euclidean4() -> Self {
        Self::Euclidean { track_poses: vec![1, 4, 8, 12] }
    }

    /// openpifpaf's `oks` distance.
    pub fn oks() -> Self {
        Self::Oks { track_poses: vec![1], inflate: 1.0 }
    }

    /// This distance with OKS sigmas times `inflate` (`--posesimilarity-oks-inflate`); a
    /// Euclidean distance stays as it is.
    pub fn inflated(self, inflate: f64) -> Self {
        match self {
            Self::Oks { track_poses, .. } => Self::Oks { track_poses, inflate },
            euclidean => euclidean,
        }
    }

    fn track_poses(&self) -> &[usize] {
        match self {
            Self::Euclidean { track_poses } | Self::Oks { track_poses, .. } => track_poses,
        }
    }
}

/// Settings of the pose-similarity tracker.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSimilarityConfig {
    /// The single-image decoder.
    pub decoder: CifCafConfig,
    /// When tracks are reported and kept.
    pub tracks: TrackConfig,
    /// The pose distance.
    pub distance: PoseDistance,
}

impl Default for PoseSimilarityConfig {
    fn default() -> Self {
        Self { decoder: CifCafConfig::default(), tracks: TrackConfig::default(), distance: PoseDistance::euclidean() }
    }
}

/// The online pose-similarity tracker. It keeps the tracks between calls;
/// [`PoseSimilarity::reset`] starts a new sequence.
#[derive(Debug, Clone)]
pub struct PoseSimilarity {
    config: PoseSimilarityConfig,
    decoder: CifCaf,
    /// The keypoints compared, and their OKS sigmas.
    valid_keypoints: Vec<usize>,
    sigmas: Vec<f64>,
    tracks: Tracks,
}

impl PoseSimilarity {
    /// A tracker over a network's `cif` and `caf` heads.
    pub fn new(cif: &CifMeta, caf: &CafMeta, config: PoseSimilarityConfig) -> Result<Self> {
        if let Some(&n) = config.distance.track_poses().iter().find(|&&n| n == 0) {
            return Err(Error::invalid("pose distance", format!("track pose {n}: counts from 1, the latest")));
        }
        if let PoseDistance::Oks { inflate, .. } = config.distance
            && !(inflate.is_finite() && inflate > 0.0)
        {
            return Err(Error::invalid("OKS inflate", format!("{inflate} is not a positive factor")));
        }
        config.tracks.validated()?;
        let invalid = invalid_keypoints(&cif.dataset, &cif.keypoints);
        let valid_keypoints = (0..cif.keypoints.len()).filter(|i| !invalid.contains(i)).collect();
        Ok(Self {
            decoder: CifCaf::new(cif, &[caf], config.decoder.clone())?,
            valid_keypoints,
            sigmas: cif.sigmas.iter().map(|&s| f64::from(s)).collect(),
            tracks: Tracks::new(config.tracks),
            config,
        })
    }

    /// Forgets every track: the next frame starts a new sequence.
    pub fn reset(&mut self) {
        self.tracks.reset();
    }

    /// Decodes the next frame and returns the good tracks' poses in it.
    ///
    /// # Shapes
    /// - `cif`: `(K, 5, H, W)`
    /// - `caf`: `(n_connections, 8, H, W)`
    pub fn decode_frame(&mut self, cif: ArrayView4<'_, f32>, caf: ArrayView4<'_, f32>) -> Result<Vec<TrackedPose>> {
        let frame = self.tracks.next_frame();
        // openpifpaf's `prune_active`: at most 33 frames old, and a track of one or two poses
        // only while it continues.
        self.tracks.active.retain(|t| frame - t.last_frame() <= super::MAX_GAP);
        self.tracks.active.retain(|t| frame - t.last_frame() == 1 || t.len() > 2);

        let poses = self.decoder.decode(cif, &[caf])?;
        let n_tracks = self.tracks.active.len();
        // Rows: the tracks, then one "lose this track" row per track; columns: the poses.
        let mut cost = vec![NO_MATCH; 2 * n_tracks * poses.len()];
        for (t, track) in self.tracks.active.iter().enumerate() {
            for (p, pose) in poses.iter().enumerate() {
                cost[t * poses.len() + p] = self.distance(frame, pose, track);
                cost[(n_tracks + t) * poses.len() + p] = LOSE_TRACK;
            }
        }
        let (rows, columns) = lsap::solve(2 * n_tracks, poses.len(), &cost, false)
            .map_err(|e| Error::invalid("pose assignment", format!("no assignment: {e}")))?;

        let mut assigned: Vec<Option<u64>> = vec![None; poses.len()];
        for (t, p) in rows.into_iter().zip(columns) {
            if t < n_tracks {
                assigned[p] = Some(self.tracks.active[t].id);
            }
        }
        for (pose, track) in poses.into_iter().zip(assigned) {
            match track {
                Some(id) => self.tracks.extend(id, pose),
                None => self.tracks.start(pose),
            }
        }
        self.tracks.retain_viable();
        Ok(self.tracks.report())
    }

    /// The smallest distance from `pose` to the compared poses of `track`.
    fn distance(&self, frame: u64, pose: &Annotation, track: &Track) -> f64 {
        let skipped = frame - track.last_frame() - 1;
        if skipped > MAX_SKIPPED {
            return NO_MATCH;
        }
        // openpifpaf counts skipped frames against the poses: a track that skipped `s` frames
        // compares its pose `back - s` from the end where it would have compared `back`.
        let distances = self.config.distance.track_poses().iter().map(|&back| {
            match (back as u64).checked_sub(skipped).and_then(|n| track.nth_last_pose(n as usize)) {
                Some(previous) => self.pose_distance(pose, previous),
                None => NO_MATCH,
            }
        });
        distances.fold(f64::INFINITY, f64::min)
    }

    fn pose_distance(&self, pose: &Annotation, previous: &Annotation) -> f64 {
        let pairs = || self.valid_keypoints.iter().map(|&i| (i, &pose.keypoints[i], &previous.keypoints[i]));
        match &self.config.distance {
            PoseDistance::Euclidean { .. } => {
                let penalty = 110.0f32;
                let distances: Vec<f32> = pairs()
                    .map(|(_, a, b)| {
                        if a.confidence < VISIBLE || b.confidence < VISIBLE {
                            penalty
                        } else {
                            keypoint_distance(a, b).clamp(0.0, penalty)
                        }
                    })
                    .collect();
                f64::from(crate::numpy::sum(&distances) / distances.len() as f32)
            }
            PoseDistance::Oks { inflate, .. } => {
                let visible: Vec<_> = pairs().filter(|(_, a, b)| a.confidence > 0.0 && b.confidence > 0.0).collect();
                if visible.is_empty() {
                    return NO_MATCH;
                }
                let scale = (0.5 * (self.box_scale(pose) + self.box_scale(previous))).max(1.0);
                let oks = visible
                    .iter()
                    .map(|&(i, a, b)| {
                        let d = keypoint_distance(a, b);
                        let d2 = f64::from(d * d);
                        let k = 2.0 * self.sigmas[i] * inflate;
                        (-0.5 * d2 / (scale * scale * k * k)).exp()
                    })
                    .sum::<f64>()
                    / visible.len() as f64;
                110.0 * (1.0 - oks)
            }
        }
    }

    /// The square root of the area of the box around a pose's confident compared keypoints
    /// (openpifpaf `Oks.scale`).
    fn box_scale(&self, pose: &Annotation) -> f64 {
        let visible: Vec<&Keypoint> =
            self.valid_keypoints.iter().map(|&i| &pose.keypoints[i]).filter(|k| k.confidence > 0.0).collect();
        let range = |coordinate: fn(&Keypoint) -> f32| {
            let values = visible.iter().map(|k| coordinate(k));
            values.clone().fold(f32::NEG_INFINITY, f32::max) - values.fold(f32::INFINITY, f32::min)
        };
        f64::from((range(|k| k.x) * range(|k| k.y)).sqrt())
    }
}

/// The distance between two keypoints in single precision, as `numpy.linalg.norm` computes it
/// for `float32` poses.
fn keypoint_distance(a: &Keypoint, b: &Keypoint) -> f32 {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    (dx * dx + dy * dy).sqrt()
}
