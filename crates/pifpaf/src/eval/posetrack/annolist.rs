//! PoseTrack's "annolist" files, and the sequences poseval's evaluations (AP and tracking)
//! make of them: its `load_data_dir`, `cleanupData` and `removeIgnoredPoints`.
//!
//! One file holds one video sequence, `{"annolist": [frame, ...]}`. A frame has `annorect`s
//! (poses) whose `annopoints[0].point` are the joints, `{"id": [j], "x": [x], "y": [y]}` with
//! `j` a PoseTrack joint (0 right ankle ... 14 head top, see [`JOINT_NAMES`]). Ground-truth
//! rects carry the head box `x1, y1, x2, y2` and a `track_id`; predicted ones a `track_id`
//! and scores. Ground-truth frames may list `ignore_regions` (polygons). Each number is
//! wrapped in a one-element list, which [`Scalar`] reads (a bare number is taken as well).

use std::collections::HashSet;
use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::{Error, Result};

/// The number of PoseTrack joints.
pub const NUM_JOINTS: usize = 15;

/// PoseTrack's joints by id, as poseval's `Joint().name`.
pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "right_ankle",
    "right_knee",
    "right_hip",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_wrist",
    "right_elbow",
    "right_shoulder",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "neck",
    "nose",
    "head_top",
];

/// Track ids must stay below this (poseval's `MAX_TRACK_ID`, which it asserts).
pub const MAX_TRACK_ID: i64 = 10_000;

/// A value that annolist files wrap in a list: poseval reads `value[0]`. A bare value is taken
/// as is; an empty list is an error. Written back as a one-element list.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Scalar<T>(pub T);

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Scalar<T> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Repr<T> {
            List(Vec<T>),
            Bare(T),
        }
        match Repr::deserialize(deserializer)? {
            Repr::Bare(value) => Ok(Scalar(value)),
            Repr::List(values) => values
                .into_iter()
                .next()
                .map(Scalar)
                .ok_or_else(|| serde::de::Error::invalid_length(0, &"a list of one value")),
        }
    }
}

impl<T: Serialize> Serialize for Scalar<T> {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        [&self.0].serialize(serializer)
    }
}

/// One annolist file: the frames of one sequence.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Annolist {
    /// The frames in order.
    pub annolist: Vec<AnnoFrame>,
}

/// One frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AnnoFrame {
    /// The image (`[{"name": ...}]`), only used here to name a frame in errors.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub image: Vec<FrameImage>,
    /// The poses. A ground-truth frame with none is not labeled: poseval drops it, and the
    /// prediction frame at the same index, before evaluating.
    pub annorect: Vec<AnnoRect>,
    /// Polygons (ground truth only) inside which joints of both sides are ignored.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ignore_regions: Vec<IgnoreRegion>,
}

/// A frame's image.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameImage {
    /// Its path, e.g. `images/bonn/000001_bonn/00001.jpg`.
    #[serde(default)]
    pub name: String,
}

/// One pose. poseval reads neither the pose's `score` nor the joints' `is_visible` (unknown
/// keys are ignored here); its AP ranks the joints' scores.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AnnoRect {
    /// Head box, left (ground truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x1: Option<Scalar<f64>>,
    /// Head box, top (ground truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y1: Option<Scalar<f64>>,
    /// Head box, right (ground truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x2: Option<Scalar<f64>>,
    /// Head box, bottom (ground truth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y2: Option<Scalar<f64>>,
    /// The person's track, below [`MAX_TRACK_ID`]; unique per prediction frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_id: Option<Scalar<i64>>,
    /// The pose's score (predictions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<Scalar<f64>>,
    /// The joints are `annopoints[0].point`; a rect without them is dropped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub annopoints: Option<Vec<AnnoPoints>>,
}

/// The joints of a pose.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AnnoPoints {
    /// The joints, in any order; the first one with a given id counts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub point: Option<Vec<AnnoPoint>>,
}

/// One joint.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AnnoPoint {
    /// The PoseTrack joint id (0..15); a point with another id, or none, is not a joint.
    #[serde(default)]
    pub id: Option<Scalar<i64>>,
    /// Pixel x.
    pub x: Scalar<f64>,
    /// Pixel y.
    pub y: Scalar<f64>,
    /// The joint's score (predictions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<Scalar<f64>>,
}

/// An ignore region: a polygon, closed implicitly.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct IgnoreRegion {
    /// The corners.
    pub point: Vec<RegionPoint>,
}

/// A corner of an ignore region.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionPoint {
    /// Pixel x.
    pub x: Scalar<f64>,
    /// Pixel y.
    pub y: Scalar<f64>,
}

/// Reads one annolist file. A file without `annolist` is read as PoseTrack 2018's COCO-like
/// layout and converted as poseval converts it ([`super::posetrack18`]).
pub fn read_annolist(path: &Path) -> Result<Annolist> {
    let bytes = crate::limits::read(path, crate::limits::MAX_JSON_BYTES)?;
    let value: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| Error::json(path, e))?;
    if value.get("annolist").is_some() {
        serde_json::from_value(value).map_err(|e| Error::json(path, e))
    } else {
        let file = serde_json::from_value(value).map_err(|e| Error::json(path, e))?;
        super::posetrack18::annolist_from_posetrack18(&file, path)
    }
}

/// Joint positions by joint id.
pub type Joints = [Option<[f64; 2]>; NUM_JOINTS];

/// Joint scores by joint id, `None` for a joint without score (or without the joint).
pub type JointScores = [Option<f64>; NUM_JOINTS];

/// A ground-truth pose as the evaluation sees it.
///
/// poseval reads the track id and the head box only in frames that have predictions too:
/// elsewhere a rect may lack them, and its `track_id` is 0 and its `head_size` NaN here.
#[derive(Debug, Clone, PartialEq)]
pub struct GtPose {
    /// Its track.
    pub track_id: i64,
    /// PCKh's reference length, poseval's `getHeadSize`: 0.6 times the head box diagonal.
    pub head_size: f64,
    /// Its joints.
    pub joints: Joints,
}

impl GtPose {
    /// PCKh's measure, as poseval's `dist`: the distance between this pose's `joint` and the
    /// prediction's over the head size; `None` where either lacks the joint. A joint pairs
    /// within [`DISTANCE_THRESHOLD`](super::DISTANCE_THRESHOLD) (NaN for a zero head size
    /// pairs with nothing).
    pub fn joint_distance(&self, joint: usize, prediction: &PredPose) -> Option<f64> {
        let ([x, y], [px, py]) = (self.joints[joint]?, prediction.joints[joint]?);
        let (dx, dy) = (x - px, y - py);
        Some((dx * dx + dy * dy).sqrt() / self.head_size)
    }
}

/// A predicted pose as the evaluation sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct PredPose {
    /// Its track.
    pub track_id: i64,
    /// Its joints.
    pub joints: Joints,
    /// The scores of its joints (the AP's ranking).
    pub scores: JointScores,
}

/// A labeled frame after poseval's clean-up, either side possibly empty.
///
/// When either side has no pose left, poseval's tracking does not match anything there but
/// scores the frame as one missed object and one false positive per joint, whatever the other
/// side holds; its AP counts the ground-truth joints as missed, or the predicted ones as
/// false.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackFrame {
    /// The ground-truth poses.
    pub gt: Vec<GtPose>,
    /// The predicted poses.
    pub predictions: Vec<PredPose>,
}

/// One sequence: its labeled frames, in order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Sequence {
    /// The ground-truth file name up to its first `.`, as poseval's `seq_name`.
    pub name: String,
    /// The frames whose ground truth has at least one rect in the file.
    pub frames: Vec<TrackFrame>,
}

/// The sequences of `gt_dir`, each `*.json` there (not hidden files, as Python's `glob`)
/// paired with the file of the same name in `pred_dir`, sorted by name. The order does not
/// change the metrics.
pub fn load_sequences(gt_dir: &Path, pred_dir: &Path) -> Result<Vec<Sequence>> {
    let mut names: Vec<String> = Vec::new();
    for entry in std::fs::read_dir(gt_dir).map_err(|e| Error::io(gt_dir, e))? {
        let entry = entry.map_err(|e| Error::io(gt_dir, e))?;
        let Some(name) = entry.file_name().to_str().map(str::to_owned) else { continue };
        let is_file = entry.path().is_file();
        if is_file && name.ends_with(".json") && !name.starts_with('.') {
            names.push(name);
        }
    }
    if names.is_empty() {
        return Err(Error::invalid("ground truth", format!("no *.json files in {}", gt_dir.display())));
    }
    names.sort();
    names.iter().map(|name| load_sequence(&gt_dir.join(name), &pred_dir.join(name))).collect()
}

/// One sequence from its ground-truth and prediction files, checked and cleaned up as poseval
/// does: the files must have as many frames; every track id must be below [`MAX_TRACK_ID`]
/// and unique among a prediction frame's rects. Then ground-truth frames without rects (and
/// their prediction frames) are dropped, then rects without `annopoints[0].point`, then
/// joints strictly inside the frame's ignore regions, and rects whose joints were all ignored.
/// Where both sides keep a rect, every rect needs a `track_id` and every ground-truth rect
/// its head box (poseval fails without).
pub fn load_sequence(gt_path: &Path, pred_path: &Path) -> Result<Sequence> {
    sequence_of(&read_annolist(gt_path)?, gt_path, &read_annolist(pred_path)?, pred_path)
}

/// The sequence of a ground-truth and a prediction annolist as [`load_sequence`] makes it
/// of their files; the paths name them in errors, and the ground truth's names the sequence.
pub fn sequence_of(gt: &Annolist, gt_path: &Path, pred: &Annolist, pred_path: &Path) -> Result<Sequence> {
    if gt.annolist.len() != pred.annolist.len() {
        return Err(invalid(
            pred_path,
            format!("{} prediction frames, the ground truth has {}", pred.annolist.len(), gt.annolist.len()),
        ));
    }
    for (index, frame) in gt.annolist.iter().enumerate() {
        check_track_ids(gt_path, index, frame, false)?;
    }
    for (index, frame) in pred.annolist.iter().enumerate() {
        check_track_ids(pred_path, index, frame, true)?;
    }

    let mut frames = Vec::new();
    for (index, (gt_frame, pred_frame)) in gt.annolist.iter().zip(&pred.annolist).enumerate() {
        if gt_frame.annorect.is_empty() {
            continue;
        }
        let regions = gt_frame
            .ignore_regions
            .iter()
            .map(|region| Polygon::new(&region.point))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| {
                invalid(gt_path, format!("{}: an ignore region of fewer than 3 corners", frame_name(index, gt_frame)))
            })?;
        let gt_rects = kept_rects(&gt_frame.annorect, &regions);
        let pred_rects = kept_rects(&pred_frame.annorect, &regions);
        let required = !gt_rects.is_empty() && !pred_rects.is_empty();
        let gt_poses = gt_rects
            .iter()
            .map(|(rect, points)| {
                let context = || frame_name(index, gt_frame);
                let head = [rect.x1, rect.y1, rect.x2, rect.y2];
                let head_size = match head {
                    [Some(x1), Some(y1), Some(x2), Some(y2)] => {
                        let (dx, dy) = (x2.0 - x1.0, y2.0 - y1.0);
                        0.6 * (dx * dx + dy * dy).sqrt()
                    }
                    _ if required => {
                        return Err(invalid(gt_path, format!("{}: a rect without head box x1, y1, x2, y2", context())));
                    }
                    _ => f64::NAN,
                };
                let track_id = match rect.track_id {
                    Some(id) => id.0,
                    None if required => {
                        return Err(invalid(gt_path, format!("{}: a rect without track_id", context())));
                    }
                    None => 0,
                };
                Ok(GtPose { track_id, head_size, joints: joints(points).0 })
            })
            .collect::<Result<Vec<_>>>()?;
        let pred_poses = pred_rects
            .iter()
            .map(|(rect, points)| {
                let track_id = match rect.track_id {
                    Some(id) => id.0,
                    None if required => {
                        let context = frame_name(index, pred_frame);
                        return Err(invalid(pred_path, format!("{context}: a rect without track_id")));
                    }
                    None => 0,
                };
                let (joints, scores) = joints(points);
                Ok(PredPose { track_id, joints, scores })
            })
            .collect::<Result<Vec<_>>>()?;
        frames.push(TrackFrame { gt: gt_poses, predictions: pred_poses });
    }

    let stem = gt_path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
    let name = stem.split('.').next().unwrap_or_default().to_owned();
    Ok(Sequence { name, frames })
}

fn invalid(path: &Path, reason: String) -> Error {
    Error::invalid(path.display().to_string(), reason)
}

/// `frame 3 (images/x/00003.jpg)`, 0-based as the file's list.
fn frame_name(index: usize, frame: &AnnoFrame) -> String {
    match frame.image.first() {
        Some(image) if !image.name.is_empty() => format!("frame {index} ({})", image.name),
        _ => format!("frame {index}"),
    }
}

/// poseval's assertions on track ids, over every rect of the file (with joints or not).
fn check_track_ids(path: &Path, index: usize, frame: &AnnoFrame, unique: bool) -> Result<()> {
    let mut seen = HashSet::new();
    for id in frame.annorect.iter().filter_map(|r| r.track_id) {
        if id.0 >= MAX_TRACK_ID {
            return Err(invalid(
                path,
                format!("{}: track_id {} is not below {MAX_TRACK_ID}", frame_name(index, frame), id.0),
            ));
        }
        if unique && !seen.insert(id.0) {
            return Err(invalid(path, format!("{}: track_id {} appears twice", frame_name(index, frame), id.0)));
        }
    }
    Ok(())
}

/// The rects poseval keeps, with their joints after the ignore regions: those with
/// `annopoints[0].point` (`removeRectsWithoutPoints`), and where there are regions, only
/// those with a point outside every region (`removeIgnoredPointsRects`: a rect listing no
/// point at all is dropped there too, but kept in a frame without regions).
fn kept_rects<'a>(rects: &'a [AnnoRect], regions: &[Polygon]) -> Vec<(&'a AnnoRect, Vec<&'a AnnoPoint>)> {
    rects
        .iter()
        .filter_map(|rect| {
            let points = rect.annopoints.as_ref()?.first()?.point.as_ref()?;
            let kept: Vec<&AnnoPoint> =
                points.iter().filter(|p| !regions.iter().any(|r| r.contains(p.x.0, p.y.0))).collect();
            (regions.is_empty() || !kept.is_empty()).then_some((rect, kept))
        })
        .collect()
}

/// The first point of each joint id (poseval's `getPointGTbyID`), and its score.
fn joints(points: &[&AnnoPoint]) -> (Joints, JointScores) {
    let mut joints: Joints = [None; NUM_JOINTS];
    let mut scores: JointScores = [None; NUM_JOINTS];
    for point in points {
        let Some(j) = point.id.and_then(|id| usize::try_from(id.0).ok()).filter(|&j| j < NUM_JOINTS) else {
            continue;
        };
        if joints[j].is_none() {
            joints[j] = Some([point.x.0, point.y.0]);
            scores[j] = point.score.map(|s| s.0);
        }
    }
    (joints, scores)
}

/// An ignore region as shapely's `Polygon` of its corners.
struct Polygon {
    ring: Vec<[f64; 2]>,
}

impl Polygon {
    /// The ring closed by repeating the first corner (unless the last one is already it).
    /// `None` where shapely raises: a non-empty ring of fewer than 4 coordinates once closed.
    fn new(corners: &[RegionPoint]) -> Option<Self> {
        let mut ring: Vec<[f64; 2]> = corners.iter().map(|p| [p.x.0, p.y.0]).collect();
        if let (Some(&first), Some(&last)) = (ring.first(), ring.last())
            && first != last
        {
            ring.push(first);
        }
        (ring.is_empty() || ring.len() >= 4).then_some(Self { ring })
    }

    /// Shapely's `polygon.contains(point)`: strictly inside by the even-odd rule, the
    /// boundary excluded.
    fn contains(&self, x: f64, y: f64) -> bool {
        let mut inside = false;
        for edge in self.ring.windows(2) {
            let ([x0, y0], [x1, y1]) = (edge[0], edge[1]);
            let cross = (x1 - x0) * (y - y0) - (y1 - y0) * (x - x0);
            let within = x0.min(x1) <= x && x <= x0.max(x1) && y0.min(y1) <= y && y <= y0.max(y1);
            if cross == 0.0 && within {
                return false;
            }
            if (y0 > y) != (y1 > y) && x < x0 + (y - y0) * (x1 - x0) / (y1 - y0) {
                inside = !inside;
            }
        }
        inside
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corners(points: &[[f64; 2]]) -> Vec<RegionPoint> {
        points.iter().map(|&[x, y]| RegionPoint { x: Scalar(x), y: Scalar(y) }).collect()
    }

    #[test]
    fn polygons_contain_their_interior_only() {
        let square = Polygon::new(&corners(&[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])).unwrap();
        assert!(square.contains(1.0, 1.0));
        assert!(!square.contains(0.0, 1.0), "an edge");
        assert!(!square.contains(2.0, 2.0), "a corner");
        assert!(!square.contains(3.0, 1.0));
        let closed = Polygon::new(&corners(&[[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [0.0, 0.0]])).unwrap();
        assert!(closed.contains(0.5, 0.5) && !closed.contains(1.5, 1.5));
        // shapely: an empty polygon contains nothing; 2 corners are no ring
        assert!(!Polygon::new(&[]).unwrap().contains(0.0, 0.0));
        assert!(Polygon::new(&corners(&[[0.0, 0.0], [1.0, 1.0]])).is_none());
        assert!(Polygon::new(&corners(&[[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])).is_none());
    }

    #[test]
    fn rects_without_points_are_dropped_and_empty_ones_kept() {
        let rects: Vec<AnnoRect> = serde_json::from_str(
            r#"[{"track_id": [1]}, {"annopoints": []}, {"annopoints": [{}]},
                {"annopoints": [{"point": []}]},
                {"annopoints": [{"point": [{"id": [3], "x": [5], "y": [5]}, {"id": [3], "x": [9], "y": [9]}]}]}]"#,
        )
        .unwrap();
        let kept = kept_rects(&rects, &[]);
        assert_eq!(kept.len(), 2);
        assert!(kept[0].1.is_empty());
        assert_eq!(joints(&kept[1].1).0[3], Some([5.0, 5.0]), "the first point of an id counts");
        // in a frame with ignore regions a rect without points goes too
        let far = Polygon::new(&corners(&[[100.0, 100.0], [101.0, 100.0], [101.0, 101.0]])).unwrap();
        assert_eq!(kept_rects(&rects, &[far]).len(), 1);
    }
}
