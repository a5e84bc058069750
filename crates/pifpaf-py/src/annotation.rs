//! openpifpaf's `Annotation` for Python: `data` (K x 3: x, y, confidence), `joint_scales`,
//! `score`, `category_id`, `id_` for tracked poses, the pose's `keypoints` names and 1-based
//! `skeleton`, `json_data()` and `bbox()`.

use std::sync::Arc;

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pifpaf::annotation::{Annotation, InstanceScore, Keypoint, keypoint_box};
use pifpaf::decoder::CifCaf;
use pifpaf::video::TrackedPoseJson;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// What the poses of one decoder share: their keypoints and skeleton.
#[derive(Debug)]
pub struct PoseInfo {
    keypoints: Vec<String>,
    /// 1-based, as openpifpaf's `Annotation.skeleton`.
    skeleton: Vec<(usize, usize)>,
    sigmas: Vec<f32>,
    score_weights: Vec<f32>,
    /// The category names, where given (openpifpaf's `categories`).
    categories: Option<Vec<String>>,
}

impl PoseInfo {
    /// The poses `decoder` makes.
    pub fn of(decoder: &CifCaf) -> Arc<Self> {
        let cif = decoder.cif();
        Arc::new(Self {
            keypoints: cif.keypoints.clone(),
            skeleton: decoder.skeleton().iter().map(|&(a, b)| (a + 1, b + 1)).collect(),
            sigmas: cif.sigmas.clone(),
            score_weights: cif.score_weights.clone(),
            categories: None,
        })
    }
}

/// A pose (openpifpaf's `Annotation`). `data` is a K x 3 float32 array of x, y and
/// confidence per keypoint in image pixels (confidence 0: not found); `joint_scales` the
/// keypoints' scales; `score` the instance score; `id_` the track id of a tracked pose.
#[pyclass(module = "pifpaf_rs", name = "Annotation")]
pub struct PyAnnotation {
    /// K x 3 float32: x, y, confidence.
    #[pyo3(get)]
    data: Py<PyArray2<f32>>,
    /// K float32.
    #[pyo3(get)]
    joint_scales: Py<PyArray1<f32>>,
    /// The instance score.
    #[pyo3(get, set)]
    score: f64,
    /// The category, 1 for a person.
    #[pyo3(get, set)]
    category_id: u32,
    /// The track id, for tracked poses; `None` otherwise.
    #[pyo3(get, set)]
    id_: Option<u64>,
    pose: Arc<PoseInfo>,
}

impl PyAnnotation {
    /// `annotation` for Python, with its track id where it has one.
    pub fn new(py: Python<'_>, annotation: &Annotation, pose: &Arc<PoseInfo>, id: Option<u64>) -> Self {
        let data: Vec<[f32; 3]> = annotation.keypoints.iter().map(|k| [k.x, k.y, k.confidence]).collect();
        let scales: Vec<f32> = annotation.keypoints.iter().map(|k| k.scale).collect();
        let data = ndarray::Array2::from(data);
        Self {
            data: PyArray2::from_owned_array(py, data).unbind(),
            joint_scales: PyArray1::from_vec(py, scales).unbind(),
            score: f64::from(annotation.score),
            category_id: annotation.category_id,
            id_: id,
            pose: Arc::clone(pose),
        }
    }

    /// The pose as it is now in `data` and `joint_scales`.
    fn annotation(&self, py: Python<'_>) -> PyResult<Annotation> {
        let data: PyReadonlyArray2<'_, f32> = self.data.bind(py).readonly();
        let scales: PyReadonlyArray1<'_, f32> = self.joint_scales.bind(py).readonly();
        let (data, scales) = (data.as_array(), scales.as_array());
        if data.ncols() != 3 || scales.len() != data.nrows() {
            return Err(PyValueError::new_err(format!(
                "annotation: data of shape {:?} and joint_scales of shape {:?}, expected (K, 3) and (K,)",
                data.shape(),
                scales.shape()
            )));
        }
        let keypoints = data
            .rows()
            .into_iter()
            .zip(scales)
            .map(|(row, &scale)| Keypoint { x: row[0], y: row[1], confidence: row[2], scale })
            .collect();
        Ok(Annotation { keypoints, score: self.score as f32, category_id: self.category_id })
    }
}

#[pymethods]
impl PyAnnotation {
    /// An empty pose of `keypoints` (names) connected by `skeleton` (1-based pairs), as
    /// openpifpaf's `Annotation(keypoints, skeleton, sigmas=None, *, score_weights=None)`:
    /// zero data and joint scales, score 0; fill it with `set`.
    #[new]
    #[pyo3(signature = (keypoints, skeleton, sigmas = None, *, categories = None, score_weights = None))]
    fn py_new(
        py: Python<'_>,
        keypoints: Vec<String>,
        skeleton: Vec<(usize, usize)>,
        sigmas: Option<Vec<f32>>,
        categories: Option<Vec<String>>,
        score_weights: Option<Vec<f32>>,
    ) -> PyResult<Self> {
        let n = keypoints.len();
        if let Some(&(a, b)) = skeleton.iter().find(|&&(a, b)| a == 0 || b == 0 || a > n || b > n) {
            return Err(PyValueError::new_err(format!("skeleton: ({a}, {b}) is not a 1-based pair of {n} keypoints")));
        }
        let lengths =
            [("sigmas", sigmas.as_ref().map(Vec::len)), ("score_weights", score_weights.as_ref().map(Vec::len))];
        if let Some((what, Some(len))) = lengths.into_iter().find(|(_, len)| len.is_some_and(|len| len != n)) {
            return Err(PyValueError::new_err(format!("{what}: {len} values for {n} keypoints")));
        }
        let pose = Arc::new(PoseInfo {
            categories,
            sigmas: sigmas.unwrap_or_default(),
            score_weights: score_weights.unwrap_or_else(|| vec![1.0; n]),
            keypoints,
            skeleton,
        });
        let empty = Annotation { keypoints: vec![Keypoint::default(); n], score: 0.0, category_id: 1 };
        Ok(Self::new(py, &empty, &pose, None))
    }

    /// Sets the pose's `data` (K x 3), its `joint_scales` (K; zeros when not given), category
    /// and score (openpifpaf's `fixed_score`; without it, the score of `data` under the score
    /// weights); returns the annotation, as openpifpaf's `Annotation.set`.
    #[pyo3(signature = (data, joint_scales = None, *, category_id = 1, fixed_score = None))]
    fn set<'py>(
        mut slf: PyRefMut<'py, Self>,
        data: PyReadonlyArray2<'py, f32>,
        joint_scales: Option<PyReadonlyArray1<'py, f32>>,
        category_id: u32,
        fixed_score: Option<f64>,
    ) -> PyResult<PyRefMut<'py, Self>> {
        let py = slf.py();
        let n = slf.pose.keypoints.len();
        if data.shape() != [n, 3] {
            return Err(PyValueError::new_err(format!("data: shape {:?}, expected ({n}, 3)", data.shape())));
        }
        let scales = match joint_scales {
            Some(scales) if scales.shape() != [n] => {
                return Err(PyValueError::new_err(format!(
                    "joint_scales: shape {:?}, expected ({n},)",
                    scales.shape()
                )));
            }
            Some(scales) => scales.as_array().to_owned(),
            None => ndarray::Array1::zeros(n),
        };
        slf.data = PyArray2::from_owned_array(py, data.as_array().to_owned()).unbind();
        slf.joint_scales = PyArray1::from_owned_array(py, scales).unbind();
        slf.category_id = category_id;
        slf.score = match fixed_score {
            Some(score) => score,
            None => f64::from(InstanceScore::new(&slf.pose.score_weights).score(&slf.annotation(py)?.keypoints)),
        };
        Ok(slf)
    }

    /// The keypoints' names, in the order of `data`'s rows.
    #[getter]
    fn keypoints(&self) -> Vec<String> {
        self.pose.keypoints.clone()
    }

    /// The connections, 1-based pairs of keypoints (openpifpaf's convention).
    #[getter]
    fn skeleton(&self) -> Vec<(usize, usize)> {
        self.pose.skeleton.clone()
    }

    /// The name of the category, where the annotation was made with `categories`.
    #[getter]
    fn category(&self) -> Option<String> {
        let index = (self.category_id as usize).checked_sub(1)?;
        self.pose.categories.as_ref()?.get(index).cloned()
    }

    /// The keypoints' OKS sigmas.
    #[getter]
    fn sigmas(&self) -> Vec<f32> {
        self.pose.sigmas.clone()
    }

    /// The weights of the instance score.
    #[getter]
    fn score_weights(&self) -> Vec<f32> {
        self.pose.score_weights.clone()
    }

    /// openpifpaf's JSON of the pose: `keypoints` (flat x, y, c; two decimals), `bbox`, `score`,
    /// `category_id`, and `id_` for a tracked pose.
    fn json_data<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let json =
            TrackedPoseJson { annotation: self.annotation(py)?.to_json(), track_id: self.id_.filter(|&id| id != 0) };
        let text = serde_json::to_string(&json).map_err(|e| PyValueError::new_err(format!("annotation: {e}")))?;
        py.import("json")?.call_method1("loads", (text,))
    }

    /// `[x, y, w, h]` around the found keypoints grown by their joint scales (openpifpaf's
    /// `Annotation.bbox`); zeros when none was found.
    fn bbox<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        Ok(PyArray1::from_vec(py, keypoint_box(&self.annotation(py)?.keypoints).to_vec()))
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let found = self.data.bind(py).readonly().as_array().rows().into_iter().filter(|r| r[2] > 0.0).count();
        let id = self.id_.map(|id| format!(", id_={id}")).unwrap_or_default();
        format!(
            "Annotation(score={:.3}, keypoints {found}/{} found, category_id={}{id})",
            self.score,
            self.pose.keypoints.len(),
            self.category_id
        )
    }
}

/// openpifpaf's image meta of a prediction: `offset` and `scale` of the preprocessing
/// (original = (input + offset) / scale), `width_height` of the image, `hflip`.
pub fn meta<'py>(
    py: Python<'py>,
    transform: &pifpaf::preprocess::InverseTransform,
    width_height: (u32, u32),
) -> PyResult<Bound<'py, PyDict>> {
    let meta = PyDict::new(py);
    let pair = |v: [f32; 2]| PyArray1::from_vec(py, vec![f64::from(v[0]), f64::from(v[1])]);
    meta.set_item("offset", pair(transform.offset))?;
    meta.set_item("scale", pair(transform.scale))?;
    meta.set_item("width_height", PyArray1::from_vec(py, vec![width_height.0, width_height.1]))?;
    meta.set_item("hflip", false)?;
    Ok(meta)
}
