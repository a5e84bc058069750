//! Beyond humans: the ApolloCar3D detection rate and mean pixel error (openpifpaf's
//! `MeanPixelError`, OpenPifPaf paper Table IV) on hand-computed cases and against openpifpaf
//! itself, and the keypoint AP of cars and animals against pycocotools, on the synthetic
//! ApolloCar3D- and Animal-Pose-style sets of `reference/fixtures/apollo-animal` (made by
//! `reference/apollo_animal_fixture.py`).

use std::path::{Path, PathBuf};

use pifpaf::annotation::CocoKeypointResult;
use pifpaf::eval::apollo::{PixelErrorParams, PixelErrorStats, evaluate_pixel_error, evaluate_pixel_error_file};
use pifpaf::eval::{KeypointEvalParams, KeypointStats, evaluate_keypoints_file};
use pifpaf::metadata::Dataset;
use serde_json::{Value, json};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/apollo-animal")
}

fn reference() -> Value {
    let path = fixtures().join("stats.json");
    serde_json::from_slice(&std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// A file `name` in a fresh temp dir, removed when the returned guard drops.
fn scratch(name: &str, contents: &Value) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::Builder::new().prefix(&format!("pifpaf-apollo-animal-{name}-")).tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, serde_json::to_vec(contents).unwrap()).unwrap();
    (dir, path)
}

/// `n` keypoints, `[x, y, v]` flat: `v = 2` at `labelled`, `[0, 0, 0]` elsewhere.
fn keypoints(n: usize, labelled: &[(usize, [f32; 2])], v: f32) -> Vec<f32> {
    let mut out = vec![0.0; 3 * n];
    for &(k, [x, y]) in labelled {
        out[3 * k..3 * k + 3].copy_from_slice(&[x, y, v]);
    }
    out
}

/// A car annotation in ApolloCar3D's converted format.
fn car(id: u64, image_id: u64, bbox: [f32; 4], kps: Vec<f32>) -> Value {
    let n_labelled = kps.chunks(3).filter(|p| p[2] > 0.0).count();
    json!({"id": id, "image_id": image_id, "category_id": 1, "iscrowd": 0, "bbox": bbox,
           "area": bbox[2] * bbox[3], "num_keypoints": n_labelled, "keypoints": kps, "segmentation": []})
}

fn ground_truth(dataset: Dataset, annotations: Vec<Value>) -> Value {
    let pose = dataset.pose();
    let images: Vec<Value> =
        (1..=3).map(|id| json!({"id": id, "width": 3384, "height": 2710, "file_name": format!("{id}.jpg")})).collect();
    json!({
        "images": images,
        "annotations": annotations,
        "categories": [{"id": 1, "name": "car", "supercategory": "car", "keypoints": pose.keypoints,
                        "skeleton": pose.skeleton_one_based()},
                       {"id": 2, "name": "person"}],
    })
}

fn result(image_id: u64, kps: Vec<f32>) -> CocoKeypointResult {
    CocoKeypointResult { image_id, category_id: 1, keypoints: kps, score: 0.5, bbox: None }
}

/// `[x, y, 0.9]` at `offsets[k]` from the labelled keypoint `k`.
fn near(n: usize, labelled: &[(usize, [f32; 2])], offsets: &[[f32; 2]]) -> Vec<f32> {
    let moved: Vec<(usize, [f32; 2])> =
        labelled.iter().zip(offsets).map(|(&(k, [x, y]), [dx, dy])| (k, [x + dx, y + dy])).collect();
    keypoints(n, &moved, 0.9)
}

/// Three images of 24-keypoint cars, by hand:
///
/// * image 1, car A: box 368 x 184 (crop scale 1 in x, 2 in y), five labelled keypoints.
///   Its prediction is off by (3, 4), (0, 6), (10, 0), (12, 0) and misses the fifth, which a
///   false-positive pose has 2 px away. Distances 5, 6, 10, 12, 2: three detected (10 is not);
///   scaled (3, 8), (0, 12), (10, 0), (12, 0), (2, 0): two.
/// * image 1, car B: box 736 x 368 (scale 0.5, 1), four keypoints off by (9, 0), (15, 0),
///   (0, 9.5), (30, 40): two detected; scaled 4.5, 7.5, 9.5, 50: three, one of them 15 px off.
/// * image 1, car C: three labelled keypoints, too few to score, a prediction on each.
/// * image 1: a person (category 2) exactly on car A's keypoints, which must not count.
/// * image 2, car D: no prediction, only openpifpaf's placeholder: not counted.
/// * image 3, car E: missed, another pose 120 px off in x (box 3680 wide: scaled 12): four
///   keypoints, none detected.
///
/// 13 keypoints, 5 detected (5 + 6 + 2 + 9 + 9.5 = 31.5 px), 5 at scale (unscaled
/// 5 + 2 + 9 + 15 + 9.5 = 40.5 px).
#[test]
fn detection_rate_of_hand_computed_24_keypoint_cars() {
    let n = 24;
    let a = [(0, [200.0, 200.0]), (3, [300.0, 200.0]), (7, [400.0, 200.0]), (12, [200.0, 250.0]), (23, [300.0, 250.0])];
    let b = [(1, [1100.0, 1100.0]), (2, [1200.0, 1100.0]), (5, [1300.0, 1100.0]), (6, [1400.0, 1100.0])];
    let c = [(4, [2000.0, 600.0]), (8, [2050.0, 600.0]), (9, [2100.0, 600.0])];
    let d = [(0, [500.0, 500.0]), (1, [550.0, 500.0]), (2, [600.0, 500.0]), (3, [650.0, 500.0]), (4, [700.0, 500.0])];
    let e = [(10, [900.0, 900.0]), (11, [950.0, 900.0]), (13, [1000.0, 900.0]), (14, [1050.0, 900.0])];
    let gt = ground_truth(
        Dataset::APOLLOCAR_24,
        vec![
            car(11, 1, [100.0, 100.0, 368.0, 184.0], keypoints(n, &a, 2.0)),
            car(12, 1, [1000.0, 1000.0, 736.0, 368.0], keypoints(n, &b, 2.0)),
            car(13, 1, [1900.0, 500.0, 368.0, 368.0], keypoints(n, &c, 2.0)),
            car(21, 2, [400.0, 400.0, 368.0, 368.0], keypoints(n, &d, 2.0)),
            car(31, 3, [800.0, 800.0, 3680.0, 368.0], keypoints(n, &e, 2.0)),
        ],
    );
    let (_gt_dir, gt) = scratch("hand-24.json", &gt);

    let pose_a = near(n, &a[..4], &[[3.0, 4.0], [0.0, 6.0], [10.0, 0.0], [12.0, 0.0]]);
    let false_positive = keypoints(n, &[(23, [302.0, 250.0]), (20, [3000.0, 2000.0])], 0.3);
    let pose_b = near(n, &b, &[[9.0, 0.0], [15.0, 0.0], [0.0, 9.5], [30.0, 40.0]]);
    let pose_c = near(n, &c, &[[0.0, 0.0]; 3]);
    let person = CocoKeypointResult { category_id: 2, ..result(1, keypoints(n, &a, 0.9)) };
    let placeholder = result(2, vec![0.0; 3 * n]);
    let pose_e = near(n, &e, &[[120.0, 0.0]; 4]);
    let results = [
        result(1, pose_a),
        result(1, false_positive),
        result(1, pose_b),
        result(1, pose_c),
        person,
        placeholder,
        result(3, pose_e),
    ];

    let stats = evaluate_pixel_error(&gt, &results, &PixelErrorParams::for_dataset(Dataset::APOLLOCAR_24)).unwrap();
    assert_eq!((stats.keypoints, stats.detected, stats.detected_scaled), (13, 5, 5), "{stats:?}");
    assert_eq!((stats.images, stats.images_without_predictions), (2, 1), "{stats:?}");
    let want = [31.5 / 5.0, 40.5 / 5.0, 100.0 * 5.0 / 13.0, 100.0 * 5.0 / 13.0];
    for ((got, want), label) in stats.stats().iter().zip(want).zip(PixelErrorStats::TEXT_LABELS) {
        assert!((got - want).abs() < 1e-12, "{label} = {got}, by hand {want}");
    }
    println!("hand-computed 24-keypoint cars:\n{stats}");
}

/// One 66-keypoint car (box 736 x 368: scale 0.5, 1) labelled at the last six keypoints,
/// predicted 2, 4, 8, 11, 16 and 30 px off in x: three detected (14 px), scaled 1 to 15 px
/// five (41 px unscaled).
#[test]
fn detection_rate_of_a_hand_computed_66_keypoint_car() {
    let n = 66;
    let labelled: Vec<(usize, [f32; 2])> = (60..66).map(|k| (k, [100.0 + 40.0 * (k - 60) as f32, 700.0])).collect();
    let gt =
        ground_truth(Dataset::APOLLOCAR_66, vec![car(1, 1, [50.0, 600.0, 736.0, 368.0], keypoints(n, &labelled, 2.0))]);
    let (_gt_dir, gt) = scratch("hand-66.json", &gt);
    let offsets = [2.0, 4.0, 8.0, 11.0, 16.0, 30.0].map(|dx| [dx, 0.0]);
    let (_predictions_dir, predictions) =
        scratch("hand-66-predictions.json", &serde_json::to_value([result(1, near(n, &labelled, &offsets))]).unwrap());

    let stats = evaluate_pixel_error_file(&gt, &predictions, &PixelErrorParams::default()).unwrap();
    assert_eq!((stats.keypoints, stats.detected, stats.detected_scaled), (6, 3, 5), "{stats:?}");
    let want = [14.0 / 3.0, 41.0 / 5.0, 50.0, 100.0 * 5.0 / 6.0];
    for (got, want) in stats.stats().iter().zip(want) {
        assert!((got - want).abs() < 1e-12, "{stats:?}: want {want}");
    }
    // The 24-keypoint reading of the same file is refused, naming it.
    let err = evaluate_pixel_error_file(&gt, &predictions, &PixelErrorParams::for_dataset(Dataset::APOLLOCAR_24))
        .unwrap_err()
        .to_string();
    assert!(err.contains(&gt.display().to_string()), "{err}");
}

#[test]
fn detection_rate_matches_openpifpaf_mean_pixel_error() {
    let reference = reference();
    for (case, dataset) in [("apollo-24", Dataset::APOLLOCAR_24), ("apollo-66", Dataset::APOLLOCAR_66)] {
        let want = &reference[case]["pixel_error"];
        let labels: Vec<String> = serde_json::from_value(want["text_labels"].clone()).unwrap();
        assert_eq!(labels, PixelErrorStats::TEXT_LABELS);
        let stats = evaluate_pixel_error_file(
            &fixtures().join(case).join("ground_truth.json"),
            &fixtures().join(case).join("predictions.json"),
            &PixelErrorParams::for_dataset(dataset),
        )
        .unwrap();
        let counts = [stats.keypoints, stats.detected, stats.detected_scaled];
        let want_counts = ["keypoints", "detected", "detected_scaled"].map(|k| want[k].as_u64().unwrap() as usize);
        assert_eq!(counts, want_counts, "{case}");
        let want_stats: Vec<f64> = serde_json::from_value(want["stats"].clone()).unwrap();
        for ((got, want), label) in stats.stats().iter().zip(&want_stats).zip(PixelErrorStats::TEXT_LABELS) {
            assert!((got - want).abs() <= 1e-9, "{case}: {label} = {got}, openpifpaf has {want}");
        }
        assert!(stats.images_without_predictions > 0, "{case}: the fixture has an image without predictions");
        let worst = stats.stats().iter().zip(&want_stats).map(|(g, w)| (g - w).abs()).fold(0.0, f64::max);
        println!("{case} matches openpifpaf's MeanPixelError (max |diff| {worst:e}):\n{stats}");
    }
}

#[test]
fn keypoint_ap_matches_pycocotools() {
    let reference = reference();
    for (case, dataset) in
        [("apollo-24", Dataset::APOLLOCAR_24), ("apollo-66", Dataset::APOLLOCAR_66), ("animal", Dataset::ANIMALPOSE)]
    {
        let want = &reference[case];
        let params = KeypointEvalParams::default().with_f32_sigmas(dataset.pose().sigmas);
        let sigmas: Vec<f64> = serde_json::from_value(want["sigmas"].clone()).unwrap();
        assert_eq!(params.sigmas.as_deref(), Some(&sigmas[..]), "{case}: the plugin's sigmas");

        // openpifpaf's converted files as they are: crowds with `keypoints: []`, animals' category
        // without keypoint names
        let gt = fixtures().join(case).join("ground_truth.json");
        let stats = evaluate_keypoints_file(&gt, &fixtures().join(case).join("predictions.json"), &params)
            .unwrap_or_else(|e| panic!("{case}: {e}"));
        let want_stats: Vec<f64> = serde_json::from_value(want["coco_stats"].clone()).unwrap();
        for ((got, want), name) in stats.stats.iter().zip(&want_stats).zip(KeypointStats::NAMES) {
            assert!((got - want).abs() <= 1e-9, "{case}: {name} = {got}, pycocotools has {want}");
        }
        let worst = stats.stats.iter().zip(&want_stats).map(|(g, w)| (g - w).abs()).fold(0.0, f64::max);
        println!(
            "{case} keypoint AP matches pycocotools (max |diff| {worst:e}): AP {:.4}, AR {:.4}",
            stats.ap(),
            stats.stats[5]
        );
    }
}
