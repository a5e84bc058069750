//! The native half of `pifpaf_rs.Predictor` (its Python half, `predictor.py`, holds
//! openpifpaf's class-attribute configuration and generators): a [`Predictor`] with one image
//! at a time, or image files through its pipelined stream.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};

use pifpaf_nn::{DeviceName, Prediction, Predictions, Predictor, PredictorConfig};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::annotation::{PoseInfo, PyAnnotation, meta};
use crate::{errors, image, options};

/// One image's result for Python: poses, image meta, seconds in the network and in the
/// decoder.
type Predicted<'py> = (Vec<PyAnnotation>, Bound<'py, PyDict>, f64, f64);

/// A loaded network, its preprocessing and its decoder.
#[pyclass(frozen, module = "pifpaf_rs._native")]
pub struct NativePredictor {
    predictor: Arc<Predictor>,
    pose: Arc<PoseInfo>,
}

fn predicted<'py>(
    py: Python<'py>,
    prediction: &Prediction,
    pose: &Arc<PoseInfo>,
    width_height: (u32, u32),
) -> PyResult<Predicted<'py>> {
    let poses = prediction.poses.iter().map(|p| PyAnnotation::new(py, p, pose, None)).collect();
    let meta = meta(py, &prediction.transform, width_height)?;
    Ok((poses, meta, prediction.timing.network.as_secs_f64(), prediction.timing.decoder.as_secs_f64()))
}

#[pymethods]
impl NativePredictor {
    /// Loads `checkpoint` (a published name, fetched on first use; a URL; a `.pkl` or
    /// `.safetensors` file) on `device`.
    #[new]
    #[pyo3(signature = (checkpoint, device = "cpu", long_edge = None, batch_size = 1, dense_connections = false, decoder = None))]
    fn new(
        py: Python<'_>,
        checkpoint: String,
        device: &str,
        long_edge: Option<u32>,
        batch_size: usize,
        dense_connections: bool,
        decoder: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let device: DeviceName = device.parse().map_err(errors::nn)?;
        let decoder = options::decoder_options(decoder)?.config();
        let config = PredictorConfig { checkpoint, device, long_edge, batch_size, decoder, dense_connections };
        let predictor = py.detach(|| Predictor::new(&config)).map_err(errors::nn)?;
        let pose = PoseInfo::of(predictor.decoder().decoder());
        Ok(Self { predictor: Arc::new(predictor), pose })
    }

    /// The poses of one H x W x 3 uint8 image: `(annotations, meta, network seconds, decoder
    /// seconds)`.
    fn numpy_image<'py>(&self, py: Python<'py>, image: &Bound<'py, PyAny>) -> PyResult<Predicted<'py>> {
        let array = image::from_numpy(py, image)?;
        let image = array.image()?;
        let prediction = py.detach(|| self.predictor.predict(&image)).map_err(errors::nn)?;
        predicted(py, &prediction, &self.pose, image.dimensions())
    }

    /// The poses of each image file, in order, read, run and decoded in overlapping stages.
    /// Each decoded image is kept until its prediction is handed over, for its size.
    fn paths(&self, paths: Vec<PathBuf>) -> PredictionStream {
        let predictions = self.predictor.predict_paths(paths, true);
        PredictionStream { predictions: Mutex::new(predictions), pose: Arc::clone(&self.pose) }
    }
}

/// The predictions of [`NativePredictor::paths`]: `(index, annotations, meta, network
/// seconds, decoder seconds)` per image. An image that cannot be read raises its error.
#[pyclass(module = "pifpaf_rs._native")]
pub struct PredictionStream {
    predictions: Mutex<Predictions>,
    pose: Arc<PoseInfo>,
}

#[pymethods]
impl PredictionStream {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&self, py: Python<'py>) -> PyResult<Option<(usize, Predicted<'py>)>> {
        let next = py.detach(|| self.predictions.lock().unwrap_or_else(PoisonError::into_inner).next());
        let Some((index, prediction)) = next else {
            return Ok(None);
        };
        let prediction = prediction.map_err(errors::nn)?;
        let size = prediction.image.as_ref().map_or((0, 0), |image| image.dimensions());
        Ok(Some((index, predicted(py, &prediction, &self.pose, size)?)))
    }
}
