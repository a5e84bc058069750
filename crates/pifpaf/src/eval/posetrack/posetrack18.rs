//! PoseTrack 2018 sequence files as poseval reads them: its `convert_videos` (`convert.py`:
//! `Video.from_new(...)[0].to_old()`), which turns a file without `annolist` (ground truth
//! or predictions in PoseTrack 2018's COCO-like layout, as openpifpaf writes them) into an
//! [`Annolist`].
//!
//! - Keypoints become joints by name (the category's `keypoints`, 15 or 17 names): poseval's
//!   joints ([`JOINT_NAMES`](super::JOINT_NAMES)) with PoseTrack 2018's `head_bottom` as the
//!   neck (joint 12); the ears have no joint.
//! - A keypoint at `0, 0` with visibility 0 is not annotated and not written; every other one
//!   is a joint, whatever its visibility, with its score from `scores` where the list is not
//!   empty.
//! - Each image is a frame, in the file's order, with the annotations whose `image_id` is
//!   its `id`, in the file's order: the head box `bbox_head` as `x1, y1, x2, y2`, the
//!   `track_id`, the pose `score` unless 0; its ignore regions from `ignore_regions_x` and
//!   `ignore_regions_y`.
//!
//! Not reproduced: poseval splits a file's images into videos by directory and keeps the
//! first; here a file is one sequence. poseval also looks each image up in its table of
//! PoseTrack 2018's file names, and fails on other names; here any name goes.

use std::path::{Path, PathBuf};

use super::annolist::{AnnoFrame, AnnoPoint, AnnoPoints, AnnoRect, Annolist, FrameImage, IgnoreRegion, RegionPoint};
use super::{NUM_JOINTS, Scalar, Sequence, sequence_of};
use crate::posetrack::PoseTrack18;
use crate::{Error, Result};

/// poseval's `POSETRACK18_LM_NAMES`: the PoseTrack 2018 keypoint of each joint id.
pub const KEYPOINT_OF_JOINT: [&str; NUM_JOINTS] = [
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
    "head_bottom",
    "nose",
    "head_top",
];

/// A PoseTrack 2018 file as poseval converts it (see the module docs); `path` names it in
/// errors.
pub fn annolist_from_posetrack18(file: &PoseTrack18, path: &Path) -> Result<Annolist> {
    let invalid = |reason: String| Error::invalid(path.display().to_string(), reason);
    let [category] = file.categories.as_slice() else {
        return Err(invalid(format!("{} categories, poseval takes one (person)", file.categories.len())));
    };
    if category.name != "person" || ![15, 17].contains(&category.keypoints.len()) {
        return Err(invalid(format!(
            "category {:?} with {} keypoints, poseval takes person with 15 or 17",
            category.name,
            category.keypoints.len()
        )));
    }
    let joints: Vec<Option<usize>> =
        category.keypoints.iter().map(|name| KEYPOINT_OF_JOINT.iter().position(|k| k == name)).collect();
    if let Some(missing) = KEYPOINT_OF_JOINT.iter().enumerate().find(|(j, _)| !joints.contains(&Some(*j))) {
        return Err(invalid(format!("no keypoint {}", missing.1)));
    }

    let mut frames = Vec::with_capacity(file.images.len());
    for image in &file.images {
        let id = image.id.ok_or_else(|| invalid(format!("image {}: no id", image.file_name)))?;
        let context = |what: &str| format!("image {} ({}): {what}", id, image.file_name);
        let mut annorect = Vec::new();
        for person in file.annotations.iter().filter(|a| a.image_id == id) {
            let person_context = || context(&format!("track {}", person.track_id));
            if person.keypoints.len() != 3 * joints.len() {
                let n = person.keypoints.len();
                return Err(invalid(format!("{}: {n} keypoint values, not 3 x {}", person_context(), joints.len())));
            }
            let mut points = Vec::new();
            for (k, (xyv, joint)) in person.keypoints.chunks_exact(3).zip(&joints).enumerate() {
                let (Some(joint), &[x, y, v]) = (joint, xyv) else { continue };
                let score = match person.scores.is_empty() {
                    true => None,
                    false => Some(Scalar(*person.scores.get(k).ok_or_else(|| {
                        let n = person.scores.len();
                        invalid(format!("{}: {n} scores for {} keypoints", person_context(), joints.len()))
                    })?)),
                };
                if x == 0.0 && y == 0.0 && v == 0.0 {
                    continue;
                }
                points.push(AnnoPoint { id: Some(Scalar(*joint as i64)), x: Scalar(x), y: Scalar(y), score });
            }
            let head = person.bbox_head;
            annorect.push(AnnoRect {
                x1: head.map(|[x, _, _, _]| Scalar(x)),
                y1: head.map(|[_, y, _, _]| Scalar(y)),
                x2: head.map(|[x, _, w, _]| Scalar(x + w)),
                y2: head.map(|[_, y, _, h]| Scalar(y + h)),
                track_id: Some(Scalar(person.track_id)),
                score: person.score.filter(|&s| s != 0.0).map(Scalar),
                annopoints: Some(vec![AnnoPoints { point: Some(points) }]),
            });
        }
        let ignore_regions = image
            .ignore_regions_x
            .iter()
            .zip(&image.ignore_regions_y)
            .map(|(xs, ys)| IgnoreRegion {
                point: xs.iter().zip(ys).map(|(&x, &y)| RegionPoint { x: Scalar(x), y: Scalar(y) }).collect(),
            })
            .collect();
        frames.push(AnnoFrame { image: vec![FrameImage { name: image.file_name.clone() }], annorect, ignore_regions });
    }
    Ok(Annolist { annolist: frames })
}

/// The evaluation's sequence of the ground truth `gt` (read from `path`) and predictions as
/// openpifpaf's metric writes them ([`PoseTrackWriter`](crate::posetrack::PoseTrackWriter)'s
/// document), both converted as poseval converts PoseTrack 2018 files, the predictions with
/// the ground truth's categories (openpifpaf writes those).
pub fn sequence_of_posetrack18(gt: &PoseTrack18, path: &Path, predictions: &PoseTrack18) -> Result<Sequence> {
    let pred_path = PathBuf::from(format!("{} (predictions)", path.display()));
    let pred = PoseTrack18 { categories: gt.categories.clone(), ..predictions.clone() };
    let gt_annolist = annolist_from_posetrack18(gt, path)?;
    sequence_of(&gt_annolist, path, &annolist_from_posetrack18(&pred, &pred_path)?, &pred_path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::posetrack::{PoseTrackAnnotation, PoseTrackCategory, PoseTrackImage};

    fn file() -> PoseTrack18 {
        let mut keypoints = vec![0.0; 51];
        keypoints[..3].copy_from_slice(&[10.0, 20.0, 1.0]); // nose
        keypoints[3..6].copy_from_slice(&[11.0, 30.0, 0.0]); // head bottom, not visible but placed
        keypoints[9..12].copy_from_slice(&[5.0, 5.0, 1.0]); // an ear: no joint
        PoseTrack18 {
            images: vec![
                PoseTrackImage::new("a/0.jpg", 7),
                PoseTrackImage {
                    ignore_regions_x: vec![vec![0.0, 9.0, 9.0]],
                    ignore_regions_y: vec![vec![0.0, 0.0, 9.0]],
                    ..PoseTrackImage::new("a/1.jpg", 8)
                },
            ],
            annotations: vec![PoseTrackAnnotation {
                image_id: 7,
                track_id: 3,
                keypoints,
                bbox_head: Some([1.0, 2.0, 10.0, 20.0]),
                ..Default::default()
            }],
            categories: vec![PoseTrackCategory::person()],
        }
    }

    #[test]
    fn keypoints_become_poseval_joints() {
        let annolist = annolist_from_posetrack18(&file(), "f.json".as_ref()).unwrap();
        assert_eq!(annolist.annolist.len(), 2);
        let rect = &annolist.annolist[0].annorect[0];
        assert_eq!(
            (rect.x1, rect.y1, rect.x2, rect.y2),
            (Some(Scalar(1.0)), Some(Scalar(2.0)), Some(Scalar(11.0)), Some(Scalar(22.0)))
        );
        assert_eq!((rect.track_id, rect.score), (Some(Scalar(3)), None));
        let points = rect.annopoints.as_ref().unwrap()[0].point.as_ref().unwrap();
        let ids: Vec<i64> = points.iter().map(|p| p.id.unwrap().0).collect();
        assert_eq!(ids, [13, 12], "nose, head bottom as the neck; the ear has no joint");
        assert!(annolist.annolist[1].annorect.is_empty());
        assert_eq!(annolist.annolist[1].ignore_regions[0].point.len(), 3);
    }

    #[test]
    fn scores_and_bad_files() {
        let mut f = file();
        f.annotations[0].scores = vec![0.5; 17];
        f.annotations[0].score = Some(0.7);
        let annolist = annolist_from_posetrack18(&f, "f.json".as_ref()).unwrap();
        let rect = &annolist.annolist[0].annorect[0];
        assert_eq!(rect.score, Some(Scalar(0.7)));
        assert_eq!(rect.annopoints.as_ref().unwrap()[0].point.as_ref().unwrap()[0].score, Some(Scalar(0.5)));
        f.annotations[0].scores = vec![0.5; 3];
        let err = annolist_from_posetrack18(&f, "f.json".as_ref()).unwrap_err().to_string();
        assert!(err.contains("f.json") && err.contains("3 scores for 17 keypoints"), "{err}");
        f.categories[0].keypoints.pop();
        let err = annolist_from_posetrack18(&f, "f.json".as_ref()).unwrap_err().to_string();
        assert!(err.contains("16 keypoints"), "{err}");
    }
}
