//! The rotation and blur fixtures (`reference/fixtures/rotate`, made by
//! `reference/rotate_fixture.py`): openpifpaf's inputs and outputs, and how to compare images.

use std::path::{Path, PathBuf};

use image::RgbImage;
use ndarray::Array3;
use serde_json::Value;

/// The fixture folder.
fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/rotate")
}

/// A `(H, W, 3)` 8-bit `.npy` image.
fn read_image(path: &Path) -> RgbImage {
    let array: Array3<u8> = ndarray_npy::read_npy(path).unwrap();
    let (h, w, _) = array.dim();
    RgbImage::from_fn(w as u32, h as u32, |x, y| image::Rgb([0, 1, 2].map(|c| array[[y as usize, x as usize, c]])))
}

/// The cases of one `kind` (`rotate`, `blur`, `hblur`).
pub fn cases(kind: &str) -> Vec<Value> {
    let text = std::fs::read_to_string(fixtures().join("cases.json")).unwrap();
    let cases: Vec<Value> = serde_json::from_str(&text).unwrap();
    cases.into_iter().filter(|c| c["kind"] == kind).collect()
}

/// A case's input image.
pub fn input(case: &Value) -> RgbImage {
    read_image(&fixtures().join(format!("{}.npy", case["input"].as_str().unwrap())))
}

/// openpifpaf's output image of a case.
pub fn expected(case: &Value) -> RgbImage {
    read_image(&fixtures().join(format!("{}.npy", case["name"].as_str().unwrap())))
}

/// The largest difference of two images' channels, and the share of channels that differ.
pub fn compare(ours: &RgbImage, theirs: &RgbImage) -> (u8, f64) {
    assert_eq!(ours.dimensions(), theirs.dimensions());
    let pairs = ours.as_raw().iter().zip(theirs.as_raw());
    let differences: Vec<u8> = pairs.map(|(a, b)| a.abs_diff(*b)).collect();
    let differing = differences.iter().filter(|&&d| d > 0).count();
    (differences.iter().copied().max().unwrap_or(0), differing as f64 / differences.len() as f64)
}
