//! PoseTrack tracking metrics against poseval's on the same files:
//! `reference/fixtures/posetrack/{gt,pred}/` made by `reference/posetrack_fixture.py`, and
//! poseval's `total_MOT_metrics.json` on them, `poseval_metrics.json`.

use std::path::{Path, PathBuf};

use pifpaf::eval::posetrack::{JOINT_NAMES, NUM_JOINTS, evaluate_tracking_dirs};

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
