//! pifpaf for Python: the native module `pifpaf_rs._native` behind the `pifpaf_rs` package
//! (crates/pifpaf-py/python), which gives openpifpaf's API — `Predictor`, `Annotation`,
//! `decode` for fields computed by any runtime, tracking, the metrics — on the Rust
//! implementation. Every call releases the GIL while Rust works; errors are Python exceptions
//! carrying the Rust message ([`errors`]).

mod annotation;
mod decode;
mod errors;
mod image;
mod metrics;
mod options;
mod predictor;
mod tracker;

use pyo3::prelude::*;

/// The native module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<annotation::PyAnnotation>()?;
    m.add_class::<decode::Decoder>()?;
    m.add_class::<decode::FieldTracker>()?;
    m.add_class::<predictor::NativePredictor>()?;
    m.add_class::<predictor::PredictionStream>()?;
    m.add_class::<tracker::NativeTracker>()?;
    m.add_function(wrap_pyfunction!(decode::decode, m)?)?;
    m.add_function(wrap_pyfunction!(image::read_image, m)?)?;
    m.add_function(wrap_pyfunction!(image::decode_image, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::eval_coco, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::eval_crowdpose, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::eval_wholebody, m)?)?;
    Ok(())
}
