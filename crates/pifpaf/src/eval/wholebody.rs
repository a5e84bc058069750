//! COCO-WholeBody keypoint evaluation, as openpifpaf's `WholebodyMetric` reports it: the ten
//! numbers of xtcocotools' `COCOeval(gt, dt, 'keypoints_wholebody', sigmas, use_area=True)`,
//! the COCO evaluation of [`super`] (hotcoco, maxDets 20) over all 133 keypoints with
//! COCO-WholeBody's sigmas.
//!
//! xtcocotools' rules for it (`cocoeval.py` of xtcocotools 1.14.3), where they differ from
//! pycocotools':
//!
//! * the ground truth (`coco_wholebody_val_v1.0.json`) keeps each person's body, feet, face and
//!   hands under five keys ([`wholebody::PARTS`]); they are joined into one 133-keypoint array
//!   in that order (a file that already holds the 133 under `keypoints`, openpifpaf's
//!   `*_pifpaf_style.json`, is read as it is);
//! * a ground truth is ignored when it is a crowd or none of its 133 keypoints is labelled
//!   (`v > 0`), whatever its `num_keypoints` (which counts the body only);
//! * results none of whose keypoints has a confidence above 0 are dropped before matching
//!   (openpifpaf's placeholder pose among them).
//!
//! Areas, OKS, maxDets 20 and the area ranges are pycocotools'. openpifpaf's metric scores every
//! image of the ground truth (it sets no `imgIds`): give no image selection to match it.
//! `reference/wholebody_eval_fixture.py` made the fixture that checks this.

use std::path::Path;

use serde_json::Value as Json;

use super::crowdpose::has_positive_confidence;
use super::{KeypointEvalParams, KeypointEvaluator, KeypointStats};
use crate::annotation::CocoKeypointResult;
use crate::metadata::wholebody;
use crate::{Error, Result};

/// The COCO-WholeBody evaluation of one ground-truth file.
pub struct WholebodyEvaluator {
    coco: KeypointEvaluator,
}

impl WholebodyEvaluator {
    /// Reads the COCO-WholeBody file `ground_truth`, its parts joined, and checks `params`
    /// against it as [`KeypointEvaluator::new`] does (the sigmas: COCO-WholeBody's 133).
    pub fn new(ground_truth: &Path, params: &KeypointEvalParams) -> Result<Self> {
        Ok(Self { coco: KeypointEvaluator::from_dataset(ground_truth, read_joined(ground_truth)?, params)? })
    }

    /// The images scored, sorted.
    pub fn image_ids(&self) -> &[u64] {
        self.coco.image_ids()
    }

    /// Scores `results` (133 keypoints each) as openpifpaf's `WholebodyMetric` reports them:
    /// xtcocotools' `keypoints_wholebody` evaluation. The results are checked as in
    /// [`KeypointEvaluator::evaluate`].
    pub fn evaluate(&self, results: &[CocoKeypointResult]) -> Result<KeypointStats> {
        let mut detections = self.coco.detections(results)?;
        detections.retain(has_positive_confidence);
        if detections.is_empty() {
            return Ok(KeypointStats::ZERO);
        }
        let dt = self.coco.load_detections(detections)?;
        self.coco.stats(&dt)
    }
}

/// Reads the COCO-WholeBody file `path` into hotcoco's dataset with every annotation's parts
/// joined under `keypoints`.
pub(crate) fn read_joined(path: &Path) -> Result<hotcoco::Dataset> {
    let bytes = crate::limits::read(path, crate::limits::MAX_JSON_BYTES)?;
    let mut json: Json = serde_json::from_slice(&bytes).map_err(|e| Error::json(path, e))?;
    if let Some(annotations) = json.get_mut("annotations").and_then(Json::as_array_mut) {
        for annotation in annotations.iter_mut().filter_map(Json::as_object_mut) {
            let body = annotation.get(wholebody::PARTS[0].0).and_then(Json::as_array).map_or(0, Vec::len);
            if body != 3 * wholebody::PARTS[0].1 {
                continue;
            }
            let mut joined: Vec<Json> = Vec::with_capacity(3 * wholebody::N_KEYPOINTS);
            for (key, n) in wholebody::PARTS {
                match annotation.get(key).and_then(Json::as_array) {
                    Some(values) if values.len() == 3 * n => joined.extend(values.iter().cloned()),
                    found => {
                        let id = annotation.get("id").cloned().unwrap_or(Json::Null);
                        let got = found.map_or("none".to_owned(), |v| v.len().to_string());
                        return Err(Error::invalid(
                            format!("{}: annotation {id}", path.display()),
                            format!("{key}: {got} values, expected {} ({n} keypoints x 3)", 3 * n),
                        ));
                    }
                }
            }
            // xtcocotools' ignore rule counts the labelled keypoints of all 133
            let labelled = joined.chunks_exact(3).filter(|k| k[2].as_f64().is_some_and(|v| v > 0.0)).count();
            annotation.insert("num_keypoints".to_owned(), labelled.into());
            annotation.insert(wholebody::PARTS[0].0.to_owned(), Json::Array(joined));
        }
    }
    // COCO-WholeBody's categories name the body's 17 keypoints only
    if let Some(categories) = json.get_mut("categories").and_then(Json::as_array_mut) {
        for category in categories.iter_mut().filter_map(Json::as_object_mut) {
            category.remove("keypoints");
        }
    }
    serde_json::from_value(json).map_err(|e| Error::json(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metadata::Dataset;

    /// openpifpaf's `WholebodyMetric` on `reference/fixtures/wholebody`: sixteen coco-mini images
    /// with synthetic feet, faces and hands, 36 noisy predictions (some people missed, some
    /// parts without confidence, false positives, one image without a prediction).
    #[test]
    fn wholebody_stats_match_openpifpafs_metric() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/wholebody");
        let results: Vec<CocoKeypointResult> =
            serde_json::from_slice(&std::fs::read(dir.join("predictions.json")).unwrap()).unwrap();
        let expected: Json = serde_json::from_slice(&std::fs::read(dir.join("stats.json")).unwrap()).unwrap();
        let params = KeypointEvalParams::default().with_f32_sigmas(Dataset::WHOLEBODY.pose().sigmas);
        let evaluator = WholebodyEvaluator::new(&dir.join("ground_truth.json"), &params).unwrap();
        let stats = evaluator.evaluate(&results).unwrap();
        let expected: Vec<f64> = expected["stats"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        for (i, (ours, theirs)) in stats.stats.iter().zip(&expected).enumerate() {
            assert!((ours - theirs).abs() < 1e-12, "stat {i}: ours {ours}, openpifpaf {theirs}");
        }
        // the placeholder openpifpaf adds for an image without poses changes nothing
        let mut with_placeholder = results.clone();
        with_placeholder.push(CocoKeypointResult {
            image_id: 165518,
            category_id: 1,
            keypoints: vec![0.0; 3 * 133],
            score: 0.001,
            bbox: None,
        });
        assert_eq!(evaluator.evaluate(&with_placeholder).unwrap(), stats);
    }

    #[test]
    fn a_part_of_the_wrong_length_names_the_annotation() {
        let tmp = tempfile::Builder::new().prefix("pifpaf-wholebody-").tempdir().unwrap();
        let dir = tmp.path();
        let path = dir.join("bad.json");
        let body: Vec<f32> = vec![1.0; 51];
        let text = serde_json::json!({
            "images": [{"id": 1, "file_name": "a.jpg", "width": 10, "height": 10}],
            "categories": [{"id": 1, "name": "person"}],
            "annotations": [{"id": 7, "image_id": 1, "category_id": 1, "bbox": [0, 0, 5, 5], "area": 25,
                "iscrowd": 0, "keypoints": body, "foot_kpts": [1, 2, 2]}],
        });
        std::fs::write(&path, text.to_string()).unwrap();
        let err = WholebodyEvaluator::new(&path, &KeypointEvalParams::default()).map(|_| ()).unwrap_err().to_string();
        assert!(err.contains("annotation 7") && err.contains("foot_kpts: 3 values"), "{err}");
    }
}
