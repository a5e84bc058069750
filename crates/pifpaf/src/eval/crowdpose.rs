//! CrowdPose keypoint evaluation: the nine numbers of xtcocotools'
//! `COCOeval(gt, dt, 'keypoints_crowd', sigmas, use_area=False)`, which reproduces the
//! `crowdposetools` released with CrowdPose (Li et al., "CrowdPose: Efficient Crowded Scenes
//! Pose Estimation and a New Benchmark", CVPR 2019): AP, AP50, AP75, AR, AR50, AR75 over
//! every image, and AP on the easy, medium and hard images.
//!
//! It is the COCO evaluation of [`super`] (hotcoco, maxDets 20) with the released code's rules:
//!
//! * a ground truth is ignored when it is a crowd or its `num_keypoints` field is 0 — the
//!   field, which CrowdPose fills with the number of `v == 2` keypoints, so a person whose
//!   keypoints are all `v == 1` is ignored;
//! * its area, for the OKS scale and the area ranges, is `0.53 * w * h` of its box, whatever
//!   `area` the file gives;
//! * detections none of whose keypoints has a confidence above 0 are dropped before matching;
//! * the images are split by their `crowdIndex` into easy (`< 0.2`), medium (`< 0.8`) and hard
//!   (the rest), each group is evaluated on its own, and its AP is the plain mean of the whole
//!   precision array at area "all" — `-1` entries included — rounded to 4 decimals as numpy
//!   rounds; a group without images gives `-1`.
//!
//! The paper's text puts the easy/medium boundary at a crowd index of 0.1 (as openpifpaf's
//! `--crowdpose-index` filter does), but the released code, and so every published number,
//! splits at 0.2 and 0.8 and scales OKS by the 0.53 box area; this module matches the code.
//!
//! With an image selection, each group is intersected with it (xtcocotools' groups always
//! span the whole file). The released sigmas are written `[.79, …, 1.07, …] / 10`, which is
//! one bit off `0.107`; [`KeypointEvalParams::crowdpose`] uses the decimal table of
//! pifpaf's metadata, and the fixture checks the two give the same numbers.

use std::collections::HashMap;
use std::fmt;
use std::path::Path;
use std::sync::Arc;

use hotcoco::{Annotation, COCO, Dataset};
use serde::{Deserialize, Serialize};

use super::{KeypointEvalParams, KeypointEvaluator, MAX_DETS, read_dataset, read_results};
use crate::annotation::CocoKeypointResult;
use crate::{Error, Result};

/// The box-area factor the released code uses for a person's area (`use_area=False`).
const AREA_FACTOR: f64 = 0.53;

/// The released code's `crowdIndex` boundaries: easy below the first, hard from the second.
const EASY_BELOW: f64 = 0.2;
const HARD_FROM: f64 = 0.8;

/// The nine numbers of xtcocotools' `summarize()` for `keypoints_crowd`, in `stats` order.
///
/// All are at maxDets 20 and area "all"; a `-1.0` is "not computed" (no ground truth that
/// counts, or, for a group, no image in it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CrowdPoseStats {
    /// AP, AP50, AP75, AR, AR50, AR75, APeasy, APmedium, APhard (see [`Self::NAMES`]).
    pub stats: [f64; 9],
}

impl CrowdPoseStats {
    /// The names of [`Self::stats`].
    pub const NAMES: [&'static str; 9] = ["AP", "AP50", "AP75", "AR", "AR50", "AR75", "APeasy", "APmedium", "APhard"];

    /// The stat called `name` (one of [`Self::NAMES`]).
    pub fn get(&self, name: &str) -> Option<f64> {
        Self::NAMES.iter().position(|&n| n == name).map(|i| self.stats[i])
    }

    /// AP at OKS 0.50:0.95, the headline number.
    pub fn ap(&self) -> f64 {
        self.stats[0]
    }
}

/// How each stat is labelled in the summary: AP or AR, OKS threshold, then `area=` for the
/// six over all images or `type=` for the three groups.
const SUMMARY_ROWS: [(bool, &str, &str); 9] = [
    (true, "0.50:0.95", "area=   all"),
    (true, "0.50", "area=   all"),
    (true, "0.75", "area=   all"),
    (false, "0.50:0.95", "area=   all"),
    (false, "0.50", "area=   all"),
    (false, "0.75", "area=   all"),
    (true, "0.50:0.95", "type=  easy"),
    (true, "0.50:0.95", "type=medium"),
    (true, "0.50:0.95", "type=  hard"),
];

impl fmt::Display for CrowdPoseStats {
    /// xtcocotools' summary lines, e.g.
    /// ` Average Precision  (AP) @[ IoU=0.50:0.95 | area=   all | maxDets= 20 ] =  0.594` (its
    /// six `area` lines print with Python's `{: 0.3f}`, a space before a non-negative value;
    /// the three `type` lines with `{:0.3f}`).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, (&(ap, iou, label), value)) in SUMMARY_ROWS.iter().zip(self.stats).enumerate() {
            let (title, kind) = if ap { ("Average Precision", "(AP)") } else { ("Average Recall", "(AR)") };
            let sign = if i < 6 && !value.is_sign_negative() { " " } else { "" };
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, " {title:<18} {kind} @[ IoU={iou:<9} | {label} | maxDets={MAX_DETS:>3} ] = {sign}{value:0.3}")?;
        }
        Ok(())
    }
}

impl KeypointEvalParams {
    /// CrowdPose persons (category 1) on every image, with CrowdPose's 14 sigmas.
    pub fn crowdpose() -> Self {
        Self::default().with_f32_sigmas(crate::metadata::Dataset::CROWDPOSE.pose().sigmas)
    }
}

/// A loaded, checked CrowdPose ground truth, ready to score any number of result sets.
pub struct CrowdPoseEvaluator {
    coco: KeypointEvaluator,
    /// The selected images of each group, easy, medium, hard, sorted.
    groups: [Vec<u64>; 3],
}

impl CrowdPoseEvaluator {
    /// Reads the CrowdPose annotation file `ground_truth` and checks it as
    /// [`KeypointEvaluator::new`] does; besides, every image must have a numeric `crowdIndex`
    /// and every annotation of the category a `num_keypoints` and a `bbox` (xtcocotools fails
    /// on a file without them).
    pub fn new(ground_truth: &Path, params: &KeypointEvalParams) -> Result<Self> {
        let mut dataset = read_dataset(ground_truth)?;
        let group_of = crowd_groups(ground_truth, &dataset)?;
        set_box_areas(ground_truth, &mut dataset, params.category_id)?;
        let coco = KeypointEvaluator::from_dataset(ground_truth, dataset, params)?;
        let mut groups: [Vec<u64>; 3] = Default::default();
        for &id in coco.image_ids() {
            groups[group_of[&id]].push(id);
        }
        Ok(Self { coco, groups })
    }

    /// The OKS sigmas in use.
    pub fn sigmas(&self) -> &[f64] {
        self.coco.sigmas()
    }

    /// The selected images in the easy, medium and hard groups, each sorted.
    pub fn groups(&self) -> &[Vec<u64>; 3] {
        &self.groups
    }

    /// Scores `results` as xtcocotools' `loadRes` -> `evaluate` -> `accumulate` ->
    /// `summarize` does for `keypoints_crowd`. The results are checked as in
    /// [`KeypointEvaluator::evaluate`]; an empty list is scored (as xtcocotools does), not
    /// taken for zeros.
    pub fn evaluate(&self, results: &[CocoKeypointResult]) -> Result<CrowdPoseStats> {
        let mut detections = self.coco.detections(results)?;
        detections.retain(has_positive_confidence);
        let dt = self.coco.load_detections(detections)?;

        let all = self.coco.stats(&dt)?.stats;
        let mut stats = [all[0], all[1], all[2], all[5], all[6], all[7], 0.0, 0.0, 0.0];
        for (stat, group) in stats[6..].iter_mut().zip(&self.groups) {
            *stat = self.group_ap(&dt, group)?;
        }
        Ok(CrowdPoseStats { stats })
    }

    /// xtcocotools' `get_type_result` for one group: `round(np.mean(precision[:, :, :, 0, :]), 4)`
    /// after evaluating the group's images alone.
    fn group_ap(&self, dt: &Arc<COCO>, image_ids: &[u64]) -> Result<f64> {
        if image_ids.is_empty() {
            return Ok(-1.0);
        }
        let ev = self.coco.accumulate(dt, image_ids)?;
        let acc = ev.accumulated().ok_or_else(|| Error::Eval("hotcoco accumulated nothing".into()))?;
        let area = ev.params.all_area_idx();
        let s = acc.shape;
        let mut sum = 0.0;
        for t in 0..s.t {
            for r in 0..s.r {
                for k in 0..s.k {
                    for m in 0..s.m {
                        sum += acc.precision[acc.precision_idx(t, r, k, area, m)];
                    }
                }
            }
        }
        // numpy sums pairwise, this in order: the mean can differ in its last bit, which moves
        // the rounded value only for a mean within that bit of a rounding boundary.
        Ok(crate::numpy::around(sum / (s.t * s.r * s.k * s.m) as f64, 4))
    }
}

/// Scores `results` against the CrowdPose annotation file `ground_truth`; see
/// [`CrowdPoseEvaluator::evaluate`].
pub fn evaluate_crowdpose(
    ground_truth: &Path,
    results: &[CocoKeypointResult],
    params: &KeypointEvalParams,
) -> Result<CrowdPoseStats> {
    CrowdPoseEvaluator::new(ground_truth, params)?.evaluate(results)
}

/// [`evaluate_crowdpose`] with the results read from a COCO results file.
pub fn evaluate_crowdpose_file(
    ground_truth: &Path,
    results: &Path,
    params: &KeypointEvalParams,
) -> Result<CrowdPoseStats> {
    evaluate_crowdpose(ground_truth, &read_results(results)?, params)
}

/// The group (0 easy, 1 medium, 2 hard) of every image of `dataset`, by its `crowdIndex`.
fn crowd_groups(path: &Path, dataset: &Dataset) -> Result<HashMap<u64, usize>> {
    let mut groups = HashMap::with_capacity(dataset.images.len());
    for image in &dataset.images {
        let what = || format!("image {} of {}", image.id, path.display());
        let index = match image.extra.get("crowdIndex") {
            None => return Err(Error::invalid(what(), "no crowdIndex (CrowdPose gives every image one)")),
            Some(v) => v.as_f64().ok_or_else(|| Error::invalid(what(), format!("crowdIndex {v} is not a number")))?,
        };
        let group = if index < EASY_BELOW {
            0
        } else if index < HARD_FROM {
            1
        } else {
            2
        };
        groups.insert(image.id, group);
    }
    Ok(groups)
}

/// Sets every area to `0.53 * w * h` of its box, after checking that each annotation of
/// `category_id` has a box and a `num_keypoints`.
fn set_box_areas(path: &Path, dataset: &mut Dataset, category_id: u64) -> Result<()> {
    for ann in &mut dataset.annotations {
        let what = || format!("annotation {} of {}", ann.id, path.display());
        if ann.category_id == category_id {
            if ann.num_keypoints.is_none() {
                return Err(Error::invalid(what(), "no num_keypoints (CrowdPose's ignore rule reads it)"));
            }
            if ann.bbox.is_none() {
                return Err(Error::invalid(what(), "no bbox (CrowdPose's areas are 0.53 of the box)"));
            }
        }
        if let Some([_, _, w, h]) = ann.bbox {
            ann.area = Some(w * h * AREA_FACTOR);
        }
    }
    Ok(())
}

/// Whether xtcocotools keeps the detection: some keypoint has a confidence above 0.
pub(super) fn has_positive_confidence(detection: &Annotation) -> bool {
    detection.keypoints.as_ref().is_some_and(|k| k.chunks_exact(3).any(|p| p[2] > 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three images, one per group, each with one person: image 1 (easy) is scored, image 2
    /// (medium) has only a crowd, image 3 (hard) has a person whose keypoints are all
    /// `v == 1`, so `num_keypoints` is 0.
    const GT: &str = r#"{
        "images": [
            {"id": 1, "width": 100, "height": 100, "crowdIndex": 0.1},
            {"id": 2, "width": 100, "height": 100, "crowdIndex": 0.2},
            {"id": 3, "width": 100, "height": 100, "crowdIndex": 0.8}],
        "annotations": [
            {"id": 1, "image_id": 1, "category_id": 1, "iscrowd": 0, "bbox": [0, 0, 50, 100],
             "num_keypoints": 2, "keypoints": [10, 10, 2, 20, 20, 2]},
            {"id": 2, "image_id": 2, "category_id": 1, "iscrowd": 1, "bbox": [0, 0, 50, 100],
             "num_keypoints": 2, "keypoints": [10, 10, 2, 20, 20, 2]},
            {"id": 3, "image_id": 3, "category_id": 1, "iscrowd": 0, "bbox": [0, 0, 50, 100],
             "num_keypoints": 0, "keypoints": [10, 10, 1, 20, 20, 1]}],
        "categories": [{"id": 1, "name": "person", "keypoints": ["a", "b"]}]
    }"#;

    /// A file `name` in a fresh temp dir, removed when the returned guard drops.
    fn scratch(name: &str, contents: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::Builder::new().prefix(&format!("pifpaf-crowdpose-{name}-")).tempdir().unwrap();
        let path = dir.path().join(name);
        std::fs::write(&path, contents).unwrap();
        (dir, path)
    }

    fn params() -> KeypointEvalParams {
        KeypointEvalParams { sigmas: Some(vec![0.1, 0.1]), ..KeypointEvalParams::default() }
    }

    /// Precision is `tp / (tp + fp + ε)`, so a perfect score is 1 - 2⁻⁵² or so, not 1.
    fn assert_close(got: &CrowdPoseStats, want: [f64; 9]) {
        for ((g, w), name) in got.stats.iter().zip(want).zip(CrowdPoseStats::NAMES) {
            assert!((g - w).abs() < 1e-12, "{name} = {g}, expected {w}");
        }
    }

    fn on(image_id: u64, dx: f32, confidence: f32) -> CocoKeypointResult {
        CocoKeypointResult {
            image_id,
            category_id: 1,
            keypoints: vec![10.0 + dx, 10.0, confidence, 20.0 + dx, 20.0, confidence],
            score: 0.9,
            bbox: None,
        }
    }

    #[test]
    fn groups_split_at_the_released_boundaries() {
        let (_gt_dir, gt) = scratch("groups.json", GT);
        let evaluator = CrowdPoseEvaluator::new(&gt, &params()).unwrap();
        assert_eq!(evaluator.groups(), &[vec![1], vec![2], vec![3]]);
    }

    /// A perfect pose on the easy image; the medium and hard groups have images but no
    /// ground truth that counts, so -1, as is a group without images.
    #[test]
    fn groups_without_scored_ground_truth_or_images_give_minus_one() {
        let (_gt_dir, gt) = scratch("minus-one.json", GT);
        let results = [on(1, 0.0, 1.0), on(3, 0.0, 1.0)];
        let stats = evaluate_crowdpose(&gt, &results, &params()).unwrap();
        assert_close(&stats, [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1.0, -1.0]);

        let params = KeypointEvalParams { image_ids: Some(vec![2, 3]), ..params() };
        let evaluator = CrowdPoseEvaluator::new(&gt, &params).unwrap();
        assert!(evaluator.groups()[0].is_empty());
        let stats = evaluator.evaluate(&results).unwrap();
        assert_eq!(stats.stats, [-1.0; 9]);
    }

    /// A pose with no positive confidence is dropped, so the perfect match does not count.
    #[test]
    fn poses_without_positive_confidence_are_dropped() {
        let (_gt_dir, gt) = scratch("zero-confidence.json", GT);
        let stats = evaluate_crowdpose(&gt, &[on(1, 0.0, 0.0)], &params()).unwrap();
        assert_eq!(stats.get("AP"), Some(0.0));
        assert_eq!(stats.get("APeasy"), Some(0.0));
        let mut kept = on(1, 0.0, 0.0);
        kept.keypoints[5] = 0.1;
        let stats = evaluate_crowdpose(&gt, &[kept], &params()).unwrap();
        assert_close(&stats, [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -1.0, -1.0]);
    }

    /// OKS = exp(-d² / (2 · 0.53 · w · h · (2σ)²)) with w · h = 5000, σ = 0.1: d = 13 gives
    /// exp(-169 / 212) = 0.45, no match (the plain box area would give 0.66, COCO's `area`
    /// field, 1e9 here, 1.0); d = 8 gives exp(-64 / 212) = 0.74, a match at OKS 0.50 to 0.70,
    /// so AP = 0.5 (the plain box area: 0.85, AP = 0.8).
    #[test]
    fn the_area_is_053_of_the_box() {
        let (_gt_dir, gt) =
            scratch("area.json", &GT.replace(r#""iscrowd": 0, "bbox""#, r#""iscrowd": 0, "area": 1e9, "bbox""#));
        let stats = evaluate_crowdpose(&gt, &[on(1, 13.0, 1.0)], &params()).unwrap();
        assert_eq!(stats.ap(), 0.0);
        let stats = evaluate_crowdpose(&gt, &[on(1, 8.0, 1.0)], &params()).unwrap();
        assert_close(&stats, [0.5, 1.0, 0.0, 0.5, 1.0, 0.0, 0.5, -1.0, -1.0]);
    }

    #[test]
    fn a_missing_crowd_index_names_the_file_and_image() {
        let (_gt_dir, gt) = scratch("no-index.json", &GT.replace(r#", "crowdIndex": 0.2"#, ""));
        let err = CrowdPoseEvaluator::new(&gt, &params()).err().unwrap();
        let message = err.to_string();
        assert!(matches!(err, Error::Invalid { .. }), "{err}");
        assert!(message.contains("image 2 of") && message.contains("no-index.json"), "{message}");
        assert!(message.contains("crowdIndex"), "{message}");

        let (_gt_dir, gt) = scratch("text-index.json", &GT.replace(r#""crowdIndex": 0.2"#, r#""crowdIndex": "high""#));
        let err = CrowdPoseEvaluator::new(&gt, &params()).err().unwrap();
        assert!(err.to_string().contains("is not a number"), "{err}");
    }

    #[test]
    fn annotations_need_num_keypoints_and_a_box() {
        let (_gt_dir, gt) = scratch("no-count.json", &GT.replace(r#""num_keypoints": 0, "#, ""));
        let err = CrowdPoseEvaluator::new(&gt, &params()).err().unwrap();
        assert!(err.to_string().contains("annotation 3 of") && err.to_string().contains("num_keypoints"), "{err}");
        let (_gt_dir, gt) = scratch("no-box.json", &GT.replacen(r#""bbox": [0, 0, 50, 100],"#, "", 1));
        let err = CrowdPoseEvaluator::new(&gt, &params()).err().unwrap();
        assert!(err.to_string().contains("annotation 1 of") && err.to_string().contains("bbox"), "{err}");
    }

    #[test]
    fn rounding_is_numpys() {
        assert_eq!(crate::numpy::around(0.34435, 4), 0.3444);
        assert_eq!(crate::numpy::around(0.000_05, 4), 0.0);
        assert_eq!(crate::numpy::around(-1.0, 4), -1.0);
        assert_eq!(crate::numpy::around(0.123_449_999, 4), 0.1234);
        // Python's own `round` gives 0.3443, 0.0003 and 0.1235 for these.
        assert_eq!(crate::numpy::around(0.000_25, 4), 0.0002);
        assert_eq!(crate::numpy::around(0.12345, 4), 0.1234);
    }

    #[test]
    fn summary_lines_read_like_xtcocotools() {
        let stats = CrowdPoseStats { stats: [0.3071, 0.592, 0.266, 0.4733, 0.75, -1.0, 0.3444, 0.3211, -1.0] };
        let text = stats.to_string();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 9);
        assert_eq!(lines[0], " Average Precision  (AP) @[ IoU=0.50:0.95 | area=   all | maxDets= 20 ] =  0.307");
        assert_eq!(lines[4], " Average Recall     (AR) @[ IoU=0.50      | area=   all | maxDets= 20 ] =  0.750");
        assert_eq!(lines[5], " Average Recall     (AR) @[ IoU=0.75      | area=   all | maxDets= 20 ] = -1.000");
        assert_eq!(lines[6], " Average Precision  (AP) @[ IoU=0.50:0.95 | type=  easy | maxDets= 20 ] = 0.344");
        assert_eq!(lines[7], " Average Precision  (AP) @[ IoU=0.50:0.95 | type=medium | maxDets= 20 ] = 0.321");
        assert_eq!(lines[8], " Average Precision  (AP) @[ IoU=0.50:0.95 | type=  hard | maxDets= 20 ] = -1.000");
        assert_eq!(stats.get("APmedium"), Some(0.3211));
        assert_eq!(stats.get("APm"), None);
    }
}
