//! Helpers shared by the integration tests of the core crate.
#![allow(dead_code)] // each test binary uses its own subset

use ndarray::Array4;

/// Asserts NaN where `expected` is NaN, within 1e-5 elsewhere, and at least one cell of
/// intensity 1; returns the number of cells of intensity 1.
pub fn assert_targets(ours: &Array4<f32>, expected: &Array4<f32>, what: &str) -> usize {
    assert_eq!(ours.dim(), expected.dim(), "{what}");
    let mut encoded = 0;
    for ((index, a), b) in ours.indexed_iter().zip(expected.iter()) {
        assert!((a.is_nan() && b.is_nan()) || (a - b).abs() <= 1e-5, "{what} at {index:?}: ours {a}, openpifpaf {b}");
        encoded += usize::from(index.1 == 0 && *b == 1.0);
    }
    assert!(encoded > 0, "{what}: nothing encoded");
    encoded
}
