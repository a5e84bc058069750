//! COCO keypoint evaluation: the ten AP/AR numbers of pycocotools'
//! `COCOeval(gt, dt, iouType='keypoints')` at `maxDets = 20`, computed by the `hotcoco` crate
//! (a port of `pycocotools/cocoeval.py` that reproduces its numbers bit for bit).
//!
//! This module validates the inputs pycocotools would crash on or silently mis-score (unknown
//! image ids, keypoint arrays of the wrong length, non-finite values), builds the hotcoco
//! datasets, and reads back the summary. The OKS matching itself is hotcoco's.
//! [`crowdpose`] scores CrowdPose's way (xtcocotools' `keypoints_crowd`) on the same evaluator.
//!
//! ```no_run
//! use pifpaf::eval::{evaluate_keypoints_file, KeypointEvalParams};
//! # fn main() -> pifpaf::Result<()> {
//! let stats = evaluate_keypoints_file(
//!     "person_keypoints_val2017.json".as_ref(),
//!     "predictions.json".as_ref(),
//!     &KeypointEvalParams::default(),
//! )?;
//! println!("{stats}");
//! # Ok(())
//! # }
//! ```

pub mod apollo;
pub mod crowdpose;
mod metric;
pub mod posetrack;
pub mod wholebody;

pub use metric::{MetricEvaluator, MetricStats};

use std::collections::HashSet;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use hotcoco::{Annotation, COCO, COCOeval, Dataset, IouType, Params};
use serde::{Deserialize, Serialize};

use crate::annotation::CocoKeypointResult;
use crate::{Error, Result};

/// What to evaluate: the category, its OKS sigmas and the images.
#[derive(Debug, Clone, PartialEq)]
pub struct KeypointEvalParams {
    /// The category whose poses are scored (pycocotools' `params.catIds = [category_id]`).
    pub category_id: u64,
    /// One OKS sigma per keypoint (pycocotools' `params.kpt_oks_sigmas`); `None` for COCO's 17
    /// person sigmas. Needed for other skeletons (cars, animals): the keypoint arrays of
    /// the ground truth and the results must then hold `3 * sigmas.len()` values.
    pub sigmas: Option<Vec<f64>>,
    /// The images scored (pycocotools' `params.imgIds`, sorted and deduplicated as its
    /// `evaluate` does); `None` for every image of the ground truth.
    pub image_ids: Option<Vec<u64>>,
}

impl Default for KeypointEvalParams {
    /// COCO persons on every image, with COCO's sigmas.
    fn default() -> Self {
        Self { category_id: 1, sigmas: None, image_ids: None }
    }
}

impl KeypointEvalParams {
    /// Sets the sigmas from an `f32` table (a [`PoseMeta`](crate::metadata::PoseMeta)'s),
    /// widened through their shortest decimal form, so COCO's `0.026_f32` becomes the
    /// `0.026` of pycocotools rather than `0.0260000005`.
    pub fn with_f32_sigmas(mut self, sigmas: &[f32]) -> Self {
        self.sigmas = Some(sigmas.iter().map(|&s| decimal_f64(s)).collect());
        self
    }
}

/// The ten numbers of pycocotools' `COCOeval.summarize()` for keypoints, in `stats` order.
///
/// Areas are COCO's: medium 32² to 96², large above 96² (no small range for keypoints);
/// every number is at 20 detections per image. A `-1.0` is pycocotools' "not computed": no
/// ground truth in that area range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KeypointStats {
    /// AP, AP50, AP75, APm, APl, AR, AR50, AR75, ARm, ARl (see [`Self::NAMES`]).
    pub stats: [f64; 10],
}

/// How each stat is labelled in the summary: AP or AR, IoU (OKS) threshold, area.
const SUMMARY_ROWS: [(bool, &str, &str); 10] = [
    (true, "0.50:0.95", "all"),
    (true, "0.50", "all"),
    (true, "0.75", "all"),
    (true, "0.50:0.95", "medium"),
    (true, "0.50:0.95", "large"),
    (false, "0.50:0.95", "all"),
    (false, "0.50", "all"),
    (false, "0.75", "all"),
    (false, "0.50:0.95", "medium"),
    (false, "0.50:0.95", "large"),
];

/// pycocotools' `maxDets` for keypoints.
pub(crate) const MAX_DETS: usize = 20;

impl KeypointStats {
    /// The names of [`Self::stats`], as openpifpaf's `coco_stats_names`.
    pub const NAMES: [&'static str; 10] = ["AP", "AP50", "AP75", "APm", "APl", "AR", "AR50", "AR75", "ARm", "ARl"];

    /// All zeros: what openpifpaf reports when there are no predictions at all.
    pub const ZERO: Self = Self { stats: [0.0; 10] };

    /// The stat called `name` (one of [`Self::NAMES`]).
    pub fn get(&self, name: &str) -> Option<f64> {
        Self::NAMES.iter().position(|&n| n == name).map(|i| self.stats[i])
    }

    /// AP at OKS 0.50:0.95, the headline number.
    pub fn ap(&self) -> f64 {
        self.stats[0]
    }
}

impl fmt::Display for KeypointStats {
    /// pycocotools' summary lines, e.g.
    /// ` Average Precision  (AP) @[ IoU=0.50:0.95 | area=   all | maxDets= 20 ] = 0.594`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, (&(ap, iou, area), value)) in SUMMARY_ROWS.iter().zip(self.stats).enumerate() {
            let (title, kind) = if ap { ("Average Precision", "(AP)") } else { ("Average Recall", "(AR)") };
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, " {title:<18} {kind} @[ IoU={iou:<9} | area={area:>6} | maxDets={MAX_DETS:>3} ] = {value:0.3}")?;
        }
        Ok(())
    }
}

/// A loaded, checked ground truth, ready to score any number of result sets against (one
/// per training epoch, say) without reading the annotation file again.
pub struct KeypointEvaluator {
    path: PathBuf,
    gt: Arc<COCO>,
    category_id: u64,
    sigmas: Vec<f64>,
    image_ids: Vec<u64>,
}

impl KeypointEvaluator {
    /// Reads the COCO annotation file `ground_truth` and checks `params` against it: the
    /// category exists (and names as many keypoints as there are sigmas, when it names
    /// them), the sigmas are positive, every selected image exists, and every annotation of
    /// the category on those images has `3 * sigmas.len()` keypoint values.
    pub fn new(ground_truth: &Path, params: &KeypointEvalParams) -> Result<Self> {
        Self::from_dataset(ground_truth, read_dataset(ground_truth)?, params)
    }

    /// [`Self::new`] on a ground truth already read from `ground_truth` (and perhaps
    /// adjusted, as the CrowdPose evaluation does with the areas).
    pub(crate) fn from_dataset(ground_truth: &Path, mut dataset: Dataset, params: &KeypointEvalParams) -> Result<Self> {
        let name = ground_truth.display();
        let sigmas = params.sigmas.clone().unwrap_or_else(|| Params::new(IouType::Keypoints).kpt_oks_sigmas);
        if sigmas.is_empty() || sigmas.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(Error::invalid("OKS sigmas", format!("need positive values, got {sigmas:?}")));
        }
        let n_values = 3 * sigmas.len();
        // Converted datasets (openpifpaf's ApolloCar3D and Animal-Pose converters) write crowd
        // regions with `keypoints: []` and categories without keypoint names as `[]`:
        // pycocotools scores an empty keypoint list as it scores unlabelled keypoints (against
        // the box), so it becomes zeros; an empty name list names nothing.
        for annotation in &mut dataset.annotations {
            if annotation.keypoints.as_ref().is_some_and(Vec::is_empty) {
                annotation.keypoints = Some(vec![0.0; n_values]);
            }
        }
        for category in &mut dataset.categories {
            if category.keypoints.as_ref().is_some_and(Vec::is_empty) {
                category.keypoints = None;
            }
        }
        let gt = COCO::from_dataset(dataset);

        let category = gt.get_cat(params.category_id).ok_or_else(|| {
            Error::invalid("category_id", format!("{} is not a category of {name}", params.category_id))
        })?;
        if let Some(names) = category.keypoints.as_ref().filter(|n| n.len() != sigmas.len()) {
            return Err(Error::invalid(
                "OKS sigmas",
                format!(
                    "{} sigmas for category {} of {name}, which has {} keypoints",
                    sigmas.len(),
                    category.id,
                    names.len()
                ),
            ));
        }

        let mut image_ids = match &params.image_ids {
            None => gt.get_img_ids(&[], &[]),
            Some(ids) => ids.clone(),
        };
        image_ids.sort_unstable();
        image_ids.dedup();
        if image_ids.is_empty() {
            return Err(Error::invalid("image_ids", format!("no images to evaluate in {name}")));
        }
        if let Some(id) = image_ids.iter().find(|&&id| gt.get_img(id).is_none()) {
            return Err(Error::invalid("image_ids", format!("image {id} is not in {name}")));
        }

        let selected: HashSet<u64> = image_ids.iter().copied().collect();
        let bad = gt.dataset.annotations.iter().find(|a| {
            a.category_id == params.category_id
                && selected.contains(&a.image_id)
                && a.keypoints.as_ref().is_none_or(|k| k.len() != n_values)
        });
        if let Some(a) = bad {
            let got = a.keypoints.as_ref().map_or(0, Vec::len);
            return Err(Error::invalid(
                format!("annotation {} of {name}", a.id),
                format!("{got} keypoint values, expected {n_values} ({} keypoints x 3)", sigmas.len()),
            ));
        }

        Ok(Self {
            path: ground_truth.to_path_buf(),
            gt: Arc::new(gt),
            category_id: params.category_id,
            sigmas,
            image_ids,
        })
    }

    /// The OKS sigmas in use.
    pub fn sigmas(&self) -> &[f64] {
        &self.sigmas
    }

    /// The images scored, sorted.
    pub fn image_ids(&self) -> &[u64] {
        &self.image_ids
    }

    /// Scores `results` as pycocotools' `loadRes` -> `evaluate` -> `accumulate` ->
    /// `summarize` does. An empty `results` gives [`KeypointStats::ZERO`], as openpifpaf
    /// writes (pycocotools' `loadRes` fails on an empty list). Results of other known
    /// categories, and on ground-truth images outside the selection, are ignored, as in
    /// pycocotools; a result on an image or category the ground truth lacks is an error
    /// (pycocotools asserts "Results do not correspond to current coco set").
    pub fn evaluate(&self, results: &[CocoKeypointResult]) -> Result<KeypointStats> {
        if results.is_empty() {
            return Ok(KeypointStats::ZERO);
        }
        let dt = self.load_detections(self.detections(results)?)?;
        self.stats(&dt)
    }

    /// The checked `results` of the evaluated category as hotcoco detections, in order.
    pub(crate) fn detections(&self, results: &[CocoKeypointResult]) -> Result<Vec<Annotation>> {
        let mut anns = Vec::with_capacity(results.len());
        for (i, r) in results.iter().enumerate() {
            if let Some(ann) = self.checked_annotation(i, r)? {
                anns.push(ann);
            }
        }
        Ok(anns)
    }

    /// pycocotools' `loadRes` of `detections` (from [`Self::detections`]).
    pub(crate) fn load_detections(&self, detections: Vec<Annotation>) -> Result<Arc<COCO>> {
        Ok(Arc::new(self.gt.load_res_anns(detections).map_err(|e| self.hotcoco_error(e))?))
    }

    /// pycocotools' `evaluate()` and `accumulate()` of `dt` on `image_ids` (sorted, all in
    /// the ground truth).
    pub(crate) fn accumulate(&self, dt: &Arc<COCO>, image_ids: &[u64]) -> Result<COCOeval> {
        let mut ev = COCOeval::new(Arc::clone(&self.gt), Arc::clone(dt), IouType::Keypoints);
        ev.params.cat_ids = vec![self.category_id];
        ev.params.img_ids = image_ids.to_vec();
        ev.params.kpt_oks_sigmas = self.sigmas.clone();
        ev.params.max_dets = vec![MAX_DETS];
        ev.evaluate().map_err(|e| self.hotcoco_error(e))?;
        ev.accumulate();
        Ok(ev)
    }

    /// The ten stats of `dt` on the selected images.
    pub(crate) fn stats(&self, dt: &Arc<COCO>) -> Result<KeypointStats> {
        let mut ev = self.accumulate(dt, &self.image_ids)?;
        // Computes the stats without printing them, unlike `summarize()`.
        let _lines = ev.summarize_lines();
        let stats = ev.stats().unwrap_or_default();
        let stats: [f64; 10] = stats.try_into().map_err(|_| {
            Error::Eval(format!(
                "{}: hotcoco returned {} keypoint stats, expected 10",
                self.path.display(),
                stats.len()
            ))
        })?;
        Ok(KeypointStats { stats })
    }

    fn hotcoco_error(&self, e: hotcoco::Error) -> Error {
        Error::Eval(format!("{}: {e}", self.path.display()))
    }

    /// Result `i` as a hotcoco detection, `None` when it is of another category.
    fn checked_annotation(&self, i: usize, r: &CocoKeypointResult) -> Result<Option<Annotation>> {
        let what = || format!("result {i} (image_id {}, category_id {})", r.image_id, r.category_id);
        let name = self.path.display();
        if self.gt.get_img(r.image_id).is_none() {
            return Err(Error::invalid(what(), format!("image {} is not in {name}", r.image_id)));
        }
        if self.gt.get_cat(r.category_id).is_none() {
            return Err(Error::invalid(what(), format!("category {} is not in {name}", r.category_id)));
        }
        if r.category_id != self.category_id {
            return Ok(None);
        }
        let n_values = 3 * self.sigmas.len();
        if r.keypoints.len() != n_values {
            return Err(Error::invalid(
                what(),
                format!(
                    "{} keypoint values, expected {n_values} ({} keypoints x 3)",
                    r.keypoints.len(),
                    self.sigmas.len()
                ),
            ));
        }
        let non_finite = r.keypoints.iter().chain(r.bbox.iter().flatten()).chain([&r.score]).find(|v| !v.is_finite());
        if let Some(v) = non_finite {
            return Err(Error::invalid(what(), format!("non-finite value {v} in keypoints, bbox or score")));
        }

        let keypoints: Vec<f64> = r.keypoints.iter().map(|&v| decimal_f64(v)).collect();
        let bbox = match r.bbox {
            Some(b) => b.map(decimal_f64),
            None => keypoint_extent(&keypoints),
        };
        Ok(Some(Annotation {
            image_id: r.image_id,
            category_id: r.category_id,
            // Always a box, so hotcoco's `loadRes` takes every result as a box result and
            // each one's area is its own box's `w * h`, as `loadRes` gives a file of one kind.
            bbox: Some(bbox),
            area: Some(bbox[2] * bbox[3]),
            keypoints: Some(keypoints),
            score: Some(decimal_f64(r.score)),
            ..Annotation::default()
        }))
    }
}

/// Scores `results` against the COCO annotation file `ground_truth`: pycocotools'
/// `COCOeval(coco, coco.loadRes(results), 'keypoints')` with `params` applied, then
/// `evaluate()`, `accumulate()`, `summarize()`. See [`KeypointEvaluator::evaluate`].
pub fn evaluate_keypoints(
    ground_truth: &Path,
    results: &[CocoKeypointResult],
    params: &KeypointEvalParams,
) -> Result<KeypointStats> {
    KeypointEvaluator::new(ground_truth, params)?.evaluate(results)
}

/// [`evaluate_keypoints`] with the results read from a COCO results file.
pub fn evaluate_keypoints_file(
    ground_truth: &Path,
    results: &Path,
    params: &KeypointEvalParams,
) -> Result<KeypointStats> {
    evaluate_keypoints(ground_truth, &read_results(results)?, params)
}

/// Reads a COCO annotation file into hotcoco's dataset.
pub(crate) fn read_dataset(path: &Path) -> Result<Dataset> {
    let bytes = crate::limits::read(path, crate::limits::MAX_JSON_BYTES)?;
    serde_json::from_slice(&bytes).map_err(|e| Error::json(path, e))
}

/// Reads a COCO results file: a JSON array of [`CocoKeypointResult`].
pub fn read_results(path: &Path) -> Result<Vec<CocoKeypointResult>> {
    let bytes = crate::limits::read(path, crate::limits::MAX_JSON_BYTES)?;
    serde_json::from_slice(&bytes).map_err(|e| Error::json(path, e))
}

/// `x` as the `f64` its shortest decimal form denotes: the value pycocotools reads back
/// from a results file that stores `x`, so in-memory and file evaluation agree to the bit.
fn decimal_f64(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(f64::from(x))
}

/// `[x, y, w, h]` around every keypoint, as pycocotools' `loadRes` computes for keypoint
/// results (confidence-0 keypoints included). `keypoints` is non-empty.
fn keypoint_extent(keypoints: &[f64]) -> [f64; 4] {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in keypoints.chunks_exact(3) {
        (x0, x1) = (x0.min(p[0]), x1.max(p[0]));
        (y0, y1) = (y0.min(p[1]), y1.max(p[1]));
    }
    [x0, y0, x1 - x0, y1 - y0]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
    }

    fn coco_mini() -> PathBuf {
        shared().join("data/coco-mini/annotations/person_keypoints_val2017.json")
    }

    /// The decoder fixture cases: folders holding `predictions.json` and `summary.json`.
    fn fixture_cases() -> Vec<PathBuf> {
        let root = shared().join("reference/fixtures/decoder");
        let mut cases: Vec<PathBuf> = std::fs::read_dir(&root)
            .unwrap_or_else(|e| panic!("{}: {e}", root.display()))
            .map(|e| e.unwrap().path())
            .filter(|p| p.join("summary.json").is_file())
            .collect();
        cases.sort();
        assert!(!cases.is_empty(), "no fixture cases under {}", root.display());
        cases
    }

    fn fixture_stats(case: &Path) -> [f64; 10] {
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(case.join("summary.json")).unwrap()).unwrap();
        let stats: Vec<f64> = serde_json::from_value(summary["coco_stats"].clone()).unwrap();
        stats.try_into().unwrap()
    }

    /// `sorted(coco.getImgIds(catIds=[1]))`: the images with at least one person.
    fn person_image_ids() -> Vec<u64> {
        let dataset: Dataset = serde_json::from_slice(&std::fs::read(coco_mini()).unwrap()).unwrap();
        let mut ids: Vec<u64> = dataset.annotations.iter().filter(|a| a.category_id == 1).map(|a| a.image_id).collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }

    fn assert_stats_close(got: &KeypointStats, want: &[f64; 10], case: &str) {
        for (i, (g, w)) in got.stats.iter().zip(want).enumerate() {
            assert!((g - w).abs() <= 1e-6, "{case}: {} = {g}, pycocotools has {w}", KeypointStats::NAMES[i]);
        }
    }

    /// A file `name` in a fresh temp dir, removed when the returned guard drops.
    fn scratch(name: &str, contents: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::Builder::new().prefix(&format!("pifpaf-eval-{name}-")).tempdir().unwrap();
        let path = dir.path().join(name);
        std::fs::write(&path, contents).unwrap();
        (dir, path)
    }

    fn person_ids_params() -> KeypointEvalParams {
        KeypointEvalParams { image_ids: Some(person_image_ids()), ..KeypointEvalParams::default() }
    }

    #[test]
    fn fixtures_match_pycocotools_on_person_images() {
        let evaluator = KeypointEvaluator::new(&coco_mini(), &person_ids_params()).unwrap();
        assert_eq!(evaluator.image_ids().len(), 39);
        for case in fixture_cases() {
            let results = read_results(&case.join("predictions.json")).unwrap();
            let stats = evaluator.evaluate(&results).unwrap();
            assert_stats_close(&stats, &fixture_stats(&case), &case.display().to_string());
        }
    }

    /// Images with neither ground truth nor detections form no (image, category) cell in
    /// pycocotools' `evaluateImg` (it returns `None`), so they do not count; the fixtures
    /// only hold detections on person images, so "all images" gives the same numbers.
    #[test]
    fn fixtures_match_pycocotools_on_all_images() {
        let evaluator = KeypointEvaluator::new(&coco_mini(), &KeypointEvalParams::default()).unwrap();
        assert_eq!(evaluator.image_ids().len(), 79);
        for case in fixture_cases() {
            let stats =
                evaluate_keypoints_file(&coco_mini(), &case.join("predictions.json"), &KeypointEvalParams::default())
                    .unwrap();
            assert_stats_close(&stats, &fixture_stats(&case), &case.display().to_string());
        }
    }

    /// ... but a detection on an image without people is a false positive only when that
    /// image is evaluated.
    #[test]
    fn a_detection_off_the_selection_counts_only_on_all_images() {
        let case = fixture_cases().remove(0);
        let mut results = read_results(&case.join("predictions.json")).unwrap();
        let people: HashSet<u64> = person_image_ids().into_iter().collect();
        let dataset: Dataset = serde_json::from_slice(&std::fs::read(coco_mini()).unwrap()).unwrap();
        let empty_image = dataset.images.iter().map(|i| i.id).find(|id| !people.contains(id)).unwrap();
        let mut stray = results[0].clone();
        stray.image_id = empty_image;
        stray.score = 1.0;
        results.push(stray);

        let want = fixture_stats(&case);
        let on_people = evaluate_keypoints(&coco_mini(), &results, &person_ids_params()).unwrap();
        assert_stats_close(&on_people, &want, "person images");
        let on_all = evaluate_keypoints(&coco_mini(), &results, &KeypointEvalParams::default()).unwrap();
        assert!(on_all.ap() < want[0], "AP {} should drop below {}", on_all.ap(), want[0]);
        assert_eq!(on_all.get("AR"), Some(want[5]), "a false positive does not change recall");
    }

    #[test]
    fn in_memory_results_match_the_file() {
        let case = fixture_cases().remove(0);
        let from_file =
            evaluate_keypoints_file(&coco_mini(), &case.join("predictions.json"), &person_ids_params()).unwrap();
        let results = read_results(&case.join("predictions.json")).unwrap();
        let (_rewritten_dir, rewritten) = scratch("rewritten.json", &serde_json::to_string(&results).unwrap());
        let round_trip = evaluate_keypoints_file(&coco_mini(), &rewritten, &person_ids_params()).unwrap();
        assert_eq!(from_file, round_trip);
        assert_eq!(from_file, evaluate_keypoints(&coco_mini(), &results, &person_ids_params()).unwrap());
    }

    /// Default sigmas are COCO's, and COCO's sigmas passed explicitly (from `f32`) agree.
    #[test]
    fn explicit_coco_sigmas_equal_the_default() {
        let coco = [
            0.026_f32, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072, 0.062, 0.062, 0.107, 0.107, 0.087,
            0.087, 0.089, 0.089,
        ];
        let default = KeypointEvaluator::new(&coco_mini(), &KeypointEvalParams::default()).unwrap();
        assert_eq!(default.sigmas(), KeypointEvalParams::default().with_f32_sigmas(&coco).sigmas.unwrap());
        let case = fixture_cases().remove(0);
        let results = read_results(&case.join("predictions.json")).unwrap();
        let wider = KeypointEvalParams::default().with_f32_sigmas(&coco.map(|s| 2.0 * s));
        let stats = evaluate_keypoints(&coco_mini(), &results, &wider).unwrap();
        assert!(stats.ap() > fixture_stats(&case)[0], "wider sigmas, higher OKS: {stats}");
    }

    /// One 3-keypoint "car" of area 10000 (large) and one detection 20 px off in x at every
    /// keypoint: OKS = exp(-20² / (2 · 10000 · (2σ)²)), which is exp(-0.5) = 0.607 for σ = 0.1,
    /// so it matches at OKS thresholds 0.50, 0.55 and 0.60 only (AP = AR = 0.3), and
    /// exp(-2) = 0.135 for σ = 0.05, which matches nowhere.
    const CAR_GT: &str = r#"{
        "images": [{"id": 7, "width": 200, "height": 200, "file_name": "car.jpg"}],
        "annotations": [{"id": 1, "image_id": 7, "category_id": 3, "iscrowd": 0, "area": 10000.0,
            "bbox": [10, 10, 100, 100], "num_keypoints": 3,
            "keypoints": [10, 10, 2, 20, 20, 2, 30, 30, 2]}],
        "categories": [{"id": 3, "name": "car", "keypoints": ["a", "b", "c"]}]
    }"#;

    fn car_result() -> CocoKeypointResult {
        CocoKeypointResult {
            image_id: 7,
            category_id: 3,
            keypoints: vec![30.0, 10.0, 1.0, 40.0, 20.0, 1.0, 50.0, 30.0, 1.0],
            score: 0.9,
            bbox: None,
        }
    }

    fn car_params(sigma: f64) -> KeypointEvalParams {
        KeypointEvalParams { category_id: 3, sigmas: Some(vec![sigma; 3]), image_ids: None }
    }

    #[test]
    fn custom_sigmas_set_the_oks() {
        let (_gt_dir, gt) = scratch("car.json", CAR_GT);
        let stats = evaluate_keypoints(&gt, &[car_result()], &car_params(0.1)).unwrap();
        let want = [0.3, 1.0, 0.0, -1.0, 0.3, 0.3, 1.0, 0.0, -1.0, 0.3];
        assert_stats_close(&stats, &want, "sigma 0.1");
        let stats = evaluate_keypoints(&gt, &[car_result()], &car_params(0.05)).unwrap();
        let want = [0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0];
        assert_stats_close(&stats, &want, "sigma 0.05");
    }

    #[test]
    fn sigmas_must_fit_the_category() {
        let (_gt_dir, gt) = scratch("car-default-sigmas.json", CAR_GT);
        let params = KeypointEvalParams { category_id: 3, ..KeypointEvalParams::default() };
        let err = KeypointEvaluator::new(&gt, &params).err().unwrap();
        assert!(matches!(&err, Error::Invalid { what, .. } if what == "OKS sigmas"), "{err}");
        for bad in [vec![], vec![0.1, -0.1, 0.1], vec![0.1, f64::NAN, 0.1]] {
            let params = KeypointEvalParams { sigmas: Some(bad), ..car_params(0.1) };
            assert!(matches!(KeypointEvaluator::new(&gt, &params), Err(Error::Invalid { .. })));
        }
    }

    #[test]
    fn ground_truth_with_short_keypoints_is_rejected() {
        let (_gt_dir, gt) = scratch("car-short.json", &CAR_GT.replace("30, 30, 2]", "30, 30]"));
        let err = KeypointEvaluator::new(&gt, &car_params(0.1)).err().unwrap();
        assert!(err.to_string().contains("8 keypoint values, expected 9"), "{err}");
    }

    #[test]
    fn empty_results_give_zeros() {
        let stats = evaluate_keypoints(&coco_mini(), &[], &KeypointEvalParams::default()).unwrap();
        assert_eq!(stats, KeypointStats::ZERO);
    }

    #[test]
    fn missing_and_malformed_files_name_the_file() {
        let missing = shared().join("no-such-file.json");
        let err = evaluate_keypoints(&missing, &[], &KeypointEvalParams::default()).unwrap_err();
        assert!(matches!(&err, Error::Io { path, .. } if *path == missing), "{err}");
        let err = evaluate_keypoints_file(&coco_mini(), &missing, &KeypointEvalParams::default()).unwrap_err();
        assert!(matches!(&err, Error::Io { path, .. } if *path == missing), "{err}");

        let (_truncated_dir, truncated) = scratch("truncated.json", &CAR_GT[..CAR_GT.len() / 2]);
        let err = evaluate_keypoints(&truncated, &[], &KeypointEvalParams::default()).unwrap_err();
        assert!(matches!(&err, Error::Json { path, .. } if *path == truncated), "{err}");
        let (_not_results_dir, not_results) = scratch("not-results.json", r#"[{"image_id": 7, "score": 0.5}]"#);
        let err = evaluate_keypoints_file(&coco_mini(), &not_results, &KeypointEvalParams::default()).unwrap_err();
        assert!(matches!(&err, Error::Json { path, .. } if *path == not_results), "{err}");
    }

    #[test]
    fn hostile_results_are_rejected() {
        let (_gt_dir, gt) = scratch("car-hostile.json", CAR_GT);
        let evaluator = KeypointEvaluator::new(&gt, &car_params(0.1)).unwrap();
        type Corrupt = fn(&mut CocoKeypointResult);
        let cases: [(&str, Corrupt); 6] = [
            ("image 8 is not in", |r| r.image_id = 8),
            ("category 4 is not in", |r| r.category_id = 4),
            ("8 keypoint values, expected 9", |r| {
                r.keypoints.pop();
            }),
            ("non-finite value NaN", |r| r.keypoints[4] = f32::NAN),
            ("non-finite value inf", |r| r.bbox = Some([0.0, 0.0, f32::INFINITY, 1.0])),
            ("non-finite value NaN", |r| r.score = f32::NAN),
        ];
        for (message, corrupt) in cases {
            let mut bad = car_result();
            corrupt(&mut bad);
            let err = evaluator.evaluate(&[car_result(), bad]).unwrap_err();
            assert!(matches!(err, Error::Invalid { .. }), "{err}");
            assert!(err.to_string().contains(message), "{err} should say {message:?}");
            assert!(err.to_string().contains("result 1"), "{err} should name the result");
        }
    }

    #[test]
    fn image_selection_is_checked() {
        let (_gt_dir, gt) = scratch("car-images.json", CAR_GT);
        for ids in [vec![], vec![7, 8]] {
            let params = KeypointEvalParams { image_ids: Some(ids), ..car_params(0.1) };
            let err = KeypointEvaluator::new(&gt, &params).err().unwrap();
            assert!(matches!(&err, Error::Invalid { what, .. } if what == "image_ids"), "{err}");
        }
        let params = KeypointEvalParams { image_ids: Some(vec![7, 7]), ..car_params(0.1) };
        assert_eq!(KeypointEvaluator::new(&gt, &params).unwrap().image_ids(), &[7]);
        let params = KeypointEvalParams { category_id: 9, ..car_params(0.1) };
        assert!(matches!(KeypointEvaluator::new(&gt, &params), Err(Error::Invalid { .. })));
    }

    #[test]
    fn summary_lines_read_like_pycocotools() {
        let stats =
            KeypointStats { stats: [0.5937, 0.6919, 0.5873, 0.4952, 0.6982, 0.6044, 0.6912, 0.6029, 0.5, -1.0] };
        let text = stats.to_string();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 10);
        assert_eq!(lines[0], " Average Precision  (AP) @[ IoU=0.50:0.95 | area=   all | maxDets= 20 ] = 0.594");
        assert_eq!(lines[1], " Average Precision  (AP) @[ IoU=0.50      | area=   all | maxDets= 20 ] = 0.692");
        assert_eq!(lines[3], " Average Precision  (AP) @[ IoU=0.50:0.95 | area=medium | maxDets= 20 ] = 0.495");
        assert_eq!(lines[9], " Average Recall     (AR) @[ IoU=0.50:0.95 | area= large | maxDets= 20 ] = -1.000");
        assert_eq!(stats.get("ARm"), Some(0.5));
        assert_eq!(stats.get("APs"), None);
    }
}
