//! PoseTrack 2018 sequence files (`{"images", "annotations", "categories"}`, one file per
//! video): one set of types for the ground truth that training
//! ([`crate::dataset::posetrack`]) and evaluation ([`crate::eval::posetrack`]) read, and for the
//! predictions that openpifpaf's tracking evaluation writes for PoseTrack's `poseval`
//! (openpifpaf 0.13.11 `plugins/posetrack/metric.py`, `Posetrack.accumulate` and
//! `_write2018`), which [`PoseTrackWriter`] writes.
//!
//! Numbers are read as JSON's doubles (poseval's); training takes them as `f32`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::metadata::Dataset;
use crate::tracking::TrackedPose;
use crate::{Error, Result};

/// One PoseTrack 2018 sequence file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseTrack18 {
    /// Every frame of the sequence, in order, with or without poses.
    pub images: Vec<PoseTrackImage>,
    /// The poses of all frames.
    #[serde(default)]
    pub annotations: Vec<PoseTrackAnnotation>,
    /// The categories: one, `person`, whose `keypoints` name the keypoints in order.
    #[serde(default)]
    pub categories: Vec<PoseTrackCategory>,
}

impl PoseTrack18 {
    /// Reads a sequence file; an error names the file.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = crate::limits::read(path, crate::limits::MAX_JSON_BYTES)?;
        serde_json::from_slice(&bytes).map_err(|e| Error::json(path, e))
    }
}

/// The sequence files of `pattern`: a file, a folder's `*.json` files, or `DIR/*SUFFIX`
/// (openpifpaf's `annotations/val/*.json` glob), in name order.
pub fn sequence_files(pattern: &Path) -> Result<Vec<PathBuf>> {
    let what = pattern.display().to_string();
    let name = pattern.file_name().and_then(|n| n.to_str()).unwrap_or_default();
    let (dir, suffix) = match name.strip_prefix('*') {
        Some(suffix) if !suffix.contains('*') => (pattern.parent().unwrap_or(Path::new(".")), suffix),
        Some(_) => return Err(Error::invalid(what, "only DIR/*SUFFIX patterns are read")),
        None if pattern.is_dir() => (pattern, ".json"),
        None => return Ok(vec![pattern.to_owned()]),
    };
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.ends_with(suffix)))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::invalid(what, "no sequence files"));
    }
    Ok(files)
}

/// A frame of a sequence. The ground truth's entries have more fields (`has_no_densepose`,
/// `is_labeled`, ...), kept in `extra`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseTrackImage {
    /// The image path relative to the data root, e.g. `images/val/000342_mpii_test/000093.jpg`;
    /// poseval reads the sequence and frame number from it.
    pub file_name: String,
    /// The image id, which poses' `image_id` name for poseval (equal to `frame_id` in
    /// PoseTrack 2018; [`image_id`](Self::image_id) falls back to it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<u64>,
    /// The frame id, which poses' `image_id` name for openpifpaf's training data.
    pub frame_id: u64,
    /// The sequence, e.g. `000342`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vid_id: Option<String>,
    /// The number of frames in the sequence.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nframes: Option<u64>,
    /// Ignore regions (ground truth): the x coordinates of each polygon.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ignore_regions_x: Vec<Vec<f64>>,
    /// Ignore regions: the y coordinates of each polygon.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ignore_regions_y: Vec<Vec<f64>>,
    /// Any other field, written back as read.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl PoseTrackImage {
    /// A frame with only a file name and an id (as `id` and `frame_id`).
    pub fn new(file_name: impl Into<String>, frame_id: u64) -> Self {
        Self {
            file_name: file_name.into(),
            id: Some(frame_id),
            frame_id,
            vid_id: None,
            nframes: None,
            ignore_regions_x: Vec::new(),
            ignore_regions_y: Vec::new(),
            extra: Map::new(),
        }
    }

    /// The id that poseval matches poses' `image_id` with: `id`, else `frame_id`.
    pub fn image_id(&self) -> u64 {
        self.id.unwrap_or(self.frame_id)
    }
}

/// One person in a frame: a ground-truth pose, or a tracked pose with openpifpaf's fields in
/// its order.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseTrackAnnotation {
    /// The person's box: `[x, y, w, h]` in the ground truth; `[x1, y1, x2, y2]` of the pose's
    /// keypoint box in predictions (openpifpaf writes the corners there; poseval reads no box
    /// of a prediction).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bbox: Option<[f64; 4]>,
    /// The head box `[x, y, w, h]` (ground truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bbox_head: Option<[f64; 4]>,
    /// `x, y, v` per keypoint, `0, 0, 0` where unannotated; in predictions `v` is the keypoint
    /// confidence in `[0, 1]`, and keypoints not found or outside the image are zeros.
    #[serde(default)]
    pub keypoints: Vec<f64>,
    /// The person's track.
    #[serde(default)]
    pub track_id: i64,
    /// The frame: its `frame_id` for openpifpaf's training data, its `id` for poseval.
    pub image_id: u64,
    /// The frame's `file_name` (predictions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_file: Option<String>,
    /// 1 (person).
    #[serde(default)]
    pub category_id: u32,
    /// The keypoint confidences, the `v` of `keypoints` (predictions).
    #[serde(default)]
    pub scores: Vec<f64>,
    /// The pose score (predictions: at least 0.01).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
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
            bbox: Some([x, y, x + bw, y + bh].map(round2)),
            bbox_head: None,
            keypoints,
            // track ids count up from 1
            track_id: pose.track_id as i64,
            image_id: image.frame_id,
            image_file: Some(image.file_name.clone()),
            category_id: 1,
            scores,
            score: Some(round2(f64::from(pose.annotation.score)).max(0.01)),
        }
    }
}

/// The `person` category of a sequence file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseTrackCategory {
    /// `person`.
    #[serde(default)]
    pub supercategory: String,
    /// 1.
    #[serde(default)]
    pub id: u32,
    /// `person`.
    #[serde(default)]
    pub name: String,
    /// The 17 keypoint names in PoseTrack 2018's order (COCO's with `head_bottom` and
    /// `head_top` for the eyes), which poseval maps to its joints by name, in the order of an
    /// annotation's `keypoints`.
    #[serde(default)]
    pub keypoints: Vec<String>,
    /// The skeleton, 1-based.
    #[serde(default)]
    pub skeleton: Vec<[usize; 2]>,
    /// Any other field, written back as read.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl PoseTrackCategory {
    /// The PoseTrack 2018 person, from pifpaf's PoseTrack metadata.
    pub fn person() -> Self {
        let pose = Dataset::POSETRACK.pose();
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
    fn sequence_files_are_a_file_a_folder_or_a_glob_in_name_order() {
        let tmp = tempfile::Builder::new().prefix("pifpaf-sequence-files-").tempdir().unwrap();
        let dir = tmp.path();
        for name in ["b.json", "a.json", "notes.txt"] {
            std::fs::write(dir.join(name), "{}").unwrap();
        }
        let jsons = vec![dir.join("a.json"), dir.join("b.json")];
        assert_eq!(sequence_files(dir).unwrap(), jsons);
        assert_eq!(sequence_files(&dir.join("*.json")).unwrap(), jsons);
        assert_eq!(sequence_files(&dir.join("*.txt")).unwrap(), [dir.join("notes.txt")]);
        assert_eq!(sequence_files(&dir.join("b.json")).unwrap(), [dir.join("b.json")]);
        assert!(sequence_files(&dir.join("*.csv")).unwrap_err().to_string().contains("no sequence files"));
        assert!(sequence_files(&dir.join("*a*.json")).is_err());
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
        assert_eq!(ann.bbox, Some([-3.0, 2.0, 101.5, 22.0]));
        assert_eq!((ann.track_id, ann.image_id, ann.score), (3, 10003420093, Some(0.01)));
        assert_eq!(ann.image_file.as_deref(), Some("images/val/000342_mpii_test/000093.jpg"));
    }

    #[test]
    fn the_person_category_names_posetrack_keypoints() {
        let person = PoseTrackCategory::person();
        assert_eq!(person.keypoints.len(), 17);
        assert_eq!(person.keypoints[1], "head_bottom");
        assert!(person.skeleton.iter().all(|&[a, b]| (1..=17).contains(&a) && (1..=17).contains(&b)));
    }
}
