//! Keyword arguments as the decoder's options ([`DecoderOptions`], by openpifpaf's names):
//! `seed_threshold=0.5`, `force_complete_pose=True`, `connection_method="max"`, ...

use pifpaf::decoder::DecoderOptions;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString};
use serde_json::{Map, Value};

/// The options in `kwargs`; an unknown name or a value of the wrong kind is a `ValueError`
/// naming it.
pub fn decoder_options(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<DecoderOptions> {
    let mut options = Map::new();
    for (name, value) in kwargs.into_iter().flat_map(|kwargs| kwargs.iter()) {
        let name: String = name.extract()?;
        let json = if value.is_none() {
            Value::Null
        } else if value.is_instance_of::<PyBool>() {
            Value::Bool(value.extract()?)
        } else if value.is_instance_of::<PyInt>() {
            Value::from(value.extract::<i64>()?)
        } else if value.is_instance_of::<PyFloat>() {
            serde_json::Number::from_f64(value.extract()?)
                .map(Value::Number)
                .ok_or_else(|| PyValueError::new_err(format!("decoder option {name}: not a finite number")))?
        } else if value.is_instance_of::<PyString>() {
            Value::String(value.extract()?)
        } else {
            let kind = value.get_type().name()?;
            return Err(PyTypeError::new_err(format!("decoder option {name}: a {kind}, not a number, bool or str")));
        };
        // each option alone first, so that an error names it
        serde_json::from_value::<DecoderOptions>(Value::Object(Map::from_iter([(name.clone(), json.clone())])))
            .map_err(|e| PyValueError::new_err(format!("decoder option {name}: {e}")))?;
        options.insert(name, json);
    }
    serde_json::from_value(Value::Object(options)).map_err(|e| PyValueError::new_err(format!("decoder options: {e}")))
}
