//! `pifpaf eval` against `python -m openpifpaf.eval` on `reference/fixtures/eval` (made by
//! `reference/eval_fixture.py`: twelve coco-mini train images at long edge 321 and the detector
//! fixture's checkpoint): the same images, the same number of predictions, and all ten COCO
//! stats within 0.005.

use crate::common::{pifpaf, posetrack_sequence, shared, temp_dir};

use std::path::{Path, PathBuf};

use serde_json::Value;

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/eval")
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

fn eval(out: &Path, extra: &[&str]) -> std::process::Output {
    let checkpoint = shared().join("reference/fixtures/detector/shufflenetv2k16-detector.pkl");
    let (annotations, images) = (fixture().join("annotations.json"), fixture().join("images"));
    let mut args = vec![
        "eval",
        "--checkpoint",
        checkpoint.to_str().unwrap(),
        "--cocokp-val-annotations",
        annotations.to_str().unwrap(),
        "--cocokp-val-image-dir",
        images.to_str().unwrap(),
        "--coco-eval-long-edge",
        "0",
        "--output",
        out.to_str().unwrap(),
        "-q",
    ];
    args.extend_from_slice(extra);
    pifpaf(&args)
}

#[test]
fn eval_matches_openpifpaf_eval() {
    let tmp = temp_dir("eval");
    let dir = tmp.path();
    let out = dir.join("detector");
    let output = eval(&out, &["--write-predictions"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("Average Precision  (AP) @[ IoU=0.50:0.95 | area=   all | maxDets= 20 ]"), "{stdout}");
    assert!(stdout.contains("time per image: decoder ="), "{stdout}");

    let reference = read_json(&fixture().join("openpifpaf.stats.json"));
    let ours = read_json(&PathBuf::from(format!("{}.stats.json", out.display())));
    assert_eq!(ours["n_images"], reference["n_images"]);
    assert_eq!(ours["text_labels"].as_array().unwrap().len(), 10);
    let stats = |v: &Value| v["stats"].as_array().unwrap().iter().map(|s| s.as_f64().unwrap()).collect::<Vec<_>>();
    let (ours_stats, reference_stats) = (stats(&ours), stats(&reference));
    assert!(reference_stats[0] > 0.05, "the fixture should find people: {reference_stats:?}");
    for (i, (a, b)) in ours_stats.iter().zip(&reference_stats).enumerate() {
        assert!((a - b).abs() <= 0.005, "stat {i}: ours {a}, openpifpaf {b}");
    }
    let predictions = |path: &Path| read_json(path).as_array().unwrap().len();
    assert_eq!(
        predictions(&PathBuf::from(format!("{}.pred.json", out.display()))),
        predictions(&fixture().join("openpifpaf.pred.json"))
    );

    // as openpifpaf, an existing result is not recomputed
    let again = eval(&out, &[]);
    assert!(again.status.success());
    assert!(String::from_utf8_lossy(&again.stdout).contains("exists already"));
}

#[test]
fn eval_n_images_and_bad_inputs() {
    let tmp = temp_dir("eval-inputs");
    let dir = tmp.path();
    let out = dir.join("three");
    let output = eval(&out, &["--eval-n-images", "3", "--json"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(read_json(&PathBuf::from(format!("{}.stats.json", out.display())))["n_images"], 3);
    let stdout = String::from_utf8_lossy(&output.stdout);
    let last: Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(last["stats"].as_array().unwrap().len(), 10, "{stdout}");

    let missing = dir.join("missing.json");
    let checkpoint = shared().join("reference/fixtures/detector/shufflenetv2k16-detector.pkl");
    let output = pifpaf(&[
        "eval",
        "--checkpoint",
        checkpoint.to_str().unwrap(),
        "--val-annotations",
        missing.to_str().unwrap(),
        "--output",
        dir.join("x").to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains("missing.json") && !stderr.contains("panicked"), "{stderr}");
}

#[test]
fn eval_coco_takes_sigmas_in_place_of_the_datasets() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/apollo-animal/animal");
    let (gt, predictions) = (dir.join("ground_truth.json"), dir.join("predictions.json"));
    let (gt, predictions) = (gt.to_str().unwrap(), predictions.to_str().unwrap());
    let stats = |extra: &[&str]| {
        let mut args = vec!["eval-coco", "--gt", gt, "--predictions", predictions, "--json"];
        args.extend_from_slice(extra);
        let output = pifpaf(&args);
        (output.status.success(), String::from_utf8_lossy(&output.stdout).into_owned(), output.stderr)
    };
    let sigmas: Vec<String> =
        pifpaf::metadata::Dataset::ANIMALPOSE.pose().sigmas.iter().map(|s| s.to_string()).collect();
    let by_dataset = stats(&["--dataset", "animal"]);
    let by_sigmas = stats(&["--sigmas", &sigmas.join(",")]);
    assert!(by_dataset.0 && by_sigmas.0);
    assert_eq!(by_dataset.1, by_sigmas.1);
    let (ok, _, stderr) = stats(&["--sigmas", "0.1,0.2"]);
    let stderr = String::from_utf8_lossy(&stderr);
    assert!(!ok && stderr.contains("2 keypoints") && !stderr.contains("panicked"), "{stderr}");
}

/// `eval-coco --dataset wholebody` gives openpifpaf's `WholebodyMetric` numbers on
/// `reference/fixtures/wholebody` (`reference/wholebody_eval_fixture.py`).
#[test]
fn eval_coco_scores_wholebody_as_openpifpaf() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/wholebody");
    let (gt, predictions) = (dir.join("ground_truth.json"), dir.join("predictions.json"));
    let args = ["eval-coco", "--gt", gt.to_str().unwrap(), "--predictions", predictions.to_str().unwrap()];
    let output = pifpaf(&[&args[..], &["--dataset", "wholebody", "--json"]].concat());
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let ours: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let theirs: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("stats.json")).unwrap()).unwrap();
    let (ours, theirs) = (ours["stats"].as_array().unwrap(), theirs["stats"].as_array().unwrap());
    assert_eq!(ours.len(), 10);
    for (a, b) in ours.iter().zip(theirs) {
        assert!((a.as_f64().unwrap() - b.as_f64().unwrap()).abs() < 1e-9, "{ours:?} vs {theirs:?}");
    }
    // the plain COCO evaluation of the same file reads 17 keypoints and refuses 133
    let output = pifpaf(&args);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains("399 keypoint values"), "{stderr}");
}

/// `--dataset posetrack2018`: the tracking fixture network (random weights) over a PoseTrack
/// 2018 sequence made of coco-mini crops; it runs every frame, writes openpifpaf's stats (MOTA
/// and AP) and the predictions as PoseTrack 2018 files. (That right predictions score 100 is
/// `pifpaf`'s `perfect_posetrack18_predictions_score_100`.)
#[test]
fn posetrack2018_tracks_each_sequence_and_scores_it() {
    let tmp = temp_dir("eval-posetrack");
    let dir = tmp.path();
    let annotations = posetrack_sequence(dir);
    let checkpoint = shared().join("reference/fixtures/network/tshufflenetv2k16/tshufflenetv2k16.pkl");
    let out = dir.join("out");
    let pattern = annotations.join("*.json");
    let eval = |annotations: &Path, extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--dataset",
            "posetrack2018",
            "--checkpoint",
            checkpoint.to_str().unwrap(),
            "--posetrack2018-eval-annotations",
            annotations.to_str().unwrap(),
            "--posetrack2018-data-root",
            dir.to_str().unwrap(),
            "--posetrack-eval-long-edge",
            "161",
            "--output",
            out.to_str().unwrap(),
            "-q",
        ];
        args.extend_from_slice(extra);
        pifpaf(&args)
    };
    let output = eval(&pattern, &["--write-predictions"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("Average Precision (AP) metric:") && stdout.contains("(MOT) metrics:"), "{stdout}");
    let stats = read_json(&dir.join("out.stats.json"));
    assert_eq!(stats["text_labels"], serde_json::json!(["MOTA", "AP_wrists", "AP_ankles", "AP"]));
    assert_eq!(stats["stats"].as_array().unwrap().len(), 4);
    assert_eq!((stats["dataset"].as_str(), stats["n_images"].as_u64()), (Some("posetrack2018"), Some(13)));
    let predictions = read_json(&dir.join("out.posetrack/seq.json"));
    assert_eq!(predictions["images"].as_array().unwrap().len(), 13);

    // a sequence whose image is missing names it
    std::fs::remove_file(dir.join("images/seq/000005.png")).unwrap();
    let output = eval(&annotations, &["--eval-no-skip-existing"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains("000005.png"), "{stderr}");
}
