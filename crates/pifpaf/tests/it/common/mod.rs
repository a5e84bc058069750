//! Helpers shared by the integration tests of the core crate.

use ndarray::Array4;
use pifpaf::encoder::GroundTruth;
use serde_json::Value;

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

/// An annotation of an encoder fixture (`keypoints`, `bbox`, `iscrowd`).
pub fn ground_truth(a: &Value) -> GroundTruth {
    let floats = |v: &Value| v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect::<Vec<_>>();
    GroundTruth {
        keypoints: a["keypoints"].as_array().unwrap().iter().map(|k| floats(k).try_into().unwrap()).collect(),
        bbox: floats(&a["bbox"]).try_into().unwrap(),
        iscrowd: a["iscrowd"].as_u64().unwrap() != 0,
    }
}

/// The `.json` case files of a fixture folder, in name order.
pub fn json_cases(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut cases: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    cases.sort();
    cases
}
