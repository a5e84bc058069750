//! PoseTrack metrics against poseval's on the same files:
//! `reference/fixtures/posetrack/{gt,pred}/` made by `reference/posetrack_fixture.py`, and
//! poseval's `total_MOT_metrics.json` on them, `poseval_metrics.json`; poseval's AP (and
//! tracking metrics) on those and on a set derived from their ground truth,
//! `reference/fixtures/posetrack-ap/` of this repository (`reference/posetrack_ap_fixture.py`).

use std::path::{Path, PathBuf};

use pifpaf::eval::posetrack::{
    JOINT_NAMES, NUM_JOINTS, evaluate_ap, evaluate_ap_dirs, evaluate_tracking, evaluate_tracking_dirs, load_sequences,
};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference/fixtures/posetrack")
}

#[test]
fn metrics_match_poseval() {
    let dir = fixture();
    let metrics = evaluate_tracking_dirs(&dir.join("gt"), &dir.join("pred")).unwrap();
    let want: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("poseval_metrics.json")).unwrap()).unwrap();
    let got = metrics.to_json();
    let mut compared = 0;
    let mut max_error: f64 = 0.0;
    for key in ["mota", "motp", "pre", "rec"] {
        let want = want[key].as_array().unwrap();
        assert_eq!(want.len(), NUM_JOINTS + 1, "{key}");
        for (j, w) in want.iter().enumerate() {
            let w = w.as_f64().unwrap();
            let g = got[key][j].as_f64().unwrap_or(f64::NAN);
            assert!((g - w).abs() <= 1e-6, "{key}[{j}] ({}): {g}, poseval has {w}", got["names"][j.to_string()]);
            max_error = max_error.max((g - w).abs());
            compared += 1;
        }
    }
    for (j, name) in JOINT_NAMES.iter().enumerate() {
        assert_eq!(want["names"][j.to_string()], *name);
    }
    assert_eq!(compared, 64);
    println!("{compared} numbers match poseval, largest difference {max_error:e}");
}

/// What poseval printed for the fixture (`python -m poseval.evaluate -t`).
#[test]
fn table_reads_like_poseval() {
    let dir = fixture();
    let metrics = evaluate_tracking_dirs(&dir.join("gt"), &dir.join("pred")).unwrap();
    let want = [
        r"& MOTA & MOTA & MOTA & MOTA & MOTA & MOTA & MOTA & MOTA & MOTP & Prec & Rec  \\",
        r"& Head & Shou & Elb  & Wri  & Hip  & Knee & Ankl & Total& Total& Total& Total\\",
        r"&-23.0 & 26.8 & 34.2 & 31.8 & 31.7 & 11.1 &-18.2 & 11.1 & 73.3 & 71.2 & 31.3 \\",
    ];
    assert_eq!(metrics.to_string().lines().collect::<Vec<_>>(), want);
}

/// The AP fixtures of `reference/posetrack_ap_fixture.py`: `(name, gt dir, prediction dir,
/// poseval's numbers)`, the shared set, the one derived from its ground truth, and that one
/// in PoseTrack 2018's layout.
fn ap_fixtures() -> Vec<(&'static str, PathBuf, PathBuf, serde_json::Value)> {
    let ap = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/posetrack-ap");
    let read = |name: &str| serde_json::from_slice(&std::fs::read(ap.join(name)).unwrap()).unwrap();
    vec![
        ("shared", fixture().join("gt"), fixture().join("pred"), read("shared.json")),
        ("derived", ap.join("derived/gt"), ap.join("derived/pred"), read("derived.json")),
        // the same as PoseTrack 2018 files, converted as poseval converts them
        ("derived18", ap.join("derived18/gt"), ap.join("derived18/pred"), read("derived18.json")),
    ]
}

/// `got` against poseval's `want` (null for NaN) to `tolerance`; the largest difference.
fn compare(what: &str, got: &serde_json::Value, want: &serde_json::Value, tolerance: f64) -> f64 {
    let want = want.as_array().unwrap();
    assert_eq!(want.len(), NUM_JOINTS + 1, "{what}");
    let mut max_error: f64 = 0.0;
    for (j, w) in want.iter().enumerate() {
        let (g, w) = (got[j].as_f64(), w.as_f64());
        match (g, w) {
            (Some(g), Some(w)) => {
                assert!((g - w).abs() <= tolerance, "{what}[{j}] ({}): {g}, poseval has {w}", JOINT_NAMES[j.min(14)]);
                max_error = max_error.max((g - w).abs());
            }
            (None, None) => {}
            _ => panic!("{what}[{j}]: {g:?}, poseval has {w:?}"),
        }
    }
    max_error
}

#[test]
fn ap_matches_poseval() {
    for (name, gt, pred, want) in ap_fixtures() {
        let sequences = load_sequences(&gt, &pred).unwrap();
        let ap = evaluate_ap(&sequences).to_json();
        let mut max_error: f64 = 0.0;
        for key in ["ap", "pre", "rec"] {
            max_error = max_error.max(compare(&format!("{name} {key}"), &ap[key], &want[key], 1e-9));
        }
        // and the tracking metrics on the same files (ignore regions, empty frames)
        let mot = evaluate_tracking(&sequences).unwrap().to_json();
        for key in ["mota", "motp", "pre", "rec"] {
            max_error = max_error.max(compare(&format!("{name} {key}"), &mot[key], &want["mot"][key], 1e-6));
        }
        println!("{name}: AP, precision, recall, MOT metrics match poseval, largest difference {max_error:e}");
    }
}

/// What poseval printed for the fixtures (`printTable(apAll)`).
#[test]
fn ap_table_reads_like_poseval() {
    for (name, gt, pred, want) in ap_fixtures() {
        let ap = evaluate_ap(&load_sequences(&gt, &pred).unwrap());
        let want: Vec<&str> = want["table"].as_array().unwrap().iter().map(|l| l.as_str().unwrap()).collect();
        assert_eq!(ap.to_string().lines().collect::<Vec<_>>(), want, "{name}");
    }
}

#[test]
fn ap_of_the_ground_truth_itself_is_100() {
    // the ground truth as predictions: every annotated joint found, scores missing (poseval
    // ranks them all at its fallback score; with all of them true, the order does not matter)
    let (_, gt, _, _) = ap_fixtures().remove(1);
    let sequences = load_sequences(&gt, &gt).unwrap();
    let ap = evaluate_ap(&sequences);
    assert!(ap.missing_scores > 0);
    for j in 0..14 {
        assert!((ap.ap[j] - 100.0).abs() < 1e-9, "{j}: {}", ap.ap[j]);
        assert_eq!((ap.pre[j], ap.rec[j]), (100.0, 100.0), "{j}");
    }
    assert_eq!(ap.ap[14], 0.0, "no head top anywhere");
}

#[test]
fn ap_of_hostile_folders_is_an_error_naming_them() {
    let root = tempfile::Builder::new().prefix("pifpaf-posetrack-ap-").tempdir().unwrap();
    let (gt, pred) = (root.path().join("gt"), root.path().join("pred"));
    std::fs::create_dir_all(&gt).unwrap();
    std::fs::create_dir_all(&pred).unwrap();
    let err = evaluate_ap_dirs(&gt, &pred).unwrap_err().to_string();
    assert!(err.contains("no *.json files") && err.contains(&gt.display().to_string()), "{err}");
    // a ground-truth sequence without its prediction file
    std::fs::copy(fixture().join("gt/seq-val217285.json"), gt.join("seq-val217285.json")).unwrap();
    let err = evaluate_ap_dirs(&gt, &pred).unwrap_err().to_string();
    assert!(err.contains(&pred.join("seq-val217285.json").display().to_string()), "{err}");
}

/// PoseTrack 2018 ground truth and the same poses as a tracker's predictions (through
/// openpifpaf's metric writer and poseval's conversion): AP 100, MOTA 100.
#[test]
fn perfect_posetrack18_predictions_score_100() {
    use pifpaf::annotation::{Annotation, Keypoint};
    use pifpaf::eval::posetrack::sequence_of_posetrack18;
    use pifpaf::posetrack::{PoseTrack18, PoseTrackCategory, PoseTrackImage, PoseTrackWriter};
    use pifpaf::tracking::TrackedPose;

    // two people 200 px apart over five frames, every keypoint but the ears annotated
    let person = |track: u64, frame: u64| -> Vec<f64> {
        (0..17)
            .flat_map(|k| match k {
                3 | 4 => [0.0; 3],
                _ => [(100 + 200 * track + 3 * frame + 5 * k) as f64, (50 + 20 * k) as f64, 1.0],
            })
            .collect()
    };
    let names = PoseTrackCategory::person().keypoints;
    let (mut images, mut annotations) = (Vec::new(), Vec::new());
    let mut writer = PoseTrackWriter::default();
    for frame in 0..5u64 {
        let file_name = format!("images/val/seq/{frame:06}.jpg");
        images.push(serde_json::json!({"file_name": file_name, "frame_id": 1000 + frame, "id": 1000 + frame}));
        let mut poses = Vec::new();
        for track in 0..2 {
            let keypoints = person(track, frame);
            let x = keypoints[0];
            annotations.push(serde_json::json!({"image_id": 1000 + frame, "track_id": track, "keypoints": keypoints,
                                                "bbox_head": [x - 10.0, 30.0, 40.0, 50.0]}));
            let keypoints = keypoints
                .chunks(3)
                .map(|k| Keypoint { x: k[0] as f32, y: k[1] as f32, confidence: 0.9 * k[2] as f32, scale: 1.0 })
                .collect();
            let annotation = Annotation { keypoints, score: 0.8, category_id: 1 };
            poses.push(TrackedPose { track_id: 10 + track, annotation });
        }
        writer.add_frame(PoseTrackImage::new(file_name, 1000 + frame), 1000, 800, &poses);
    }
    let categories = serde_json::json!([{"name": "person", "keypoints": names}]);
    let gt: PoseTrack18 = serde_json::from_value(
        serde_json::json!({"images": images, "annotations": annotations, "categories": categories}),
    )
    .unwrap();
    let sequence = sequence_of_posetrack18(&gt, Path::new("seq.json"), writer.document()).unwrap();
    assert_eq!(sequence.frames.len(), 5);
    let ap = evaluate_ap(std::slice::from_ref(&sequence));
    let mot = evaluate_tracking(std::slice::from_ref(&sequence)).unwrap();
    for j in 0..=NUM_JOINTS {
        assert!((ap.ap[j] - 100.0).abs() < 1e-9, "AP {j}: {}", ap.ap[j]);
        assert_eq!(mot.mota[j], 100.0, "MOTA {j}");
    }
}
