//! Tracked poses as a PoseTrack 2018 sequence file (`{"images", "annotations", "categories"}`,
//! one file per video), as openpifpaf's tracking evaluation writes its predictions for
//! PoseTrack's `poseval` (openpifpaf 0.13.11 `plugins/posetrack/metric.py`, `Posetrack`
//! `accumulate` and `_write2018`).

use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::metadata::Dataset;
use crate::tracking::TrackedPose;
use crate::{Error, Result};

/// One PoseTrack 2018 sequence file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseTrack18 {
    /// Every frame of the sequence, with or without poses.
    pub images: Vec<PoseTrackImage>,
    /// The poses of all frames.
    pub annotations: Vec<PoseTrackAnnotation>,
    /// The one `person` category.
    pub categories: Vec<PoseTrackCategory>,
}

/// A frame of a sequence. openpifpaf copies the ground truth's entries; those have more fields
/// (`has_no_densepose`, `is_labeled`, `ignore_regions_x`, ...), kept in `extra`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseTrackImage {
    /// The image path relative to the data root, e.g. `images/val/000342_mpii_test/000093.jpg`;
    /// poseval reads the sequence and frame number from it.
    pub file_name: String,
    /// The image id (equal to `frame_id` in PoseTrack 2018).
    pub id: u64,
    /// The frame id, which the poses' `image_id` refers to.
    pub frame_id: u64,
    /// The sequence, e.g. `000342`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vid_id: Option<String>,
    /// The number of frames in the sequence.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nframes: Option<u64>,
    /// Any other field, written back as read.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl PoseTrackImage {
    /// A frame with only a file name and an id.
    pub fn new(file_name: impl Into<String>, frame_id: u64) -> Self {
        Self { file_name: file_name.into(), id: frame_id, frame_id, vid_id: None, nframes: None, extra: Map::new() }
    }
}

/// One tracked pose, with openpifpaf's fields in its order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseTrackAnnotation {
    /// `[x1, y1, x2, y2]` of the pose's keypoint box: openpifpaf writes the corners here,
    /// where PoseTrack's format has `[x, y, w, h]` (poseval reads no box of a prediction).
    pub bbox: [f64; 4],
    /// `[x, y, v] * 17` with `v` the keypoint confidence in `[0, 1]`; zeros for keypoints
    /// not found or outside the image.
    pub keypoints: Vec<f64>,
    /// The track.
    pub track_id: u64,
    /// The frame's `frame_id`.
    pub image_id: u64,
    /// The frame's `file_name`.
    pub image_file: String,
    /// Always 1 (person).
    pub category_id: u32,
    /// The keypoint confidences, the `v` of `keypoints`.
    pub scores: Vec<f64>,
    /// The pose score, at least 0.01.
    pub score: f64,
}

/// Python's `round(value, 2)`: the decimal nearest the binary value, ties to even (which
/// formatting with a precision computes exactly).
fn round2(value: f64) -> f64 {
    format!("{value:.2}").parse().expect("a formatted float parses")
}

impl PoseTrackAnnotation {
    /// openpifpaf's `Posetrack.accumulate` for one pose in original-image pixels on a frame
    /// of `width x height` pixels: keypoints outside `[0, w - 1] x [0, h - 1]` become
    /// invisible, confidences are clipped to `[0, 1]`, invisible keypoints are zeroed, and
    /// every number is rounded to two digits. The box is that of the pose before this clean-up.
    pub fn from_pose(pose: &TrackedPose, image: &PoseTrackImage, width: u32, height: u32) -> Self {
        let (w, h) = (f64::from(width), f64::from(height));
        let mut keypoints = Vec::with_capacity(3 * pose.annotation.keypoints.len());
        let mut scores = Vec::with_capacity(pose.annotation.keypoints.len());
        for k in &pose.annotation.keypoints {
            let (x, y) = (f64::from(k.x), f64::from(k.y));
            let outside = x < 0.0 || y < 0.0 || x > w - 1.0 || y > h - 1.0;
            let v = if outside { 0.0 } else { f64::from(k.confidence).clamp(0.0, 1.0) };
            let (x, y) = if v == 0.0 { (0.0, 0.0) } else { (x, y) };
            keypoints.extend([x, y, v].map(round2));
            scores.push(round2(v));
        }
        let [x, y, bw, bh] = pose.annotation.bbox().map(f64::from);
        Self {
            bbox: [x, y, x + bw, y + bh].map(round2),
            keypoints,
            track_id: pose.track_id,
            image_id: image.frame_id,
            image_file: image.file_name.clone(),
            category_id: 1,
            scores,
            score: round2(f64::from(pose.annotation.score)).max(0.01),
        }
    }
}

/// The `person` category of a sequence file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseTrackCategory {
    /// `person`.
    pub supercategory: String,
    /// 1.
    pub id: u32,
    /// `person`.
    pub name: String,
    /// The 17 keypoint names in PoseTrack 2018's order (COCO's with `head_bottom` and
    /// `head_top` for the eyes), which poseval maps to its joints by name.
    pub keypoints: Vec<String>,
    /// The skeleton, 1-based.
    pub skeleton: Vec<[usize; 2]>,
    /// Any other field, written back as read.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl PoseTrackCategory {
    /// The PoseTrack 2018 person, from pifpaf's PoseTrack metadata.
    pub fn person() -> Self {
        let pose = Dataset::PoseTrack.pose();
        Self {
            supercategory: "person".into(),
            id: 1,
            name: "person".into(),
            keypoints: pose.keypoints.iter().map(|k| k.to_string()).collect(),
            skeleton: pose.skeleton_one_based(),
            extra: Map::new(),
        }
    }
}

/// Collects the frames and poses of one sequence and writes its PoseTrack 2018 file.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseTrackWriter {
    document: PoseTrack18,
}

impl Default for PoseTrackWriter {
    fn default() -> Self {
        Self::new(vec![PoseTrackCategory::person()])
    }
}

impl PoseTrackWriter {
    /// A sequence with these categories (openpifpaf copies the ground truth's).
    pub fn new(categories: Vec<PoseTrackCategory>) -> Self {
        Self { document: PoseTrack18 { categories, ..PoseTrack18::default() } }
    }

    /// Adds a frame of `width x height` pixels and its poses, positions in that frame's
    /// pixels.
    pub fn add_frame(&mut self, image: PoseTrackImage, width: u32, height: u32, poses: &[TrackedPose]) {
        let annotations = poses.iter().map(|pose| PoseTrackAnnotation::from_pose(pose, &image, width, height));
        self.document.annotations.extend(annotations);
        self.document.images.push(image);
    }

    /// The sequence so far.
    pub fn document(&self) -> &PoseTrack18 {
        &self.document
    }

    /// Writes the sequence to `path` atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let bytes = serde_json::to_vec(&self.document).map_err(|e| Error::json(path, e))?;
        crate::atomic::write(path, &bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::annotation::{Annotation, Keypoint};

    fn pose(track_id: u64, keypoints: &[(f32, f32, f32)]) -> TrackedPose {
        let keypoints = keypoints.iter().map(|&(x, y, confidence)| Keypoint { x, y, confidence, scale: 2.0 }).collect();
        TrackedPose { track_id, annotation: Annotation { keypoints, score: 0.004, category_id: 1 } }
    }

    #[test]
    fn poses_are_cleaned_as_openpifpaf_accumulates_them() {
        let image = PoseTrackImage::new("images/val/000342_mpii_test/000093.jpg", 10003420093);
        let pose =
            pose(3, &[(10.125, 20.0, 0.5), (-1.0, 5.0, 0.9), (99.5, 5.0, 0.9), (4.0, 4.0, 1.5), (7.0, 7.0, 0.0)]);
        let ann = PoseTrackAnnotation::from_pose(&pose, &image, 100, 50);
        assert_eq!(ann.keypoints, [10.12, 20.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4.0, 4.0, 1.0, 0.0, 0.0, 0.0]);
        assert_eq!(ann.scores, [0.5, 0.0, 0.0, 1.0, 0.0]);
        // The box of the keypoints as decoded, grown by their joint scales, as corners.
        assert_eq!(ann.bbox, [-3.0, 2.0, 101.5, 22.0]);
        assert_eq!((ann.track_id, ann.image_id, ann.score), (3, 10003420093, 0.01));
        assert_eq!(ann.image_file, "images/val/000342_mpii_test/000093.jpg");
    }

    #[test]
    fn the_person_category_names_posetrack_keypoints() {
        let person = PoseTrackCategory::person();
        assert_eq!(person.keypoints.len(), 17);
        assert_eq!(person.keypoints[1], "head_bottom");
        assert!(person.skeleton.iter().all(|&[a, b]| (1..=17).contains(&a) && (1..=17).contains(&b)));
    }
}
