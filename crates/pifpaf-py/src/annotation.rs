//! openpifpaf's `Annotation` for Python: `data` (K x 3: x, y, confidence), `joint_scales`,
//! `score`, `category_id`, `id_` for tracked poses, the pose's `keypoints` names and 1-based
//! `skeleton`, and openpifpaf's methods on them: `set`, `add`, `json_data`, `bbox`,
//! `bbox_from_keypoints`, `scale`, `rescale`, `inverse_transform`.

use std::sync::Arc;

use ndarray::{ArrayView1, ArrayView2};
use numpy::{PyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pifpaf::annotation::{Annotation, InstanceScore, Keypoint, keypoint_box};
use pifpaf::decoder::CifCaf;
use pifpaf::video::TrackedPoseJson;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyDictMethods};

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
    /// The instance score of these poses.
    fn instance_score(&self) -> InstanceScore {
        InstanceScore::new(&self.score_weights)
    }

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
    data: Py<PyArray2<f32>>,
    /// K float32.
    joint_scales: Py<PyArray1<f32>>,
    /// The score given to the pose, where it is not its keypoints' instance score (openpifpaf's
    /// `fixed_score`); `None`: `score` is computed from `data`, as openpifpaf computes it.
    #[pyo3(get, set)]
    fixed_score: Option<f64>,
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
        // the decoders' poses score as their keypoints do: the score follows changes to `data`
        let computed = pose.instance_score().score(&annotation.keypoints);
        Self {
            data: PyArray2::from_owned_array(py, data).unbind(),
            joint_scales: PyArray1::from_vec(py, scales).unbind(),
            fixed_score: (computed != annotation.score).then_some(f64::from(annotation.score)),
            category_id: annotation.category_id,
            id_: id,
            pose: Arc::clone(pose),
        }
    }

    /// The pose as it is now in `data` and `joint_scales`.
    fn annotation(&self, py: Python<'_>) -> PyResult<Annotation> {
        let data: PyReadonlyArray2<'_, f32> = self.data.bind(py).readonly();
        let scales: PyReadonlyArray1<'_, f32> = self.joint_scales.bind(py).readonly();
        let keypoints = keypoints("annotation", data.as_array(), scales.as_array())?;
        let score = match self.fixed_score {
            Some(score) => score as f32,
            None => self.pose.instance_score().score(&keypoints),
        };
        Ok(Annotation { keypoints, score, category_id: self.category_id })
    }
}

/// `value` as a float32 array of `D`'s dimensions, for `what`: the array itself where it is
/// one (as openpifpaf keeps what it is given), else numpy's float32 copy of it.
fn float32<'py, D: ndarray::Dimension>(value: &Bound<'py, PyAny>, what: &str) -> PyResult<Bound<'py, PyArray<f32, D>>> {
    let array = value.py().import("numpy")?.call_method1("asarray", (value, "float32"))?;
    let ndim = array.getattr("ndim")?;
    array.extract().map_err(|_| {
        PyValueError::new_err(format!("{what}: expected an array of {} dimensions, got {ndim}", D::NDIM.unwrap_or(0)))
    })
}

/// The keypoints of `data` (K x 3: x, y, confidence) and their `scales` (K), for `what`.
fn keypoints(what: &str, data: ArrayView2<'_, f32>, scales: ArrayView1<'_, f32>) -> PyResult<Vec<Keypoint>> {
    if data.ncols() != 3 || scales.len() != data.nrows() {
        return Err(PyValueError::new_err(format!(
            "{what}: data of shape {:?} and joint_scales of shape {:?}, expected (K, 3) and (K,)",
            data.shape(),
            scales.shape()
        )));
    }
    let keypoint =
        |(row, &scale): (ArrayView1<'_, f32>, &f32)| Keypoint { x: row[0], y: row[1], confidence: row[2], scale };
    Ok(data.rows().into_iter().zip(scales).map(keypoint).collect())
}

/// `meta[key]` as two numbers (openpifpaf's `offset`, `scale`, `width_height`).
fn pair(meta: &Bound<'_, PyDict>, key: &str) -> PyResult<[f32; 2]> {
    let value = meta.get_item(key)?.ok_or_else(|| PyValueError::new_err(format!("meta: no {key:?}")))?;
    let values: Vec<f32> =
        value.extract().map_err(|_| PyValueError::new_err(format!("meta: {key:?} is not two numbers")))?;
    <[f32; 2]>::try_from(values)
        .map_err(|v| PyValueError::new_err(format!("meta: {key:?} has {} values, not 2", v.len())))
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
        slf.fixed_score = fixed_score;
        Ok(slf)
    }

    /// The instance score: `fixed_score` where there is one, else the score of the confidences
    /// in `data` under the score weights (openpifpaf's `Annotation.score`).
    #[getter]
    fn score(&self, py: Python<'_>) -> PyResult<f64> {
        match self.fixed_score {
            Some(score) => Ok(score),
            None => Ok(f64::from(self.annotation(py)?.score)),
        }
    }

    /// Fixes the score (openpifpaf's `fixed_score`).
    #[setter]
    fn set_score(&mut self, score: f64) {
        self.fixed_score = Some(score);
    }

    /// K x 3 float32: x, y and confidence of each keypoint (confidence 0: not found).
    #[getter]
    fn data(&self, py: Python<'_>) -> Py<PyArray2<f32>> {
        self.data.clone_ref(py)
    }

    /// Replaces `data` (K x 3; kept as it is given where it is float32, as openpifpaf keeps it).
    #[setter]
    fn set_data(&mut self, data: &Bound<'_, PyAny>) -> PyResult<()> {
        let data = float32::<ndarray::Ix2>(data, "data")?;
        let n = self.pose.keypoints.len();
        if data.shape() != [n, 3] {
            return Err(PyValueError::new_err(format!("data: shape {:?}, expected ({n}, 3)", data.shape())));
        }
        self.data = data.unbind();
        Ok(())
    }

    /// K float32: the keypoints' scales.
    #[getter]
    fn joint_scales(&self, py: Python<'_>) -> Py<PyArray1<f32>> {
        self.joint_scales.clone_ref(py)
    }

    /// Replaces `joint_scales` (K values).
    #[setter]
    fn set_joint_scales(&mut self, joint_scales: &Bound<'_, PyAny>) -> PyResult<()> {
        let scales = float32::<ndarray::Ix1>(joint_scales, "joint_scales")?;
        let n = self.pose.keypoints.len();
        if scales.shape() != [n] {
            return Err(PyValueError::new_err(format!("joint_scales: shape {:?}, expected ({n},)", scales.shape())));
        }
        self.joint_scales = scales.unbind();
        Ok(())
    }

    /// Sets keypoint `joint_i` (negative: from the end) to `xyv` (x, y, confidence); returns the
    /// annotation (openpifpaf's `Annotation.add`).
    fn add<'py>(slf: PyRef<'py, Self>, joint_i: isize, xyv: [f32; 3]) -> PyResult<PyRef<'py, Self>> {
        let n = slf.pose.keypoints.len();
        let row = if joint_i < 0 { n.checked_sub(joint_i.unsigned_abs()) } else { Some(joint_i as usize) };
        let row = row
            .filter(|&row| row < n)
            .ok_or_else(|| PyValueError::new_err(format!("joint_i: {joint_i} is not one of {n} keypoints")))?;
        {
            let mut data = slf.data.bind(slf.py()).readwrite();
            data.as_array_mut().row_mut(row).assign(&ndarray::arr1(&xyv));
        }
        Ok(slf)
    }

    /// The pose's size: the larger side of the box around the keypoints of confidence above
    /// `v_th`, 0 where there is none (openpifpaf's `Annotation.scale`).
    #[pyo3(signature = (v_th = 0.5))]
    fn scale(&self, py: Python<'_>, v_th: f32) -> PyResult<f64> {
        let keypoints = self.annotation(py)?.keypoints;
        let sure: Vec<_> = keypoints.iter().filter(|k| k.confidence > v_th).collect();
        if sure.is_empty() {
            return Ok(0.0);
        }
        let extent = |v: &dyn Fn(&&Keypoint) -> f32| {
            let (low, high) =
                sure.iter().map(v).fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
            high - low
        };
        Ok(f64::from(extent(&|k| k.x).max(extent(&|k| k.y))))
    }

    /// Multiplies the keypoints' x and y by `scale_factor` (one number, or one per axis) and the
    /// joint scales by it (the axes' mean); returns the annotation (openpifpaf's
    /// `Annotation.rescale`).
    fn rescale<'py>(slf: PyRef<'py, Self>, scale_factor: &Bound<'py, PyAny>) -> PyResult<PyRef<'py, Self>> {
        let (sx, sy) = match scale_factor.extract::<f32>() {
            Ok(s) => (s, s),
            Err(_) => {
                let [sx, sy]: [f32; 2] = scale_factor
                    .extract()
                    .map_err(|_| PyValueError::new_err("scale_factor: expected a number or two"))?;
                (sx, sy)
            }
        };
        {
            let py = slf.py();
            let mut data = slf.data.bind(py).readwrite();
            let mut data = data.as_array_mut();
            data.column_mut(0).mapv_inplace(|x| x * sx);
            data.column_mut(1).mapv_inplace(|y| y * sy);
            let mean = if sx == sy { sx } else { 0.5 * (sx + sy) };
            slf.joint_scales.bind(py).readwrite().as_array_mut().mapv_inplace(|s| s * mean);
        }
        Ok(slf)
    }

    /// A copy of the pose taken from a network input's pixels back to the image's, undoing the
    /// preprocessing that `meta` describes: its `rotation` (where its angle is not 0), then
    /// `offset`, `scale` and `hflip` (with `horizontal_swap` where meta has it), as openpifpaf's
    /// `Annotation.inverse_transform`.
    fn inverse_transform(&self, py: Python<'_>, meta: &Bound<'_, PyDict>) -> PyResult<Self> {
        let mut pose = self.annotation(py)?;
        let rotation = meta.get_item("rotation")?.filter(|r| !r.is_none());
        let angle = rotation.as_ref().map(|r| r.get_item("angle")?.extract::<f32>()).transpose()?;
        if let (Some(rotation), Some(angle)) = (rotation, angle.filter(|&a| a != 0.0)) {
            let side = |key: &str| -> PyResult<f32> { Ok((rotation.get_item(key)?.extract::<f32>()? - 1.0) / 2.0) };
            let (cx, cy) = (side("width")?, side("height")?);
            let (sin, cos) = (-angle).to_radians().sin_cos();
            for k in &mut pose.keypoints {
                let (x, y) = (k.x - cx, k.y - cy);
                (k.x, k.y) = (cx + cos * x + sin * y, cy - sin * x + cos * y);
            }
        }
        let offset = pair(meta, "offset")?;
        let scale = pair(meta, "scale")?;
        let mut pose = pifpaf::preprocess::InverseTransform { offset, scale }.apply(&pose);
        let hflip = meta.get_item("hflip")?.map(|h| h.is_truthy()).transpose()?.unwrap_or(false);
        if hflip {
            let width = pair(meta, "width_height")?[0];
            pose.keypoints.iter_mut().for_each(|k| k.x = width - 1.0 - k.x);
        }
        let mut back = Self::new(py, &pose, &self.pose, self.id_);
        back.fixed_score = self.fixed_score;
        if hflip && let Some(swap) = meta.get_item("horizontal_swap")?.filter(|swap| !swap.is_none()) {
            let swapped = swap.call1((back.data.bind(py),))?;
            back.set_data(&swapped)?;
        }
        Ok(back)
    }

    /// `[x, y, w, h]` around the keypoints of `kps` (K x 3) with a confidence, grown by their
    /// `joint_scales`; zeros where there is none (openpifpaf's
    /// `Annotation.bbox_from_keypoints`).
    #[staticmethod]
    fn bbox_from_keypoints<'py>(
        py: Python<'py>,
        kps: &Bound<'py, PyAny>,
        joint_scales: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let kps = float32::<ndarray::Ix2>(kps, "kps")?;
        let scales = float32::<ndarray::Ix1>(joint_scales, "joint_scales")?;
        let keypoints = keypoints("bbox_from_keypoints", kps.readonly().as_array(), scales.readonly().as_array())?;
        Ok(PyArray1::from_vec(py, keypoint_box(&keypoints).to_vec()))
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

    /// The category names, where the annotation was made with them.
    #[getter]
    fn categories(&self) -> Option<Vec<String>> {
        self.pose.categories.clone()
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

    /// openpifpaf's JSON of the pose: `keypoints` (flat x, y, c) and `bbox` rounded to
    /// `coordinate_digits` decimals, `score`, `category_id`, and `id_` for a tracked pose.
    #[pyo3(signature = (coordinate_digits = 2))]
    fn json_data<'py>(&self, py: Python<'py>, coordinate_digits: i32) -> PyResult<Bound<'py, PyAny>> {
        let annotation = self.annotation(py)?.json_data(coordinate_digits);
        let json = TrackedPoseJson { annotation, track_id: self.id_.filter(|&id| id != 0) };
        let text = serde_json::to_string(&json).map_err(|e| PyValueError::new_err(format!("annotation: {e}")))?;
        py.import("json")?.call_method1("loads", (text,))
    }

    /// `[x, y, w, h]` around the found keypoints grown by their joint scales (openpifpaf's
    /// `Annotation.bbox`); zeros when none was found.
    fn bbox<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        Ok(PyArray1::from_vec(py, keypoint_box(&self.annotation(py)?.keypoints).to_vec()))
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let found = self.data.bind(py).readonly().as_array().rows().into_iter().filter(|r| r[2] > 0.0).count();
        let id = self.id_.map(|id| format!(", id_={id}")).unwrap_or_default();
        Ok(format!(
            "Annotation(score={:.3}, keypoints {found}/{} found, category_id={}{id})",
            self.score(py)?,
            self.pose.keypoints.len(),
            self.category_id
        ))
    }
}

/// openpifpaf's image meta of a prediction: `offset` and `scale` of the preprocessing
/// (original = (input + offset) / scale), `rotation` (none: angle 0), `valid_area` (`[x, y, w, h]`
/// of the image in the network's input, as openpifpaf's transforms carry it: padding on the left
/// and top, then the image's last pixel's coordinates rescaled), `hflip` and the image's
/// `width_height`.
pub fn meta<'py>(
    py: Python<'py>,
    transform: &pifpaf::preprocess::InverseTransform,
    width_height: (u32, u32),
) -> PyResult<Bound<'py, PyDict>> {
    let meta = PyDict::new(py);
    // (+ 0.0: no padding is an offset of 0, not -0)
    let [offset, scale] = [transform.offset, transform.scale].map(|v| v.map(|v| f64::from(v) + 0.0));
    meta.set_item("offset", PyArray1::from_vec(py, offset.to_vec()))?;
    meta.set_item("scale", PyArray1::from_vec(py, scale.to_vec()))?;
    let rotation = PyDict::new(py);
    rotation.set_item("angle", 0.0)?;
    rotation.set_item("width", py.None())?;
    rotation.set_item("height", py.None())?;
    meta.set_item("rotation", rotation)?;
    let (w, h) = (f64::from(width_height.0), f64::from(width_height.1));
    let valid_area = vec![0.0 - offset[0], 0.0 - offset[1], (w - 1.0) * scale[0], (h - 1.0) * scale[1]];
    meta.set_item("valid_area", PyArray1::from_vec(py, valid_area))?;
    meta.set_item("hflip", false)?;
    meta.set_item("width_height", PyArray1::from_vec(py, vec![width_height.0, width_height.1]))?;
    Ok(meta)
}
