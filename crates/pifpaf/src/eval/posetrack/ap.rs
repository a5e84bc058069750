//! Per-frame multi-person pose estimation AP as poseval computes it (`poseval.evaluate -e`:
//! `evaluateAP`, with `assignGTmulti`, `computeRPC` and `VOCap` of its `eval_helpers`), on
//! the sequences of [`load_sequences`](super::load_sequences), every labeled frame counted
//! (the tracking metrics leave each sequence's last one out; the AP does not).
//!
//! - Per frame, each predicted pose is given at most one ground-truth pose: its PCKh with a
//!   ground-truth pose is the share of that pose's annotated joints that it has within half
//!   the head size ([`GtPose::joint_distance`](super::annolist::GtPose::joint_distance)); each prediction keeps only the ground-truth
//!   pose of its highest PCKh (the first of equals), then each ground-truth pose takes the
//!   prediction of its highest kept PCKh (the first of equals), if above 0.
//! - Every predicted joint becomes one detection of its joint, with the joint's score
//!   ([`MIN_SCORE`] where it has none, as poseval's fallback): a true positive where its pose
//!   was given a ground-truth pose whose same joint lies within half the head size, a false
//!   positive otherwise (and in frames without ground-truth poses). Every annotated
//!   ground-truth joint is one positive, in frames without predictions too.
//! - Per joint, over all frames: the detections ranked by score (numpy's `argsort`, reversed:
//!   its order of ties is `numpy::argsort`'s, see there), precision and recall after
//!   each, and VOC's AP: the area under the precision envelope (precision made monotone from
//!   the right, 0 at the start and 0 at recall 1), in percent; the precision and recall after
//!   the last detection. A joint without detections has AP, precision and recall 0; a joint
//!   with detections but no positives an AP (and recall) NaN, precision 0.
//! - Total: the mean over the joints whose value is not NaN. The table's groups (Head = head
//!   top, neck and nose; Shou; Elb; Wri; Hip; Knee; Ankl) are plain means, NaN if a member is.

use std::fmt;

use super::{DISTANCE_THRESHOLD, NUM_JOINTS, Sequence, TrackFrame};

/// poseval's score for a predicted joint without one (`MIN_SCORE`).
pub const MIN_SCORE: f64 = -9999.0;

/// poseval's AP metrics, in percent: one value per joint (by [`super::JOINT_NAMES`] index) and the
/// total last, as in its `total_AP_metrics.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct ApMetrics {
    /// Average precision.
    pub ap: [f64; NUM_JOINTS + 1],
    /// Precision over all of the joint's detections.
    pub pre: [f64; NUM_JOINTS + 1],
    /// Recall over all of the joint's detections.
    pub rec: [f64; NUM_JOINTS + 1],
    /// How many predicted joints had no score (and were ranked at [`MIN_SCORE`]); poseval
    /// warns about them.
    pub missing_scores: usize,
}

/// One ranked detection: the joint's score and whether it is a true positive.
type Detection = (f64, bool);

impl ApMetrics {
    /// poseval's `total_AP_metrics.json`: `ap`, `pre`, `rec` and `names` (`"15"` is `total`).
    /// A NaN is written `null` (Python writes the non-JSON `NaN`).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({"ap": self.ap, "pre": self.pre, "rec": self.rec, "names": super::joint_names_json()})
    }

    /// The eight cells poseval prints (`printTable(apAll)`, its `getCum`): the AP of the joint
    /// groups Head, Shou, Elb, Wri, Hip, Knee, Ankl, and the total.
    pub fn summary(&self) -> [f64; 8] {
        let mut cells = [0.0; 8];
        cells[..7].copy_from_slice(&super::group_means(&self.ap));
        cells[7] = self.ap[NUM_JOINTS];
        cells
    }
}

impl fmt::Display for ApMetrics {
    /// poseval's table, a LaTeX header and a row of 8 cells:
    ///
    /// ```text
    /// & Head & Shou & Elb  & Wri  & Hip  & Knee & Ankl & Total\\
    /// & 10.8 & 25.4 & 31.1 & 30.6 & 30.5 & 25.0 &  9.4 & 22.4 \\
    /// ```
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "& Head & Shou & Elb  & Wri  & Hip  & Knee & Ankl & Total\\\\")?;
        super::write_row(f, &self.summary())
    }
}

/// The AP of sequences loaded with [`load_sequences`](super::load_sequences) (poseval's
/// `evaluateAP` over all of them).
pub fn evaluate_ap(sequences: &[Sequence]) -> ApMetrics {
    let mut detections: [Vec<Detection>; NUM_JOINTS] = Default::default();
    let mut positives = [0u64; NUM_JOINTS];
    let mut missing_scores = 0;
    for frame in sequences.iter().flat_map(|s| &s.frames) {
        for pose in &frame.gt {
            for (count, joint) in positives.iter_mut().zip(&pose.joints) {
                *count += u64::from(joint.is_some());
            }
        }
        let assigned = assign(frame);
        for (prediction, gt) in frame.predictions.iter().zip(assigned) {
            for (j, ranked) in detections.iter_mut().enumerate() {
                if prediction.joints[j].is_none() {
                    continue;
                }
                let hit = gt.and_then(|g| frame.gt[g].joint_distance(j, prediction));
                let score = prediction.scores[j].unwrap_or_else(|| {
                    missing_scores += 1;
                    MIN_SCORE
                });
                ranked.push((score, hit.is_some_and(|d| d <= DISTANCE_THRESHOLD)));
            }
        }
    }
    let mut metrics =
        ApMetrics { ap: [0.0; NUM_JOINTS + 1], pre: [0.0; NUM_JOINTS + 1], rec: [0.0; NUM_JOINTS + 1], missing_scores };
    for (j, ranked) in detections.iter().enumerate() {
        if let Some((ap, pre, rec)) = joint_ap(ranked, positives[j] as f64) {
            (metrics.ap[j], metrics.pre[j], metrics.rec[j]) = (100.0 * ap, 100.0 * pre, 100.0 * rec);
        }
    }
    for values in [&mut metrics.ap, &mut metrics.pre, &mut metrics.rec] {
        values[NUM_JOINTS] = super::mean_of_defined(&values[..NUM_JOINTS]);
    }
    metrics
}

/// The ground-truth pose each prediction of the frame is given, if any (poseval's
/// `prToGT`); none without poses on either side.
fn assign(frame: &TrackFrame) -> Vec<Option<usize>> {
    let (n_pred, n_gt) = (frame.predictions.len(), frame.gt.len());
    if n_pred == 0 || n_gt == 0 {
        return vec![None; n_pred];
    }
    // each prediction's best ground-truth pose by PCKh, and that PCKh
    let best: Vec<(usize, f64)> = frame
        .predictions
        .iter()
        .map(|prediction| {
            let pckh = frame.gt.iter().map(|gt| {
                let annotated = gt.joints.iter().filter(|j| j.is_some()).count();
                let within = (0..NUM_JOINTS)
                    .filter(|&j| gt.joint_distance(j, prediction).is_some_and(|d| d <= DISTANCE_THRESHOLD))
                    .count();
                if annotated > 0 { within as f64 / annotated as f64 } else { within as f64 }
            });
            first_argmax(pckh)
        })
        .collect();
    let mut assigned = vec![None; n_pred];
    for g in 0..n_gt {
        let kept = best.iter().map(|&(b, pckh)| if b == g { pckh } else { 0.0 });
        let (p, pckh) = first_argmax(kept);
        if pckh != 0.0 {
            assigned[p] = Some(g);
        }
    }
    assigned
}

/// numpy's `argmax` and `max` of values that are not NaN: the first largest.
fn first_argmax(values: impl Iterator<Item = f64>) -> (usize, f64) {
    values.enumerate().fold((0, f64::NEG_INFINITY), |best, (i, v)| if v > best.1 { (i, v) } else { best })
}

/// One joint's AP, final precision and recall (fractions; poseval's `computeRPC` and
/// `VOCap`), `None` without detections.
fn joint_ap(detections: &[Detection], positives: f64) -> Option<(f64, f64, f64)> {
    if detections.is_empty() {
        return None;
    }
    let scores: Vec<f64> = detections.iter().map(|d| d.0).collect();
    let order = crate::numpy::argsort(&scores);
    let n = detections.len();
    // precision and recall after each detection, between 0 and the envelope's end points
    let mut precision = vec![0.0; n + 2];
    let mut recall = vec![0.0; n + 2];
    let mut hits = 0u64;
    for (rank, &k) in order.iter().rev().enumerate() {
        hits += u64::from(detections[k].1);
        recall[rank + 1] = hits as f64 / positives;
        precision[rank + 1] = hits as f64 / (rank + 1) as f64;
    }
    let (last_precision, last_recall) = (precision[n], recall[n]);
    recall[n + 1] = 1.0;
    for i in (0..=n).rev() {
        if precision[i + 1] > precision[i] {
            precision[i] = precision[i + 1];
        }
    }
    // NaN recalls (no positives) differ from everything, as numpy's `!=`
    let areas: Vec<f64> = (1..n + 2)
        .filter(|&i| recall[i] != recall[i - 1])
        .map(|i| (recall[i] - recall[i - 1]) * precision[i])
        .collect();
    Some((crate::numpy::sum(&areas), last_precision, last_recall))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::posetrack::{GtPose, Joints, PredPose};

    fn joints(n: usize, x: f64) -> Joints {
        let mut joints: Joints = [None; NUM_JOINTS];
        for (j, slot) in joints.iter_mut().enumerate().take(n) {
            *slot = Some([x + 2.0 * j as f64, 100.0 + 10.0 * j as f64]);
        }
        joints
    }

    fn gt(x: f64) -> GtPose {
        GtPose { track_id: 1, head_size: 30.0, joints: joints(14, x) }
    }

    fn pred(x: f64, score: f64) -> PredPose {
        PredPose { track_id: 1, joints: joints(14, x), scores: [Some(score); NUM_JOINTS] }
    }

    fn sequence(frames: Vec<TrackFrame>) -> Vec<Sequence> {
        vec![Sequence { name: "s".into(), frames }]
    }

    #[test]
    fn perfect_predictions_are_100_and_head_top_without_detections_0() {
        let frame = TrackFrame { gt: vec![gt(0.0), gt(100.0)], predictions: vec![pred(100.0, 0.4), pred(0.0, 0.9)] };
        let m = evaluate_ap(&sequence(vec![frame.clone(), frame]));
        for j in 0..14 {
            assert_eq!((m.ap[j], m.pre[j], m.rec[j]), (100.0, 100.0, 100.0), "{j}");
        }
        // no head top predicted: 0, not NaN, and in the total
        assert_eq!((m.ap[14], m.pre[14], m.rec[14]), (0.0, 0.0, 0.0));
        assert!((m.ap[15] - 1400.0 / 15.0).abs() < 1e-12);
        assert_eq!(m.summary()[0], 200.0 / 3.0);
    }

    #[test]
    fn a_prediction_takes_one_person_and_a_person_one_prediction() {
        // two predictions on the same person: the better-scored one is not preferred, the
        // first of equal PCKh is; the other is a false positive
        let frame = TrackFrame { gt: vec![gt(0.0)], predictions: vec![pred(0.0, 0.2), pred(1.0, 0.9)] };
        let m = evaluate_ap(&sequence(vec![frame]));
        // ranked: 0.9 false, 0.2 true -> precision [0, 0.5], recall [0, 1]
        assert_eq!((m.ap[0], m.pre[0], m.rec[0]), (50.0, 50.0, 100.0));
    }

    #[test]
    fn frames_without_one_side() {
        let frames = vec![
            TrackFrame { gt: vec![gt(0.0)], predictions: vec![] },
            TrackFrame { gt: vec![], predictions: vec![pred(0.0, 0.5)] },
            TrackFrame { gt: vec![gt(0.0)], predictions: vec![pred(0.0, 0.7)] },
        ];
        let m = evaluate_ap(&sequence(frames));
        // 2 positives; ranked 0.7 true, 0.5 false
        assert_eq!((m.ap[3], m.pre[3], m.rec[3]), (50.0, 50.0, 50.0));
    }

    #[test]
    fn detections_without_positives_are_nan_and_left_out() {
        let mut p = pred(0.0, 0.5);
        p.joints[14] = Some([0.0, 0.0]);
        let frame = TrackFrame { gt: vec![gt(0.0)], predictions: vec![p] };
        let m = evaluate_ap(&sequence(vec![frame]));
        assert!(m.ap[14].is_nan() && m.rec[14].is_nan());
        assert_eq!(m.pre[14], 0.0);
        assert_eq!(m.ap[15], 100.0);
        assert!(m.summary()[0].is_nan());
        assert!(m.to_string().ends_with("&  nan &100.0 &100.0 &100.0 &100.0 &100.0 &100.0 &100.0 \\\\"), "{m}");
        assert!(m.to_json()["ap"][14].is_null());
    }

    #[test]
    fn joints_without_scores_rank_last() {
        let mut p = pred(0.0, 0.5);
        p.scores[2] = None;
        let frames = vec![
            TrackFrame { gt: vec![gt(0.0)], predictions: vec![p] },
            TrackFrame { gt: vec![gt(0.0)], predictions: vec![pred(50.0, 0.1)] },
        ];
        let m = evaluate_ap(&sequence(frames));
        assert_eq!(m.missing_scores, 1);
        // ranked: 0.1 false, MIN_SCORE true
        assert_eq!(m.ap[2], 25.0);
        assert_eq!(m.ap[3], 50.0);
    }
}
