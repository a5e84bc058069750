//! Images in and out of numpy: an H x W x 3 uint8 array as an RGB image (checked; read where
//! it lies when it is C-contiguous, else copied once), and images decoded by pifpaf's reader
//! (libjpeg-turbo, pixel-equal to Pillow's).

use numpy::{PyArray3, PyReadonlyArray3, PyUntypedArrayMethods};
use pifpaf::image::{ImageBuffer, Rgb, RgbImage};
use pifpaf::limits::MAX_IMAGE_SIDE;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::errors;

/// An H x W x 3 uint8 array's pixels: read where they lie when the array is C-contiguous,
/// else copied once.
pub enum ImageArray<'py> {
    Shared(PyReadonlyArray3<'py, u8>),
    Copied(RgbImage),
}

impl ImageArray<'_> {
    /// The pixels as an image, borrowed (the array's, or the copy's).
    pub fn image(&self) -> PyResult<ImageBuffer<Rgb<u8>, &[u8]>> {
        let (pixels, [height, width]) = match self {
            Self::Shared(array) => {
                let pixels = array.as_slice().map_err(|e| PyValueError::new_err(format!("image: {e}")))?;
                (pixels, [array.shape()[0], array.shape()[1]])
            }
            Self::Copied(image) => (image.as_raw().as_slice(), [image.height() as usize, image.width() as usize]),
        };
        ImageBuffer::from_raw(width as u32, height as u32, pixels)
            .ok_or_else(|| PyValueError::new_err("image: pixel buffer does not match its size"))
    }
}

/// `array` as an image: an H x W x 3 uint8 array (any strides), each side 1 to
/// [`MAX_IMAGE_SIDE`]. A wrong type or dtype is a `TypeError`, a wrong shape a `ValueError`.
pub fn from_numpy<'py>(py: Python<'py>, array: &Bound<'py, PyAny>) -> PyResult<ImageArray<'py>> {
    let Ok(array) = array.extract::<PyReadonlyArray3<'py, u8>>() else {
        let described = match (array.getattr("dtype"), array.getattr("shape")) {
            (Ok(dtype), Ok(shape)) => format!("an array of dtype {dtype} and shape {shape}"),
            _ => format!("a {}", array.get_type().name()?),
        };
        return Err(PyTypeError::new_err(format!("image: expected an H x W x 3 uint8 numpy array, got {described}")));
    };
    let &[height, width, 3] = array.shape() else {
        return Err(PyValueError::new_err(format!(
            "image: expected an H x W x 3 uint8 array, got shape {:?}",
            array.shape()
        )));
    };
    let side = |n: usize| (1..=MAX_IMAGE_SIDE as usize).contains(&n);
    if !side(height) || !side(width) {
        return Err(PyValueError::new_err(format!(
            "image: {width} x {height} pixels, each side must be 1 to {MAX_IMAGE_SIDE}"
        )));
    }
    if array.is_c_contiguous() {
        return Ok(ImageArray::Shared(array));
    }
    let view = array.as_array();
    let pixels = py.detach(|| view.iter().copied().collect());
    RgbImage::from_raw(width as u32, height as u32, pixels)
        .map(ImageArray::Copied)
        .ok_or_else(|| PyValueError::new_err("image: pixel buffer does not match its size"))
}

/// `image` as an H x W x 3 uint8 array.
pub fn to_numpy<'py>(py: Python<'py>, image: RgbImage) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let (width, height) = image.dimensions();
    let array = ndarray::Array3::from_shape_vec((height as usize, width as usize, 3), image.into_raw())
        .map_err(|e| PyValueError::new_err(format!("image: {e}")))?;
    Ok(PyArray3::from_owned_array(py, array))
}

/// Reads an image file as pifpaf and openpifpaf do (JPEG through libjpeg-turbo, as Pillow):
/// an H x W x 3 uint8 array.
#[pyfunction]
pub fn read_image<'py>(py: Python<'py>, path: std::path::PathBuf) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let image = py.detach(|| pifpaf::preprocess::read_image(&path)).map_err(errors::core)?;
    to_numpy(py, image)
}

/// Decodes an encoded image (JPEG, PNG) held in `data`; `name` appears in errors.
#[pyfunction]
#[pyo3(signature = (data, name = "image"))]
pub fn decode_image<'py>(py: Python<'py>, data: &[u8], name: &str) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let image = py.detach(|| pifpaf::preprocess::decode_image(data, name.as_ref())).map_err(errors::core)?;
    to_numpy(py, image)
}
