//! The Rust errors as Python exceptions, with the Rust message: a missing file is a
//! `FileNotFoundError`, another I/O failure an `OSError`, a device or run failure a
//! `RuntimeError`, and bad data (a corrupt image or checkpoint, wrong shapes, bad options) a
//! `ValueError`.

use pyo3::PyErr;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};

/// A core-crate error as its exception.
pub fn core(error: pifpaf::Error) -> PyErr {
    let message = error.to_string();
    match error {
        pifpaf::Error::Io { error, .. } if error.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(message)
        }
        pifpaf::Error::Io { .. } => PyOSError::new_err(message),
        _ => PyValueError::new_err(message),
    }
}

/// A network-crate error as its exception.
pub fn nn(error: pifpaf_nn::Error) -> PyErr {
    match error {
        pifpaf_nn::Error::Core(error) => core(error),
        error @ (pifpaf_nn::Error::Device(_) | pifpaf_nn::Error::Run { .. }) => {
            PyRuntimeError::new_err(error.to_string())
        }
        error => PyValueError::new_err(error.to_string()),
    }
}
