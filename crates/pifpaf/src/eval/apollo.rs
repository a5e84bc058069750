//! ApolloCar3D's keypoint detection rate and mean pixel error (OpenPifPaf paper, Table IV), as
//! openpifpaf 0.13.11's `plugins/apollocar3d/metrics.py::MeanPixelError` computes them next to
//! the COCO keypoint AP of its `apollo` data module.
//!
//! The reference scores every ground-truth keypoint against the predictions "all vs all":
//!
//! * **Ground truth.** Per image, the non-crowd annotations of the category (openpifpaf's
//!   `CocoDataset(category_ids=[1])` and `ToKpAnnotations`). Of each, only the keypoints with
//!   visibility `v > 1` (ApolloCar3D's conversion marks every labelled keypoint `v = 2`), and
//!   only instances with more than three of them ([`MIN_LABELLED_KEYPOINTS`]).
//! * **Matching.** Keypoint `k` of a car is compared with keypoint `k` of *every* prediction on
//!   the image, whatever its confidence or instance (no one-to-one assignment); the nearest one
//!   (the first on ties) gives the distance `d`.
//! * **Detected.** `d < 10` px ([`DETECTION_THRESHOLD_PX`], strictly). The mean pixel error
//!   averages `d` over the detected keypoints only; the detection rate is the percentage of
//!   scored keypoints that are detected. Both pool every keypoint of every image (no per-image
//!   mean); either is `0.0` when there is nothing to average.
//! * **Scaled.** The same with the offset stretched by `368 / w` in x and `368 / h` in y, the
//!   ground-truth box scaled to a 368-pixel CPM crop ([`CPM_CROP_PX`]). The reference then
//!   averages the *unscaled* `d` of the keypoints detected at scale, and so does this module.
//! * **Images without predictions.** Their keypoints are skipped, not counted as missed: they
//!   change neither rate. [`PixelErrorStats::images_without_predictions`] counts them.
//!
//! The reference takes coordinates as `float32` (its annotation arrays), so the offsets and
//! their norms are computed in `f32` here too, the scaled norm in `f64` as numpy promotes it.
//!
//! The predictions come as a COCO results file (what openpifpaf's `--write-predictions`
//! writes). Two of openpifpaf's file conventions are undone: its COCO metric writes a
//! placeholder pose, all keypoints `[0, 0, 0]`, for an image without predictions, which
//! `MeanPixelError` never saw, so an all-zero pose is dropped; and results of other categories
//! are ignored (openpifpaf's car decoder yields category 1 only). Its COCO metric also keeps at
//! most 20 poses per image in the file while `MeanPixelError` sees all of them; a file cannot
//! bring those back.
//!
//! ```no_run
//! use pifpaf::eval::apollo::{PixelErrorParams, evaluate_pixel_error_file};
//! use pifpaf::metadata::Dataset;
//! # fn main() -> pifpaf::Result<()> {
//! let stats = evaluate_pixel_error_file(
//!     "apollo_keypoints_66_val.json".as_ref(),
//!     "predictions.json".as_ref(),
//!     &PixelErrorParams::for_dataset(Dataset::APOLLOCAR_66),
//! )?;
//! println!("{stats}");
//! # Ok(())
//! # }
//! ```

use std::collections::{BTreeMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};

use hotcoco::Dataset as CocoDataset;
use serde::Serialize;

use super::{read_dataset, read_results};
use crate::annotation::CocoKeypointResult;
use crate::metadata::Dataset;
use crate::{Error, Result};

/// A keypoint is detected when its nearest prediction is closer than this (in pixels, strictly).
pub const DETECTION_THRESHOLD_PX: f64 = 10.0;

/// The crop size of the scaled metric: each car's box is stretched to this many pixels
/// (openpifpaf's `MeanPixelError.px_ref`, the input size of Convolutional Pose Machines).
pub const CPM_CROP_PX: f64 = 368.0;

/// An instance is scored only with at least this many keypoints of visibility `v > 1`
/// (the reference skips instances with three or fewer).
pub const MIN_LABELLED_KEYPOINTS: usize = 4;

/// What to score: the category and the number of keypoints of its poses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelErrorParams {
    /// The ground-truth and result category (1, `car`, in ApolloCar3D's conversion).
    pub category_id: u64,
    /// Keypoints per pose: 24 or 66 for ApolloCar3D. Keypoint arrays hold `3 * n_keypoints`.
    pub n_keypoints: usize,
}

impl PixelErrorParams {
    /// Category 1 with the keypoint count of `dataset` (e.g. [`Dataset::APOLLOCAR_24`]).
    pub fn for_dataset(dataset: Dataset) -> Self {
        Self { category_id: 1, n_keypoints: dataset.pose().n_keypoints() }
    }
}

impl Default for PixelErrorParams {
    /// ApolloCar3D with 66 keypoints, openpifpaf's default car pose.
    fn default() -> Self {
        Self::for_dataset(Dataset::APOLLOCAR_66)
    }
}

/// The four numbers of openpifpaf's `MeanPixelError.stats()`, with the counts behind them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PixelErrorStats {
    /// Mean distance in pixels of the detected keypoints to their nearest prediction.
    pub mean_pixel_error: f64,
    /// Mean (unscaled) distance of the keypoints detected at the 368-pixel crop scale.
    pub mean_pixel_error_scaled: f64,
    /// Percentage of scored keypoints with a prediction within 10 px.
    pub detection_rate: f64,
    /// Percentage of scored keypoints within 10 px once their car is scaled to 368 px.
    pub detection_rate_scaled: f64,
    /// Ground-truth keypoints scored (the denominator of both rates).
    pub keypoints: usize,
    /// Of those, the detected ones.
    pub detected: usize,
    /// Of those, the ones detected at the crop scale.
    pub detected_scaled: usize,
    /// Images with a scored instance and at least one prediction.
    pub images: usize,
    /// Images with a scored instance but no prediction: their keypoints are not counted.
    pub images_without_predictions: usize,
}

impl PixelErrorStats {
    /// openpifpaf's `text_labels` of the four [`Self::stats`].
    pub const TEXT_LABELS: [&'static str; 4] =
        ["Mean Pixel Error", "Mean Pixel Error Scaled", "Detection Rate [%]", "Detection Rate Scaled[%]"];

    /// `[mean pixel error, scaled, detection rate %, scaled]`, openpifpaf's `stats` order.
    pub fn stats(&self) -> [f64; 4] {
        [self.mean_pixel_error, self.mean_pixel_error_scaled, self.detection_rate, self.detection_rate_scaled]
    }

    /// openpifpaf's `{"stats", "text_labels"}` record, with the counts added.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "stats": self.stats(),
            "text_labels": Self::TEXT_LABELS,
            "keypoints": self.keypoints,
            "detected": self.detected,
            "detected_scaled": self.detected_scaled,
            "images": self.images,
            "images_without_predictions": self.images_without_predictions,
        })
    }
}

impl fmt::Display for PixelErrorStats {
    /// openpifpaf's final log lines, spaces included:
    /// `Final Results: \nMean Pixel Error [scaled] : 3.141593 [2.718282] \nDetection Rate ...`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "Final Results: ")?;
        writeln!(f, "Mean Pixel Error [scaled] : {:.6} [{:.6}] ", self.mean_pixel_error, self.mean_pixel_error_scaled)?;
        write!(f, "Detection Rate [scaled]: {:.6} [{:.6}]", self.detection_rate, self.detection_rate_scaled)
    }
}

/// One scored ground-truth instance: its `v > 1` keypoints and the crop scale of its box.
#[derive(Debug, Clone)]
struct Instance {
    /// `(keypoint index, [x, y])`, as `f32` like the reference's annotation arrays.
    keypoints: Vec<(usize, [f32; 2])>,
    /// `[368 / w, 368 / h]` of the instance's `bbox`.
    scale: [f64; 2],
}

/// A loaded, checked ground truth, to score any number of result sets against.
#[derive(Debug, Clone)]
pub struct PixelErrorEvaluator {
    path: PathBuf,
    params: PixelErrorParams,
    /// Every image id of the file.
    image_ids: HashSet<u64>,
    /// Every category id of the file.
    category_ids: HashSet<u64>,
    /// The scored instances per image, images sorted, instances in file order.
    instances: BTreeMap<u64, Vec<Instance>>,
}

impl PixelErrorEvaluator {
    /// Reads the COCO annotation file `ground_truth` and checks it against `params`: the
    /// category exists (naming `n_keypoints` keypoints, if it names any), every non-crowd
    /// annotation of it with keypoints has `3 * n_keypoints` finite values on a known image,
    /// and every scored one has a box of positive width and height (openpifpaf divides by
    /// them, and fails on a zero or missing box). Crowd annotations are not read.
    pub fn new(ground_truth: &Path, params: &PixelErrorParams) -> Result<Self> {
        Self::from_dataset(ground_truth, &read_dataset(ground_truth)?, params)
    }

    fn from_dataset(path: &Path, dataset: &CocoDataset, params: &PixelErrorParams) -> Result<Self> {
        let name = path.display();
        if params.n_keypoints == 0 {
            return Err(Error::invalid("n_keypoints", "need at least one keypoint"));
        }
        let category = dataset.categories.iter().find(|c| c.id == params.category_id).ok_or_else(|| {
            Error::invalid("category_id", format!("{} is not a category of {name}", params.category_id))
        })?;
        if let Some(names) = category.keypoints.as_ref().filter(|n| !n.is_empty() && n.len() != params.n_keypoints) {
            return Err(Error::invalid(
                "n_keypoints",
                format!(
                    "{} for category {} of {name}, which has {} keypoints",
                    params.n_keypoints,
                    category.id,
                    names.len()
                ),
            ));
        }

        let image_ids: HashSet<u64> = dataset.images.iter().map(|i| i.id).collect();
        let mut instances: BTreeMap<u64, Vec<Instance>> = BTreeMap::new();
        for ann in dataset.annotations.iter().filter(|a| a.category_id == params.category_id && !a.iscrowd) {
            let what = || format!("annotation {} of {name}", ann.id);
            if !image_ids.contains(&ann.image_id) {
                return Err(Error::invalid(what(), format!("image {} is not in the file's images", ann.image_id)));
            }
            let values = match ann.keypoints.as_deref() {
                None | Some([]) => continue,
                Some(values) => values,
            };
            if values.len() != 3 * params.n_keypoints {
                return Err(Error::invalid(
                    what(),
                    format!(
                        "{} keypoint values, expected {} ({} keypoints x 3)",
                        values.len(),
                        3 * params.n_keypoints,
                        params.n_keypoints
                    ),
                ));
            }
            if let Some(v) = values.iter().find(|v| !v.is_finite()) {
                return Err(Error::invalid(what(), format!("non-finite keypoint value {v}")));
            }
            let keypoints: Vec<(usize, [f32; 2])> = values
                .chunks_exact(3)
                .enumerate()
                .filter(|(_, p)| p[2] as f32 > 1.0)
                .map(|(k, p)| (k, [p[0] as f32, p[1] as f32]))
                .collect();
            if keypoints.len() < MIN_LABELLED_KEYPOINTS {
                continue;
            }
            let scale = match ann.bbox {
                Some([_, _, w, h]) if w as f32 > 0.0 && h as f32 > 0.0 && w.is_finite() && h.is_finite() => {
                    [CPM_CROP_PX / f64::from(w as f32), CPM_CROP_PX / f64::from(h as f32)]
                }
                Some(b) => {
                    return Err(Error::invalid(what(), format!("bbox {b:?} needs a positive width and height")));
                }
                None => return Err(Error::invalid(what(), "no bbox, which the scaled metric divides by")),
            };
            instances.entry(ann.image_id).or_default().push(Instance { keypoints, scale });
        }

        Ok(Self {
            path: path.to_path_buf(),
            params: *params,
            image_ids,
            category_ids: dataset.categories.iter().map(|c| c.id).collect(),
            instances,
        })
    }

    /// The number of ground-truth keypoints a result set with a prediction on every image
    /// would score.
    pub fn n_scored_keypoints(&self) -> usize {
        self.instances.values().flatten().map(|i| i.keypoints.len()).sum()
    }

    /// Scores `results` as `MeanPixelError.accumulate` over every image, then `stats()`.
    /// A result on an image or category the ground truth lacks, with a keypoint array of the
    /// wrong length, or with a non-finite coordinate, is an error.
    pub fn evaluate(&self, results: &[CocoKeypointResult]) -> Result<PixelErrorStats> {
        self.score(results, "results")
    }

    fn score(&self, results: &[CocoKeypointResult], source: &str) -> Result<PixelErrorStats> {
        let predictions = self.predictions_by_image(results, source)?;
        let mut tally = Tally::default();
        for (image_id, instances) in &self.instances {
            match predictions.get(image_id) {
                Some(poses) => {
                    tally.images += 1;
                    for instance in instances {
                        tally.add_instance(instance, poses);
                    }
                }
                None => tally.images_without_predictions += 1,
            }
        }
        Ok(tally.stats())
    }

    /// The keypoint arrays of the scored category's results, per image, placeholders dropped.
    fn predictions_by_image<'a>(
        &self,
        results: &'a [CocoKeypointResult],
        source: &str,
    ) -> Result<BTreeMap<u64, Vec<&'a [f32]>>> {
        let n_values = 3 * self.params.n_keypoints;
        let gt = self.path.display();
        let mut by_image: BTreeMap<u64, Vec<&[f32]>> = BTreeMap::new();
        for (i, r) in results.iter().enumerate() {
            let what = || format!("result {i} (image_id {}, category_id {}) of {source}", r.image_id, r.category_id);
            if !self.image_ids.contains(&r.image_id) {
                return Err(Error::invalid(what(), format!("image {} is not in {gt}", r.image_id)));
            }
            if !self.category_ids.contains(&r.category_id) {
                return Err(Error::invalid(what(), format!("category {} is not in {gt}", r.category_id)));
            }
            if r.category_id != self.params.category_id {
                continue;
            }
            if r.keypoints.len() != n_values {
                return Err(Error::invalid(
                    what(),
                    format!(
                        "{} keypoint values, expected {n_values} ({} keypoints x 3)",
                        r.keypoints.len(),
                        self.params.n_keypoints
                    ),
                ));
            }
            if let Some(v) = r.keypoints.iter().find(|v| !v.is_finite()) {
                return Err(Error::invalid(what(), format!("non-finite keypoint value {v}")));
            }
            if r.keypoints.iter().all(|&v| v == 0.0) {
                // openpifpaf's COCO metric's stand-in for "no prediction on this image".
                continue;
            }
            by_image.entry(r.image_id).or_default().push(&r.keypoints);
        }
        Ok(by_image)
    }
}

/// The running sums of `MeanPixelError`'s four lists.
#[derive(Debug, Default)]
struct Tally {
    keypoints: usize,
    detected: usize,
    detected_scaled: usize,
    error_sum: f64,
    error_sum_scaled: f64,
    images: usize,
    images_without_predictions: usize,
}

impl Tally {
    /// Scores the keypoints of one ground-truth instance against the poses (non-empty,
    /// `3 * n` values each) of its image.
    fn add_instance(&mut self, instance: &Instance, poses: &[&[f32]]) {
        for &(k, [gx, gy]) in &instance.keypoints {
            let offset = |pose: &[f32]| [pose[3 * k] - gx, pose[3 * k + 1] - gy];
            let mut nearest: Option<(f32, [f32; 2])> = None;
            for pose in poses {
                let o = offset(pose);
                let d = norm_f32(o);
                // Strictly closer: the first of equally near predictions wins, as `np.argmin`.
                if nearest.is_none_or(|(best, _)| d < best) {
                    nearest = Some((d, o));
                }
            }
            let Some((d, nearest)) = nearest else { return };
            let d = f64::from(d);
            let sx = f64::from(nearest[0]) * instance.scale[0];
            let sy = f64::from(nearest[1]) * instance.scale[1];
            let d_scaled = (sx * sx + sy * sy).sqrt();

            self.keypoints += 1;
            if d < DETECTION_THRESHOLD_PX {
                self.detected += 1;
                self.error_sum += d;
            }
            if d_scaled < DETECTION_THRESHOLD_PX {
                self.detected_scaled += 1;
                // The reference averages the unscaled distance here.
                self.error_sum_scaled += d;
            }
        }
    }

    fn stats(&self) -> PixelErrorStats {
        PixelErrorStats {
            mean_pixel_error: mean(self.error_sum, self.detected),
            mean_pixel_error_scaled: mean(self.error_sum_scaled, self.detected_scaled),
            detection_rate: 100.0 * mean(self.detected as f64, self.keypoints),
            detection_rate_scaled: 100.0 * mean(self.detected_scaled as f64, self.keypoints),
            keypoints: self.keypoints,
            detected: self.detected,
            detected_scaled: self.detected_scaled,
            images: self.images,
            images_without_predictions: self.images_without_predictions,
        }
    }
}

/// `sqrt(x² + y²)` in `f32`, as `np.linalg.norm` of a `float32` row.
fn norm_f32([x, y]: [f32; 2]) -> f32 {
    (x * x + y * y).sqrt()
}

/// `sum / n`, `0.0` for nothing (the reference's `average(empty_value=0.0)`).
fn mean(sum: f64, n: usize) -> f64 {
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// Scores `results` against the COCO annotation file `ground_truth` (see
/// [`PixelErrorEvaluator::evaluate`]).
pub fn evaluate_pixel_error(
    ground_truth: &Path,
    results: &[CocoKeypointResult],
    params: &PixelErrorParams,
) -> Result<PixelErrorStats> {
    PixelErrorEvaluator::new(ground_truth, params)?.evaluate(results)
}

/// [`evaluate_pixel_error`] with the results read from a COCO results file; errors in a
/// result name that file.
pub fn evaluate_pixel_error_file(
    ground_truth: &Path,
    results: &Path,
    params: &PixelErrorParams,
) -> Result<PixelErrorStats> {
    let evaluator = PixelErrorEvaluator::new(ground_truth, params)?;
    evaluator.score(&read_results(results)?, &results.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file `name` in a fresh temp dir, unique to this call (tests run in parallel) and
    /// removed when the returned guard drops.
    fn scratch(name: &str, contents: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::Builder::new().prefix(&format!("pifpaf-apollo-{name}-")).tempdir().unwrap();
        let path = dir.path().join(name);
        std::fs::write(&path, contents).unwrap();
        (dir, path)
    }

    /// One image with one 4-keypoint car (box 184 x 92, so the crop scale is 2 in x and 4 in
    /// y) and a crowd region without keypoints.
    const GT: &str = r#"{
        "images": [{"id": 1, "width": 400, "height": 300, "file_name": "a.jpg"},
                   {"id": 2, "width": 400, "height": 300, "file_name": "b.jpg"}],
        "annotations": [
            {"id": 10, "image_id": 1, "category_id": 1, "iscrowd": 0, "bbox": [0, 0, 184, 92],
             "area": 16928, "num_keypoints": 4,
             "keypoints": [100, 100, 2, 200, 100, 2, 200, 200, 2, 100, 200, 2]},
            {"id": 11, "image_id": 1, "category_id": 1, "iscrowd": 1, "bbox": [0, 0, 10, 10],
             "area": 100, "num_keypoints": 0, "keypoints": [], "segmentation": []}
        ],
        "categories": [{"id": 1, "name": "car", "keypoints": ["a", "b", "c", "d"]},
                       {"id": 2, "name": "other"}]
    }"#;

    fn params() -> PixelErrorParams {
        PixelErrorParams { category_id: 1, n_keypoints: 4 }
    }

    fn pose(image_id: u64, xy: [[f32; 2]; 4]) -> CocoKeypointResult {
        CocoKeypointResult {
            image_id,
            category_id: 1,
            keypoints: xy.iter().flat_map(|&[x, y]| [x, y, 0.5]).collect(),
            score: 0.5,
            bbox: None,
        }
    }

    fn evaluator() -> PixelErrorEvaluator {
        let (_gt_dir, gt) = scratch("gt.json", GT);
        PixelErrorEvaluator::new(&gt, &params()).unwrap()
    }

    #[test]
    fn threshold_is_strict_and_the_scaled_mean_is_of_unscaled_distances() {
        // Offsets 3 (x), 9.99 (x), 10 (x) and 2 (y): scaled 6, 19.98, 20 and 8.
        let p = pose(1, [[103.0, 100.0], [209.99, 100.0], [210.0, 200.0], [100.0, 202.0]]);
        let stats = evaluator().evaluate(&[p]).unwrap();
        assert_eq!((stats.keypoints, stats.detected, stats.detected_scaled), (4, 3, 2));
        let d = f64::from(209.99_f32 - 200.0);
        assert!((stats.mean_pixel_error - (3.0 + d + 2.0) / 3.0).abs() < 1e-12, "{stats:?}");
        assert_eq!(stats.mean_pixel_error_scaled, 2.5);
        assert_eq!(stats.detection_rate, 75.0);
        assert_eq!(stats.detection_rate_scaled, 50.0);
    }

    #[test]
    fn each_keypoint_takes_its_nearest_prediction_of_any_pose() {
        let far = pose(1, [[150.0, 150.0]; 4]);
        let near = pose(1, [[101.0, 100.0], [150.0, 150.0], [201.0, 200.0], [150.0, 150.0]]);
        let other = pose(1, [[150.0, 150.0], [200.0, 101.0], [150.0, 150.0], [100.0, 201.0]]);
        let stats = evaluator().evaluate(&[far, near, other]).unwrap();
        assert_eq!((stats.detected, stats.mean_pixel_error), (4, 1.0));
    }

    #[test]
    fn images_without_predictions_do_not_count() {
        let stats = evaluator().evaluate(&[]).unwrap();
        assert_eq!(stats.stats(), [0.0; 4]);
        assert_eq!((stats.keypoints, stats.images, stats.images_without_predictions), (0, 0, 1));
        // openpifpaf's placeholder for an empty image is not a prediction.
        let placeholder = CocoKeypointResult { keypoints: vec![0.0; 12], ..pose(1, [[0.0; 2]; 4]) };
        assert_eq!(evaluator().evaluate(&[placeholder]).unwrap(), stats);
        // A pose on the image without ground truth changes nothing either.
        assert_eq!(evaluator().evaluate(&[pose(2, [[100.0, 100.0]; 4])]).unwrap(), stats);
    }

    #[test]
    fn other_categories_are_ignored() {
        let mut p = pose(1, [[100.0, 100.0]; 4]);
        p.category_id = 2;
        p.keypoints.truncate(3);
        assert_eq!(evaluator().evaluate(&[p]).unwrap().keypoints, 0);
    }

    #[test]
    fn three_labelled_keypoints_are_too_few_and_v1_is_not_labelled() {
        let gt = GT.replace("100, 200, 2]", "100, 200, 1]");
        let (_gt_dir, gt_file) = scratch("gt-v1.json", &gt);
        let evaluator = PixelErrorEvaluator::new(&gt_file, &params()).unwrap();
        assert_eq!(evaluator.n_scored_keypoints(), 0);
        assert_eq!(evaluator.evaluate(&[pose(1, [[100.0, 100.0]; 4])]).unwrap().keypoints, 0);
    }

    #[test]
    fn bad_results_name_the_result_and_the_file() {
        let (_gt_dir, gt) = scratch("gt-bad-results.json", GT);
        let evaluator = PixelErrorEvaluator::new(&gt, &params()).unwrap();
        type Corrupt = fn(&mut CocoKeypointResult);
        let cases: [(&str, Corrupt); 4] = [
            ("image 3 is not in", |r| r.image_id = 3),
            ("category 5 is not in", |r| r.category_id = 5),
            ("11 keypoint values, expected 12", |r| {
                r.keypoints.pop();
            }),
            ("non-finite keypoint value NaN", |r| r.keypoints[1] = f32::NAN),
        ];
        for (message, corrupt) in cases {
            let mut bad = pose(1, [[100.0, 100.0]; 4]);
            corrupt(&mut bad);
            let err = evaluator.evaluate(&[pose(1, [[1.0, 1.0]; 4]), bad.clone()]).unwrap_err();
            let text = err.to_string();
            assert!(matches!(err, Error::Invalid { .. }) && text.contains(message), "{text} should say {message:?}");
            assert!(text.contains("result 1"), "{text}");

            let (_file_dir, file) =
                scratch("bad-results.json", &serde_json::to_string(&[bad]).unwrap().replace("null", "NaN"));
            let text = match evaluate_pixel_error_file(&gt, &file, &params()) {
                Err(e) => e.to_string(),
                Ok(s) => panic!("{s:?}"),
            };
            assert!(text.contains(&file.display().to_string()), "{text}");
        }
    }

    #[test]
    fn bad_ground_truth_names_the_file() {
        let cases = [
            (GT.replace("\"bbox\": [0, 0, 184, 92],", ""), "no bbox"),
            (GT.replace("[0, 0, 184, 92]", "[0, 0, 0, 92]"), "positive width"),
            (GT.replace("100, 200, 2]", "100, 200]"), "11 keypoint values, expected 12"),
            (
                GT.replace(
                    "\"image_id\": 1, \"category_id\": 1, \"iscrowd\": 0",
                    "\"image_id\": 9, \"category_id\": 1",
                ),
                "image 9",
            ),
            (GT[..GT.len() / 2].to_string(), "malformed JSON"),
        ];
        for (i, (gt, message)) in cases.iter().enumerate() {
            let (_path_dir, path) = scratch(&format!("gt-bad-{i}.json"), gt);
            let text = PixelErrorEvaluator::new(&path, &params()).unwrap_err().to_string();
            assert!(text.contains(message) && text.contains(&path.display().to_string()), "{text}");
        }
        let wrong_count = PixelErrorParams { n_keypoints: 24, ..params() };
        let (gt_dir, gt) = scratch("gt-24.json", GT);
        let text = PixelErrorEvaluator::new(&gt, &wrong_count).unwrap_err().to_string();
        assert!(text.contains("which has 4 keypoints"), "{text}");
        let missing = gt_dir.path().join("no-such-file.json");
        assert!(matches!(PixelErrorEvaluator::new(&missing, &params()), Err(Error::Io { .. })));
    }

    #[test]
    fn printout_reads_like_openpifpaf() {
        let stats = PixelErrorStats {
            mean_pixel_error: 2.5,
            mean_pixel_error_scaled: 1.0 / 3.0,
            detection_rate: 75.0,
            detection_rate_scaled: 50.0,
            keypoints: 4,
            detected: 3,
            detected_scaled: 2,
            images: 1,
            images_without_predictions: 0,
        };
        assert_eq!(
            stats.to_string(),
            "Final Results: \nMean Pixel Error [scaled] : 2.500000 [0.333333] \n\
             Detection Rate [scaled]: 75.000000 [50.000000]"
        );
        assert_eq!(stats.to_json()["text_labels"][3], "Detection Rate Scaled[%]");
        assert_eq!(stats.to_json()["stats"][2], 75.0);
    }
}
