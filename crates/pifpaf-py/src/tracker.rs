//! The native half of `pifpaf_rs.Tracker`: a network and a tracking decoder over the frames of
//! one sequence (openpifpaf `video` with `trackingpose` for a tracking network such as
//! `tshufflenetv2k16`, `posesimilarity` for others).

use std::sync::{Arc, Mutex, PoisonError};

use pifpaf::preprocess::Preprocess;
use pifpaf_nn::{DeviceName, LoadOptions, Network, Tracker, TrackerConfig, zoo};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::annotation::{PoseInfo, PyAnnotation, meta};
use crate::{errors, image, options};

/// A network, its preprocessing and a tracking decoder, with the tracks of the sequence.
#[pyclass(frozen, module = "pifpaf_rs._native")]
pub struct NativeTracker {
    tracker: Mutex<Tracker>,
    pose: Arc<PoseInfo>,
}

#[pymethods]
impl NativeTracker {
    #[new]
    #[pyo3(signature = (checkpoint, device = "cpu", long_edge = None, decoder = None))]
    fn new(
        py: Python<'_>,
        checkpoint: String,
        device: &str,
        long_edge: Option<u32>,
        decoder: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let device: DeviceName = device.parse().map_err(errors::nn)?;
        let cif_caf = options::decoder_options(decoder)?.config();
        let config = TrackerConfig { cif_caf: cif_caf.clone(), ..TrackerConfig::default() };
        let (tracker, pose) = py
            .detach(|| -> pifpaf_nn::Result<_> {
                let device = device.device()?;
                let path = zoo::resolve(&checkpoint, &mut |_, _| {})?;
                let network = Network::from_checkpoint(&path, &device, LoadOptions::default())?;
                let pose = PoseInfo::of(network.decoder(cif_caf, false)?.decoder());
                let preprocess = Preprocess::predictor(long_edge, 1)?;
                Ok((Tracker::new(network, preprocess, &config)?, pose))
            })
            .map_err(errors::nn)?;
        Ok(Self { tracker: Mutex::new(tracker), pose })
    }

    /// The next frame's tracked poses in its pixels (H x W x 3 uint8): `(annotations, meta)`.
    fn numpy_image<'py>(
        &self,
        py: Python<'py>,
        frame: &Bound<'py, PyAny>,
    ) -> PyResult<(Vec<PyAnnotation>, Bound<'py, PyDict>)> {
        let array = image::from_numpy(py, frame)?;
        let frame = array.image()?;
        let poses = py
            .detach(|| self.tracker.lock().unwrap_or_else(PoisonError::into_inner).track(&frame))
            .map_err(errors::nn)?;
        let annotations = poses.iter().map(|p| PyAnnotation::new(py, &p.annotation, &self.pose, Some(p.track_id)));
        let identity = pifpaf::preprocess::InverseTransform::default();
        Ok((annotations.collect(), meta(py, &identity, frame.dimensions())?))
    }

    /// Starts a new sequence.
    fn reset(&self) {
        self.tracker.lock().unwrap_or_else(PoisonError::into_inner).reset();
    }
}
