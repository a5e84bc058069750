//! The CrowdPose evaluation against xtcocotools' `COCOeval(gt, dt, 'keypoints_crowd', sigmas,
//! use_area=False)` on coco-mini people re-labelled to CrowdPose's 14 keypoints
//! (`reference/fixtures/crowdpose`, made by `reference/crowdpose_fixture.py`): crowds,
//! `num_keypoints == 0` people with labelled keypoints, COCO `area` fields that must be
//! ignored, images in all three crowd-index groups (the 0.2 and 0.8 boundaries included),
//! predictions with and without boxes, zero-confidence poses on ground truths, and more than
//! 20 poses on one image. The fixture script checks that each of those rules, reversed,
//! changes xtcocotools' numbers.

use std::path::{Path, PathBuf};

use pifpaf::eval::crowdpose::{CrowdPoseEvaluator, CrowdPoseStats, evaluate_crowdpose_file};
use pifpaf::eval::{KeypointEvalParams, evaluate_keypoints_file};
use serde_json::Value;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/crowdpose")
}

fn reference() -> Value {
    let path = fixtures().join("stats.json");
    serde_json::from_slice(&std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

fn reference_stats() -> [f64; 9] {
    let stats: Vec<f64> = serde_json::from_value(reference()["stats"].clone()).unwrap();
    stats.try_into().unwrap()
}

#[test]
fn the_nine_stats_match_xtcocotools() {
    let reference = reference();
    let names: Vec<String> = serde_json::from_value(reference["names"].clone()).unwrap();
    assert_eq!(names, CrowdPoseStats::NAMES);
    let want = reference_stats();

    let stats = evaluate_crowdpose_file(
        &fixtures().join("ground_truth.json"),
        &fixtures().join("predictions.json"),
        &KeypointEvalParams::crowdpose(),
    )
    .unwrap();
    for ((got, want), name) in stats.stats.iter().zip(want).zip(CrowdPoseStats::NAMES) {
        assert!((got - want).abs() <= 1e-6, "{name} = {got}, xtcocotools has {want}");
    }
    let line: Vec<String> = CrowdPoseStats::NAMES.iter().zip(stats.stats).map(|(n, v)| format!("{n} {v:.4}")).collect();
    let worst = stats.stats.iter().zip(want).map(|(g, w)| (g - w).abs()).fold(0.0, f64::max);
    println!("crowdpose fixture matches xtcocotools (max |diff| {worst:e}): {}", line.join(", "));
}

#[test]
fn sigmas_and_groups_are_the_fixtures() {
    let reference = reference();
    let sigmas: Vec<f64> = serde_json::from_value(reference["sigmas"].clone()).unwrap();
    let evaluator =
        CrowdPoseEvaluator::new(&fixtures().join("ground_truth.json"), &KeypointEvalParams::crowdpose()).unwrap();
    assert_eq!(evaluator.sigmas(), sigmas);
    let sizes: Vec<usize> = evaluator.groups().iter().map(Vec::len).collect();
    let groups = &reference["groups"];
    let want: Vec<usize> = ["easy", "medium", "hard"].iter().map(|g| groups[g].as_u64().unwrap() as usize).collect();
    assert_eq!(sizes, want);
}

/// pycocotools' rules (COCO `area`, every detection kept) on the same files give other numbers,
/// so matching xtcocotools is not a matter of the fixture being insensitive.
#[test]
fn the_coco_rules_score_the_fixture_differently() {
    let coco = evaluate_keypoints_file(
        &fixtures().join("ground_truth.json"),
        &fixtures().join("predictions.json"),
        &KeypointEvalParams::crowdpose(),
    )
    .unwrap();
    let want = reference_stats();
    assert!((coco.ap() - want[0]).abs() > 1e-3, "COCO AP {} vs CrowdPose AP {}", coco.ap(), want[0]);
}
