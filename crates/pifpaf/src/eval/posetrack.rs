//! PoseTrack multi-person pose evaluation as poseval (its Python 3 port on py-motmetrics 1.4
//! with scipy's assignment solver) computes it, from a directory of ground-truth and one of
//! prediction "annolist" files, one per sequence ([`annolist`]): the per-joint AP of
//! per-frame pose estimation (`poseval.evaluate -e`, [`ap`] documents it) and the tracking
//! metrics MOTA, MOTP, precision and recall (`poseval.evaluate -t`).
//!
//! What poseval's tracking evaluation does, and this module with it:
//!
//! - Frames: ground-truth frames without rects are dropped with their prediction frames;
//!   then, per sequence, the **last** remaining frame is not evaluated (poseval's
//!   `imgidxs[:-1]`). A sequence of one labeled frame therefore adds nothing (poseval
//!   raises an `IndexError` there).
//! - Matching, per frame and joint: a predicted joint may pair with a ground-truth joint
//!   within half the head size (PCKh 0.5; head size 0.6 times the head box diagonal), at that
//!   distance over the head size; the pairing follows motmetrics' CLEAR-MOT accumulator
//!   ([`JointCounts`]), one per joint and sequence, with track ids as object and hypothesis
//!   ids.
//! - A frame where the ground truth or the predictions have no pose (after clean-up) is
//!   scored as one missed object and one false positive for **every** joint, however many
//!   poses the other side has. This is why a joint that is never annotated (PoseTrack's head
//!   top in data converted from COCO) has MOTA -100 and precision 0 rather than no value.
//! - Per joint, over all sequences: MOTA = 100 (1 - (misses + switches + false positives) /
//!   objects), MOTP = 100 (1 - D / detections) with D motmetrics' sum over *all* its events
//!   (see [`JointCounts::distance_sum`]; 0 without detections), precision = 100 detections /
//!   (detections + false positives), recall = 100 detections / objects. Without objects MOTA
//!   and recall are NaN, without detections nor false positives precision is NaN.
//! - Total: the mean over the joints whose value is not NaN.
//!
//! ```no_run
//! # fn main() -> pifpaf::Result<()> {
//! use pifpaf::eval::posetrack::{evaluate_ap, evaluate_tracking, load_sequences};
//! let sequences = load_sequences("gt/".as_ref(), "pred/".as_ref())?;
//! println!("{}\n{}", evaluate_ap(&sequences), evaluate_tracking(&sequences)?);
//! # Ok(())
//! # }
//! ```

pub mod annolist;
pub mod ap;
mod mot;
pub mod posetrack18;

use std::fmt;
use std::path::Path;

use crate::Result;
pub use annolist::{
    AnnoFrame, AnnoPoint, AnnoPoints, AnnoRect, Annolist, FrameImage, GtPose, IgnoreRegion, JOINT_NAMES, JointScores,
    Joints, MAX_TRACK_ID, NUM_JOINTS, PredPose, RegionPoint, Scalar, Sequence, TrackFrame, load_sequence,
    load_sequences, read_annolist, sequence_of,
};
pub use ap::{ApMetrics, MIN_SCORE, evaluate_ap};
pub use mot::JointCounts;
pub use posetrack18::{annolist_from_posetrack18, sequence_of_posetrack18};

/// poseval's `distThresh`: joints pair within this fraction of the head size.
pub const DISTANCE_THRESHOLD: f64 = 0.5;

/// The joints of the groups poseval's tables print (its `getCum`): head (head top, neck,
/// nose), shoulders, elbows, wrists, hips, knees, ankles.
const JOINT_GROUPS: [&[usize]; 7] = [&[14, 12, 13], &[8, 9], &[7, 10], &[6, 11], &[2, 3], &[1, 4], &[0, 5]];

/// The plain mean of each group of [`JOINT_GROUPS`] (NaN where a member is).
fn group_means(values: &[f64; NUM_JOINTS + 1]) -> [f64; 7] {
    JOINT_GROUPS.map(|group| {
        let members: Vec<f64> = group.iter().map(|&j| values[j]).collect();
        crate::numpy::sum(&members) / members.len() as f64
    })
}

/// The mean of the values that are not NaN (NaN if none), as poseval's totals.
fn mean_of_defined(values: &[f64]) -> f64 {
    let defined: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
    crate::numpy::sum(&defined) / defined.len() as f64
}

/// poseval's `names`: joint index (as a string) to name, `"15"` the total.
fn joint_names_json() -> serde_json::Value {
    let names: serde_json::Map<String, serde_json::Value> =
        JOINT_NAMES.iter().chain(&["total"]).enumerate().map(|(j, name)| (j.to_string(), (*name).into())).collect();
    names.into()
}

/// A table row as poseval's `getFormatRow`: `&`, then each cell as `"{:>5}".format("%1.1f")`
/// followed by ` &`, the last by ` \\`.
fn write_row(f: &mut fmt::Formatter<'_>, cells: &[f64]) -> fmt::Result {
    write!(f, "&")?;
    for (i, value) in cells.iter().enumerate() {
        // Python's "%1.1f" writes NaN as "nan"
        let text = if value.is_nan() { "nan".to_owned() } else { format!("{value:.1}") };
        let end = if i + 1 == cells.len() { " \\\\" } else { " &" };
        write!(f, "{text:>5}{end}")?;
    }
    Ok(())
}

/// poseval's tracking metrics, in percent: one value per joint (by [`JOINT_NAMES`] index)
/// and the total last, as in its `total_MOT_metrics.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingMetrics {
    /// Multiple object tracking accuracy.
    pub mota: [f64; NUM_JOINTS + 1],
    /// Multiple object tracking precision.
    pub motp: [f64; NUM_JOINTS + 1],
    /// Precision.
    pub pre: [f64; NUM_JOINTS + 1],
    /// Recall.
    pub rec: [f64; NUM_JOINTS + 1],
    /// The counts per joint that the metrics come from.
    pub counts: [JointCounts; NUM_JOINTS],
}

impl TrackingMetrics {
    /// The metrics of per-joint counts summed over the sequences (poseval's `computeMetrics`).
    pub fn from_counts(counts: [JointCounts; NUM_JOINTS]) -> Self {
        let mut metrics = Self {
            mota: [0.0; NUM_JOINTS + 1],
            motp: [0.0; NUM_JOINTS + 1],
            pre: [0.0; NUM_JOINTS + 1],
            rec: [0.0; NUM_JOINTS + 1],
            counts,
        };
        for (j, c) in counts.iter().enumerate() {
            let objects = if c.objects > 0 { c.objects as f64 } else { f64::NAN };
            let detections = c.detections() as f64;
            let false_positives = c.false_positives as f64;
            let errors = (c.misses + c.switches) as f64 + false_positives;
            metrics.mota[j] = 100.0 * (1.0 - errors / objects);
            metrics.motp[j] = if c.detections() == 0 { 0.0 } else { 100.0 * (1.0 - c.distance_sum / detections) };
            metrics.pre[j] = 100.0 * (detections / (detections + false_positives));
            metrics.rec[j] = 100.0 * (detections / objects);
        }
        for values in [&mut metrics.mota, &mut metrics.motp, &mut metrics.pre, &mut metrics.rec] {
            values[NUM_JOINTS] = mean_of_defined(&values[..NUM_JOINTS]);
        }
        metrics
    }

    /// poseval's `total_MOT_metrics.json`: `mota`, `motp`, `pre`, `rec` and `names` (`"15"`
    /// is `total`). A NaN is written `null` (Python writes the non-JSON `NaN`).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "mota": self.mota, "motp": self.motp, "pre": self.pre, "rec": self.rec, "names": joint_names_json(),
        })
    }

    /// The eleven cells poseval prints: MOTA of the joint groups (head = head top, neck and
    /// nose; shoulders; elbows; wrists; hips; knees; ankles), total MOTA, MOTP, precision and
    /// recall (its `getCum`).
    pub fn summary(&self) -> [f64; 11] {
        let mut cells = [0.0; 11];
        cells[..7].copy_from_slice(&group_means(&self.mota));
        cells[7..].copy_from_slice(&[
            self.mota[NUM_JOINTS],
            self.motp[NUM_JOINTS],
            self.pre[NUM_JOINTS],
            self.rec[NUM_JOINTS],
        ]);
        cells
    }
}

impl fmt::Display for TrackingMetrics {
    /// poseval's table (`printTable(..., motHeader=True)`), LaTeX rows of 11 cells:
    ///
    /// ```text
    /// & MOTA & MOTA & MOTA & MOTA & MOTA & MOTA & MOTA & MOTA & MOTP & Prec & Rec  \\
    /// & Head & Shou & Elb  & Wri  & Hip  & Knee & Ankl & Total& Total& Total& Total\\
    /// &-23.0 & 26.8 & 34.2 & 31.8 & 31.7 & 11.1 &-18.2 & 11.1 & 73.3 & 71.2 & 31.3 \\
    /// ```
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "&{} MOTP & Prec & Rec  \\\\", " MOTA &".repeat(8))?;
        writeln!(f, "& Head & Shou & Elb  & Wri  & Hip  & Knee & Ankl & Total& Total& Total& Total\\\\")?;
        write_row(f, &self.summary())
    }
}

/// The metrics of sequences loaded with [`load_sequences`] (poseval's `evaluateTracking`).
pub fn evaluate_tracking(sequences: &[Sequence]) -> Result<TrackingMetrics> {
    let mut counts = [JointCounts::default(); NUM_JOINTS];
    for sequence in sequences {
        let mut accumulators: [mot::Accumulator; NUM_JOINTS] = Default::default();
        let evaluated = sequence.frames.len().saturating_sub(1);
        for frame in &sequence.frames[..evaluated] {
            for (joint, accumulator) in accumulators.iter_mut().enumerate() {
                let (objects, hypotheses, distances) = joint_pairs(frame, joint);
                accumulator.update(&objects, &hypotheses, &distances)?;
            }
        }
        for (total, accumulator) in counts.iter_mut().zip(&accumulators) {
            total.add(&accumulator.counts());
        }
    }
    Ok(TrackingMetrics::from_counts(counts))
}

/// The metrics of the sequences in `gt_dir` against the same-named files in `pred_dir`.
pub fn evaluate_tracking_dirs(gt_dir: &Path, pred_dir: &Path) -> Result<TrackingMetrics> {
    evaluate_tracking(&load_sequences(gt_dir, pred_dir)?)
}

/// The AP of the sequences in `gt_dir` against the same-named files in `pred_dir`.
pub fn evaluate_ap_dirs(gt_dir: &Path, pred_dir: &Path) -> Result<ApMetrics> {
    Ok(evaluate_ap(&load_sequences(gt_dir, pred_dir)?))
}

/// One joint's accumulator input for a frame (poseval's `motAll[imgidx][joint]`): the track
/// ids of the ground-truth and the predicted poses that have the joint, and their distances
/// over the head size, NaN beyond [`DISTANCE_THRESHOLD`]. A frame without poses on a side
/// is one object 0 and one hypothesis 0 that may not pair.
fn joint_pairs(frame: &TrackFrame, joint: usize) -> (Vec<i64>, Vec<i64>, Vec<f64>) {
    if frame.gt.is_empty() || frame.predictions.is_empty() {
        return (vec![0], vec![0], vec![f64::NAN]);
    }
    let gt: Vec<&GtPose> = frame.gt.iter().filter(|p| p.joints[joint].is_some()).collect();
    let pred: Vec<&PredPose> = frame.predictions.iter().filter(|p| p.joints[joint].is_some()).collect();
    let mut distances = Vec::with_capacity(gt.len() * pred.len());
    for pose in &gt {
        for prediction in &pred {
            let d = pose.joint_distance(joint, prediction).unwrap_or(f64::NAN);
            distances.push(if d <= DISTANCE_THRESHOLD { d } else { f64::NAN });
        }
    }
    let objects = gt.iter().map(|p| p.track_id).collect();
    let hypotheses = pred.iter().map(|p| p.track_id).collect();
    (objects, hypotheses, distances)
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use serde_json::{Value, json};

    use super::*;
    use crate::Error;

    /// Empty `gt/` and `pred/` folders in a fresh temp dir named after `name`, removed when
    /// the returned guard drops.
    fn dirs(name: &str) -> (tempfile::TempDir, PathBuf, PathBuf) {
        let root = tempfile::Builder::new().prefix(&format!("pifpaf-posetrack-{name}-")).tempdir().unwrap();
        let (gt, pred) = (root.path().join("gt"), root.path().join("pred"));
        std::fs::create_dir_all(&gt).unwrap();
        std::fs::create_dir_all(&pred).unwrap();
        (root, gt, pred)
    }

    /// Joints 0..`n` of a person at `x`, joint `j` at (`x + 2 j`, `100 + 10 j`); `key` is
    /// `is_visible` (ground truth) or `score` (predictions).
    fn points(x: f64, n: i64, key: &str) -> Value {
        (0..n)
            .map(|j| {
                let mut point = json!({"id": [j], "x": [x + 2.0 * j as f64], "y": [100.0 + 10.0 * j as f64]});
                point[key] = json!([1]);
                point
            })
            .collect()
    }

    /// A ground-truth person with a 30 x 40 head box: head size 30, joints pair within 15 px.
    fn gt_rect(track: i64, x: f64, n: i64) -> Value {
        json!({"x1": [x], "y1": [0.0], "x2": [x + 30.0], "y2": [40.0], "track_id": [track],
               "annopoints": [{"point": points(x, n, "is_visible")}]})
    }

    fn pred_rect(track: i64, x: f64, n: i64) -> Value {
        json!({"track_id": [track], "score": [0.9], "annopoints": [{"point": points(x, n, "score")}]})
    }

    fn annolist(frames: Vec<Vec<Value>>) -> Value {
        let frames: Vec<Value> =
            frames.into_iter().map(|rects| json!({"image": [{"name": "f.jpg"}], "annorect": rects})).collect();
        json!({ "annolist": frames })
    }

    fn write(dir: &Path, name: &str, value: &Value) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, value.to_string()).unwrap();
        path
    }

    /// Two people 100 px apart over four frames (three evaluated), predictions on the spot,
    /// with the tracks of `pred_tracks(frame)`.
    fn two_people(name: &str, joints: i64, pred_tracks: impl Fn(usize) -> Option<[i64; 2]>) -> TrackingMetrics {
        let (_tmp, gt, pred) = dirs(name);
        let gt_frames = (0..4).map(|_| vec![gt_rect(1, 0.0, joints), gt_rect(2, 100.0, joints)]).collect();
        let pred_frames = (0..4)
            .map(|k| match pred_tracks(k) {
                Some([a, b]) => vec![pred_rect(a, 0.0, joints), pred_rect(b, 100.0, joints)],
                None => vec![],
            })
            .collect();
        write(&gt, "seq.json", &annolist(gt_frames));
        write(&pred, "seq.json", &annolist(pred_frames));
        evaluate_tracking_dirs(&gt, &pred).unwrap()
    }

    #[test]
    fn perfect_tracking_is_100() {
        // no head top anywhere: no objects, no value, left out of the totals
        let m = two_people("perfect", 14, |_| Some([10, 20]));
        for j in 0..14 {
            assert_eq!((m.mota[j], m.motp[j], m.pre[j], m.rec[j]), (100.0, 100.0, 100.0, 100.0), "{j}");
            assert_eq!(m.counts[j].objects, 6, "the last frame is not evaluated");
        }
        assert!(m.mota[14].is_nan() && m.rec[14].is_nan() && m.pre[14].is_nan());
        assert_eq!(m.mota[15], 100.0);
        // but MOTP is 0 there, not NaN, and drags the total MOTP down (poseval: 93.33)
        assert_eq!(m.motp[14], 0.0);
        assert!((m.motp[15] - 1400.0 / 15.0).abs() < 1e-12, "{}", m.motp[15]);
    }

    #[test]
    fn an_id_switch_costs_one_error_per_object() {
        // from frame 1 on the predicted tracks trade places: both objects switch once
        let m = two_people("switch", 15, |k| Some(if k == 0 { [10, 20] } else { [20, 10] }));
        for j in 0..15 {
            let c = m.counts[j];
            assert_eq!((c.objects, c.switches, c.matches, c.misses, c.false_positives), (6, 2, 4, 0, 0));
            assert!((m.mota[j] - (100.0 - 100.0 * 2.0 / 6.0)).abs() < 1e-12, "{}", m.mota[j]);
            assert_eq!((m.pre[j], m.rec[j], m.motp[j]), (100.0, 100.0, 100.0));
        }
        assert!((m.mota[15] - 200.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn a_frame_without_predictions_counts_once_per_joint() {
        // frame 1 has no predictions: one miss and one false positive per joint, not two
        // misses; the never annotated head top gets the same, so MOTA -100
        let m = two_people("empty-frame", 14, |k| (k != 1).then_some([10, 20]));
        let c = m.counts[0];
        assert_eq!((c.objects, c.matches, c.misses, c.false_positives), (5, 4, 1, 1));
        assert!((m.mota[0] - 60.0).abs() < 1e-12);
        assert!((m.pre[0] - 80.0).abs() < 1e-12 && (m.rec[0] - 80.0).abs() < 1e-12);
        assert_eq!((m.mota[14], m.motp[14], m.pre[14], m.rec[14]), (-100.0, 0.0, 0.0, 0.0));
        assert!((m.mota[15] - (14.0 * 60.0 - 100.0) / 15.0).abs() < 1e-9, "{}", m.mota[15]);
    }

    #[test]
    fn motp_counts_every_event_distance() {
        // predictions 3 px right: distance 0.1 head sizes; motmetrics logs it as a RAW event
        // and as the MATCH, so poseval's MOTP is 100 (1 - 2 * 0.1)
        let (_tmp, gt, pred) = dirs("motp");
        write(&gt, "a.json", &annolist((0..3).map(|_| vec![gt_rect(5, 0.0, 15)]).collect()));
        write(&pred, "a.json", &annolist((0..3).map(|_| vec![pred_rect(7, 3.0, 15)]).collect()));
        let m = evaluate_tracking_dirs(&gt, &pred).unwrap();
        assert_eq!(m.counts[3].detections(), 2);
        assert!((m.motp[3] - 80.0).abs() < 1e-9, "{}", m.motp[3]);
        assert_eq!(m.mota[3], 100.0);
    }

    #[test]
    fn ignore_regions_remove_joints_of_both_sides() {
        let (_tmp, gt, pred) = dirs("ignore");
        // person 2 and a stray prediction lie inside the region, person 1 outside
        let square = [[80.0, 50.0], [300.0, 50.0], [300.0, 400.0], [80.0, 400.0]];
        let region = json!([{"point": square.iter().map(|[x, y]| json!({"x": [x], "y": [y]})).collect::<Vec<_>>()}]);
        let mut gt_file = annolist((0..3).map(|_| vec![gt_rect(1, 0.0, 15), gt_rect(2, 100.0, 15)]).collect());
        for frame in gt_file["annolist"].as_array_mut().unwrap() {
            frame["ignore_regions"] = region.clone();
        }
        write(&gt, "s.json", &gt_file);
        let preds = (0..3).map(|_| vec![pred_rect(1, 0.0, 15), pred_rect(3, 200.0, 15)]).collect();
        write(&pred, "s.json", &annolist(preds));
        let m = evaluate_tracking_dirs(&gt, &pred).unwrap();
        assert_eq!(m.mota[15], 100.0, "{m}");
        assert_eq!(m.counts[0].objects, 2);
    }

    #[test]
    fn malformed_files_name_the_file() {
        let (_tmp, gt, pred) = dirs("malformed");
        let good = annolist(vec![vec![gt_rect(1, 0.0, 15)]; 2]);
        let gt_file = write(&gt, "s.json", &good);
        let text = good.to_string();
        let truncated = pred.join("s.json");
        std::fs::write(&truncated, &text[..text.len() / 2]).unwrap();
        let err = evaluate_tracking_dirs(&gt, &pred).unwrap_err();
        assert!(matches!(&err, Error::Json { path, .. } if *path == truncated), "{err}");

        std::fs::remove_file(&truncated).unwrap();
        let err = evaluate_tracking_dirs(&gt, &pred).unwrap_err();
        assert!(matches!(&err, Error::Io { path, .. } if *path == truncated), "{err}");

        let pred_file = write(&pred, "s.json", &annolist(vec![vec![]; 3]));
        let err = evaluate_tracking_dirs(&gt, &pred).unwrap_err();
        assert!(err.to_string().contains(&pred_file.display().to_string()), "{err}");
        assert!(err.to_string().contains("3 prediction frames, the ground truth has 2"), "{err}");

        let twice = annolist(vec![vec![pred_rect(4, 0.0, 15), pred_rect(4, 50.0, 15)]; 2]);
        write(&pred, "s.json", &twice);
        let err = evaluate_tracking_dirs(&gt, &pred).unwrap_err();
        assert!(err.to_string().contains("frame 0 (f.jpg): track_id 4 appears twice"), "{err}");

        write(&pred, "s.json", &annolist(vec![vec![pred_rect(10_000, 0.0, 15)]; 2]));
        let err = evaluate_tracking_dirs(&gt, &pred).unwrap_err();
        assert!(err.to_string().contains("not below 10000"), "{err}");

        write(&pred, "s.json", &annolist(vec![vec![pred_rect(4, 0.0, 15)]; 2]));
        let mut headless = good.clone();
        headless["annolist"][1]["annorect"][0]["x2"] = Value::Null;
        write(&gt, "s.json", &headless);
        let err = evaluate_tracking_dirs(&gt, &pred).unwrap_err();
        assert!(err.to_string().contains(&gt_file.display().to_string()), "{err}");
        assert!(err.to_string().contains("frame 1 (f.jpg): a rect without head box"), "{err}");

        let mut empty_list = good;
        empty_list["annolist"][0]["annorect"][0]["annopoints"][0]["point"][3]["x"] = json!([]);
        write(&gt, "s.json", &empty_list);
        let err = evaluate_tracking_dirs(&gt, &pred).unwrap_err();
        assert!(matches!(&err, Error::Json { path, .. } if *path == gt_file), "{err}");

        std::fs::remove_file(&gt_file).unwrap();
        assert!(matches!(evaluate_tracking_dirs(&gt, &pred), Err(Error::Invalid { .. })));
    }

    #[test]
    fn scalars_are_lists_or_bare() {
        let point: AnnoPoint = serde_json::from_str(r#"{"id": 3, "x": [1.5, 9], "y": 2}"#).unwrap();
        assert_eq!((point.id, point.x, point.y), (Some(Scalar(3)), Scalar(1.5), Scalar(2.0)));
        assert_eq!(serde_json::to_string(&Scalar(4)).unwrap(), "[4]");
        assert!(serde_json::from_str::<AnnoPoint>(r#"{"x": [], "y": [2]}"#).is_err());
    }

    #[test]
    fn the_table_writes_nan_as_python() {
        let mut m = TrackingMetrics::from_counts([JointCounts::default(); NUM_JOINTS]);
        m.mota[14] = -100.0;
        let text = m.to_string();
        let row = text.lines().nth(2).unwrap();
        // MOTP is 0 without detections, the rest has no objects
        assert_eq!(row, "&  nan &  nan &  nan &  nan &  nan &  nan &  nan &  nan &  0.0 &  nan &  nan \\\\");
        assert!(m.to_json()["mota"][0].is_null());
        assert_eq!(m.to_json()["names"]["15"], "total");
    }
}
