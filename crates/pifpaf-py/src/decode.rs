//! The decoders for fields computed anywhere (an ONNX Runtime or TensorRT network, say), on
//! numpy arrays in openpifpaf's eval layout: `Decoder`/`decode` for poses, `FieldTracker` for
//! tracked poses through the TCAF.

use std::sync::{Arc, Mutex, PoisonError};

use numpy::PyReadonlyArray4;
use pifpaf::decoder::{CifCaf, CifCafConfig};
use pifpaf::headmeta::{PoseHeads, Strides, TrackingHeads};
use pifpaf::metadata::Dataset;
use pifpaf::tracking::{TrackingConfig, TrackingPose};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::annotation::{PoseInfo, PyAnnotation};
use crate::{errors, options};

/// A built-in dataset by name (`cocokp`, `crowdpose`, `posetrack2018`, `apollo-24`, `animal`, `wholebody`, ...) or one
/// of one's own from its TOML spec file (a name ending in `.toml`).
fn dataset(name: &str) -> PyResult<Dataset> {
    match name.ends_with(".toml") {
        true => Dataset::from_spec_file(name.as_ref()),
        false => name.parse(),
    }
    .map_err(errors::core)
}

/// A field argument: a float32 numpy array of four dimensions.
fn field<'py>(what: &str, array: &Bound<'py, PyAny>) -> PyResult<PyReadonlyArray4<'py, f32>> {
    array.extract().map_err(|_| {
        let described = match (array.getattr("dtype"), array.getattr("shape")) {
            (Ok(dtype), Ok(shape)) => format!("an array of dtype {dtype} and shape {shape}"),
            _ => format!("a {}", array.get_type().name().map(|n| n.to_string()).unwrap_or_default()),
        };
        PyTypeError::new_err(format!(
            "{what}: expected a float32 numpy array (fields, components, H, W), got {described}"
        ))
    })
}

/// The CIF/CAF decoder of a dataset's heads at a stride, with openpifpaf's decoder options.
///
/// Its work per keypoint type and per connection runs on rayon's threads (the decoder's
/// `parallel` setting; the result is the same): fields from another runtime arrive in memory,
/// not in the caches, and two threads read them sooner. On the decoder fixture's 39 field sets
/// (2 threads, AMD EPYC), each read from memory: 0.078 against 0.096 ms a set serially; each
/// read again from the caches: 0.035 against 0.034 ms.
#[pyclass(frozen, module = "pifpaf_rs._native")]
pub struct Decoder {
    decoder: CifCaf,
    pose: Arc<PoseInfo>,
}

#[pymethods]
impl Decoder {
    /// `dense_connections`: also read the dense CAF head (`caf25`) as a third array.
    #[new]
    #[pyo3(signature = (*, dataset = "cocokp", stride = 8, dense_connections = false, **options))]
    fn new(
        dataset: &str,
        stride: usize,
        dense_connections: bool,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let config = CifCafConfig { parallel: true, ..options::decoder_options(options)?.config() };
        let heads =
            PoseHeads::new(self::dataset(dataset)?, Strides::new(stride, 1).map_err(errors::core)?, dense_connections)
                .map_err(errors::core)?;
        let cafs: Vec<_> = std::iter::once(&heads.caf).chain(&heads.dense).collect();
        let decoder = CifCaf::new(&heads.cif, &cafs, config).map_err(errors::core)?;
        let pose = PoseInfo::of(&decoder);
        Ok(Self { decoder, pose })
    }

    /// The poses in one image's fields, in the fields' input pixels, best first: `cif`
    /// (K, 5, H, W), `caf` (C, 8, H, W) and, with dense connections, the dense CAF.
    #[pyo3(signature = (cif, *cafs))]
    fn decode(&self, py: Python<'_>, cif: &Bound<'_, PyAny>, cafs: &Bound<'_, PyTuple>) -> PyResult<Vec<PyAnnotation>> {
        let cif = field("cif", cif)?;
        let cafs =
            cafs.iter().enumerate().map(|(i, caf)| field(&format!("caf {i}"), &caf)).collect::<PyResult<Vec<_>>>()?;
        let (cif_view, caf_views) = (cif.as_array(), cafs.iter().map(|c| c.as_array()).collect::<Vec<_>>());
        let poses = py.detach(|| self.decoder.decode(cif_view, &caf_views)).map_err(errors::core)?;
        Ok(poses.iter().map(|pose| PyAnnotation::new(py, pose, &self.pose, None)).collect())
    }
}

/// Online tracking from fields (openpifpaf's `TrackingPose`): each frame's `cif`, `caf` and
/// `tcaf` in, its tracked poses with their `id_` out.
#[pyclass(frozen, module = "pifpaf_rs._native")]
pub struct FieldTracker {
    tracker: Mutex<TrackingPose>,
    pose: Arc<PoseInfo>,
}

#[pymethods]
impl FieldTracker {
    #[new]
    #[pyo3(signature = (*, dataset = "posetrack2018", stride = 8, **options))]
    fn new(dataset: &str, stride: usize, options: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let decoder = options::decoder_options(options)?.config();
        let heads = TrackingHeads::new(self::dataset(dataset)?, Strides::new(stride, 1).map_err(errors::core)?);
        let pose = PoseInfo::of(&CifCaf::new(&heads.cif, &[&heads.caf], decoder.clone()).map_err(errors::core)?);
        let config = TrackingConfig { decoder, ..TrackingConfig::default() };
        let tracker = TrackingPose::new(&heads.cif, &heads.caf, &heads.tcaf, config).map_err(errors::core)?;
        Ok(Self { tracker: Mutex::new(tracker), pose })
    }

    /// The next frame's tracked poses, in the fields' input pixels.
    fn decode(
        &self,
        py: Python<'_>,
        cif: &Bound<'_, PyAny>,
        caf: &Bound<'_, PyAny>,
        tcaf: &Bound<'_, PyAny>,
    ) -> PyResult<Vec<PyAnnotation>> {
        let (cif, caf, tcaf) = (field("cif", cif)?, field("caf", caf)?, field("tcaf", tcaf)?);
        let (cif, caf, tcaf) = (cif.as_array(), caf.as_array(), tcaf.as_array());
        let poses = py
            .detach(|| self.tracker.lock().unwrap_or_else(PoisonError::into_inner).decode_frame(cif, caf, tcaf))
            .map_err(errors::core)?;
        Ok(poses.iter().map(|p| PyAnnotation::new(py, &p.annotation, &self.pose, Some(p.track_id))).collect())
    }

    /// Starts a new sequence: no tracks, ids from 1 again.
    fn reset(&self) {
        self.tracker.lock().unwrap_or_else(PoisonError::into_inner).reset();
    }
}

/// The poses in one image's fields with a [`Decoder`] of `dataset` at `stride`.
#[pyfunction]
#[pyo3(signature = (cif, *cafs, dataset = "cocokp", stride = 8, force_complete_pose = false, **options))]
pub fn decode(
    py: Python<'_>,
    cif: &Bound<'_, PyAny>,
    cafs: &Bound<'_, PyTuple>,
    dataset: &str,
    stride: usize,
    force_complete_pose: bool,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<Vec<PyAnnotation>> {
    let options = match options {
        Some(options) => options.copy()?,
        None => PyDict::new(py),
    };
    options.set_item("force_complete_pose", force_complete_pose)?;
    let decoder = Decoder::new(dataset, stride, cafs.len() > 1, Some(&options))?;
    decoder.decode(py, cif, cafs)
}
