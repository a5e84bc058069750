//! The datasets' keypoint metrics as functions returning `{name: value}` dicts: COCO's
//! (pycocotools' ten numbers), CrowdPose's (nine) and COCO-WholeBody's (ten, over 133
//! keypoints), at parity with openpifpaf's.

use std::path::PathBuf;

use pifpaf::annotation::CocoKeypointResult;
use pifpaf::eval::{KeypointEvalParams, MetricEvaluator, read_results};
use pifpaf::metadata::{Dataset, KeypointMetric};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors;

/// Predictions given as a results file's path, or as COCO results (a list of dicts with
/// `image_id`, `category_id`, `keypoints`, `score`).
fn results(py: Python<'_>, predictions: &Bound<'_, PyAny>) -> PyResult<Vec<CocoKeypointResult>> {
    if let Ok(path) = predictions.extract::<PathBuf>() {
        return py.detach(|| read_results(&path)).map_err(errors::core);
    }
    let text: String = py.import("json")?.call_method1("dumps", (predictions,))?.extract()?;
    serde_json::from_str(&text).map_err(|e| PyValueError::new_err(format!("predictions: {e}")))
}

/// Scores `predictions` with `dataset`'s metric and sigmas (`sigmas` in their place where given),
/// as `pifpaf eval-coco --dataset`.
fn evaluate<'py>(
    py: Python<'py>,
    dataset: Dataset,
    gt: PathBuf,
    predictions: &Bound<'py, PyAny>,
    sigmas: Option<Vec<f64>>,
    image_ids: Option<Vec<u64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let results = results(py, predictions)?;
    let metric = dataset.evaluation().map_or(KeypointMetric::Coco, |e| e.metric);
    let mut params =
        KeypointEvalParams { image_ids, ..KeypointEvalParams::default() }.with_f32_sigmas(dataset.pose().sigmas);
    if sigmas.is_some() {
        params.sigmas = sigmas;
    }
    let scores = py.detach(|| MetricEvaluator::new(metric, &gt, &params)?.evaluate(&results)).map_err(errors::core)?;
    let dict = PyDict::new(py);
    for (name, value) in scores.names.iter().zip(&scores.stats) {
        dict.set_item(name, value)?;
    }
    Ok(dict)
}

/// COCO keypoint AP/AR of `predictions` against the annotation file `gt` (pycocotools'
/// `COCOeval(..., 'keypoints')` at 20 detections): `{"AP": ..., "AP50": ..., ..., "ARl": ...}`.
/// `sigmas`: one OKS sigma per keypoint for other skeletons; `image_ids`: the images scored.
#[pyfunction]
#[pyo3(signature = (gt, predictions, *, sigmas = None, image_ids = None))]
pub fn eval_coco<'py>(
    py: Python<'py>,
    gt: PathBuf,
    predictions: &Bound<'py, PyAny>,
    sigmas: Option<Vec<f64>>,
    image_ids: Option<Vec<u64>>,
) -> PyResult<Bound<'py, PyDict>> {
    evaluate(py, Dataset::COCOKP, gt, predictions, sigmas, image_ids)
}

/// CrowdPose's AP/AR (xtcocotools' `keypoints_crowd`): `{"AP", "AP50", "AP75", "AR", "AR50",
/// "AR75", "APeasy", "APmedium", "APhard"}`.
#[pyfunction]
#[pyo3(signature = (gt, predictions, *, image_ids = None))]
pub fn eval_crowdpose<'py>(
    py: Python<'py>,
    gt: PathBuf,
    predictions: &Bound<'py, PyAny>,
    image_ids: Option<Vec<u64>>,
) -> PyResult<Bound<'py, PyDict>> {
    evaluate(py, Dataset::CROWDPOSE, gt, predictions, None, image_ids)
}

/// COCO-WholeBody's AP/AR over its 133 keypoints (openpifpaf's `WholebodyMetric`; every image
/// of `gt` scored).
#[pyfunction]
pub fn eval_wholebody<'py>(
    py: Python<'py>,
    gt: PathBuf,
    predictions: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    evaluate(py, Dataset::WHOLEBODY, gt, predictions, None, None)
}
