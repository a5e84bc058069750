//! The library's evaluation loop against `python -m openpifpaf.eval` on
//! `reference/fixtures/eval` (twelve coco-mini train images and the detector fixture, as the
//! CLI's `eval` test): the same images, stats within 0.005, one result or placeholder per
//! image and at most 20 poses each. On the CPU whatever `PIFPAF_TEST_DEVICE` says: the loop does
//! not depend on the device, and the network's parity on other devices is tested elsewhere.

use std::collections::HashMap;
use std::path::Path;

use pifpaf::metadata::Dataset;
use pifpaf_nn::evaluator::MAX_PER_IMAGE;
use pifpaf_nn::{DeviceName, Evaluator, EvaluatorConfig, LoadOptions, Network};
use serde_json::Value;

#[test]
fn the_evaluator_scores_as_openpifpaf_eval() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let fixture = root.join("reference/fixtures/eval");
    let checkpoint = root.join("../shared/reference/fixtures/detector/shufflenetv2k16-detector.pkl");
    let device = DeviceName::Cpu.device().unwrap();
    let network = Network::from_checkpoint(&checkpoint, &device, LoadOptions::default()).unwrap();
    let config = EvaluatorConfig {
        annotations: fixture.join("annotations.json"),
        image_dir: fixture.join("images"),
        long_edge: None,
        ..EvaluatorConfig::new(Dataset::COCOKP).unwrap()
    };
    let evaluator = Evaluator::new(network, &config).unwrap();
    let mut calls = Vec::new();
    let evaluated = evaluator.evaluate(&mut |done, total| calls.push((done, total))).unwrap();

    let reference: Value =
        serde_json::from_str(&std::fs::read_to_string(fixture.join("openpifpaf.stats.json")).unwrap()).unwrap();
    assert_eq!(evaluated.n_images as u64, reference["n_images"].as_u64().unwrap());
    assert_eq!(calls, (1..=evaluated.n_images).map(|done| (done, evaluated.n_images)).collect::<Vec<_>>());
    assert_eq!(evaluated.names.len(), 10);
    let reference_stats: Vec<f64> =
        reference["stats"].as_array().unwrap().iter().map(|s| s.as_f64().unwrap()).collect();
    assert!(reference_stats[0] > 0.05, "the fixture should find people: {reference_stats:?}");
    for (i, (a, b)) in evaluated.stats.iter().zip(&reference_stats).enumerate() {
        assert!((a - b).abs() <= 0.005, "stat {i}: ours {a}, openpifpaf {b}");
    }
    let mut per_image: HashMap<u64, usize> = HashMap::new();
    for result in &evaluated.results {
        *per_image.entry(result.image_id).or_default() += 1;
    }
    assert_eq!(per_image.len(), evaluated.n_images, "every image has a pose or the placeholder");
    assert!(per_image.values().all(|&n| (1..=MAX_PER_IMAGE).contains(&n)));

    // a tracking dataset is not evaluated image by image
    assert!(EvaluatorConfig::new(Dataset::POSETRACK).is_err());
}
