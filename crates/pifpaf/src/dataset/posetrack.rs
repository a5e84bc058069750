//! PoseTrack 2018 training pairs (openpifpaf `plugins.posetrack.datasets.Posetrack2018` with the
//! training data module's `group=[(0, -12), (0, -8), (0, -4)]` and `only_annotated`): every
//! annotated frame of every sequence with the annotated frame 4, 8 and 12 frames before it, each
//! pair a sample; its annotations read as openpifpaf's `NormalizePosetrack` and
//! `AddCrowdForIncompleteHead` leave them.
//!
//! The files are PoseTrack 2018's ([`crate::posetrack`]), one JSON per sequence: `images` (with
//! `file_name`, `frame_id`, and `ignore_regions_x` / `ignore_regions_y` polygons) and
//! `annotations` (with `image_id` equal to a frame's `frame_id`, `track_id`, 17 `keypoints`,
//! `bbox`, `bbox_head`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::augment::Sample;
use crate::encoder::rescaler::GroundTruth;
use crate::posetrack::PoseTrack18;
use crate::preprocess::read_image;
use crate::{Error, Result};

/// How far back the previous frame of a pair is (openpifpaf's frame groups).
pub const INTERVALS: [usize; 3] = [12, 8, 4];

/// The track id of crowd regions (openpifpaf's ignore regions and incomplete heads).
pub const CROWD_TRACK: i64 = -1;

/// One frame: its image file and its people (no crowds yet), with their tracks.
#[derive(Debug, Clone)]
struct Frame {
    file: PathBuf,
    people: Vec<(i64, RawPerson)>,
    ignore_regions: Vec<[f32; 4]>,
}

#[derive(Debug, Clone)]
struct RawPerson {
    keypoints: Vec<[f32; 3]>,
    bbox: Option<[f32; 4]>,
    bbox_head: Option<[f32; 4]>,
}

/// The frame pairs of a set of PoseTrack 2018 sequence files.
#[derive(Debug)]
pub struct PoseTrackPairs {
    frames: Vec<Frame>,
    /// Per pair: the current and the previous frame (indices into `frames`) and the sequence.
    pairs: Vec<(usize, usize, usize)>,
    n_keypoints: usize,
}

impl PoseTrackPairs {
    /// Reads the sequence files `files` (images relative to `data_root`) of a pose with
    /// `n_keypoints` keypoints.
    pub fn open(files: &[PathBuf], data_root: &Path, n_keypoints: usize) -> Result<Self> {
        let (mut frames, mut pairs) = (Vec::new(), Vec::new());
        for (sequence, path) in files.iter().enumerate() {
            let file = PoseTrack18::read(path)?;
            let mut by_frame: HashMap<u64, Vec<(i64, RawPerson)>> = HashMap::new();
            for a in file.annotations {
                let keypoints: Vec<[f32; 3]> = match a.keypoints.len() {
                    n if n == 3 * n_keypoints => {
                        a.keypoints.chunks_exact(3).map(|k| [k[0] as f32, k[1] as f32, k[2] as f32]).collect()
                    }
                    n => {
                        return Err(Error::invalid(
                            format!("{}: track {} in frame {}", path.display(), a.track_id, a.image_id),
                            format!("{n} keypoint values, not 3 x {n_keypoints}"),
                        ));
                    }
                };
                let what = || format!("{}: track {} in frame {}", path.display(), a.track_id, a.image_id);
                if a.bbox.iter().chain(&a.bbox_head).flatten().any(|v| !v.is_finite()) {
                    return Err(Error::invalid(what(), "non-finite box"));
                }
                // openpifpaf asserts that a person without a box has no keypoints
                if a.bbox.is_none() && keypoints.iter().any(|k| k[2] > 0.0) {
                    return Err(Error::invalid(what(), "keypoints without a bbox"));
                }
                let as_f32 = |b: [f64; 4]| b.map(|v| v as f32);
                let person = RawPerson { keypoints, bbox: a.bbox.map(as_f32), bbox_head: a.bbox_head.map(as_f32) };
                by_frame.entry(a.image_id).or_default().push((a.track_id, person));
            }
            let first = frames.len();
            for image in file.images {
                let regions = image.ignore_regions_x.iter().zip(&image.ignore_regions_y);
                let ignore_regions = regions.filter_map(|(xs, ys)| polygon_box(xs, ys)).collect();
                let people = by_frame.remove(&image.frame_id).unwrap_or_default();
                frames.push(Frame { file: data_root.join(&image.file_name), people, ignore_regions });
            }
            for i in first..frames.len() {
                for back in INTERVALS {
                    if i >= first + back && !frames[i].people.is_empty() && !frames[i - back].people.is_empty() {
                        pairs.push((i, i - back, sequence));
                    }
                }
            }
        }
        if pairs.is_empty() {
            return Err(Error::invalid("PoseTrack annotations", "no two annotated frames 4, 8 or 12 apart"));
        }
        Ok(Self { frames, pairs, n_keypoints })
    }

    /// The number of pairs.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether there are no pairs (never: [`open`](Self::open) refuses that).
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// The sequence of pair `index` (frames of different sequences show different people).
    pub fn sequence(&self, index: usize) -> usize {
        self.pairs[index].2
    }

    /// Pair `index` as `[current, previous]` samples, each person's track in `track_ids`.
    pub fn read(&self, index: usize) -> Result<[Sample; 2]> {
        let (current, previous, _) = self.pairs[index];
        Ok([self.sample(current)?, self.sample(previous)?])
    }

    /// Frame `index` with openpifpaf's `NormalizePosetrack` and `AddCrowdForIncompleteHead`:
    /// every labelled keypoint visible (PoseTrack does not tell visible from occluded), those
    /// outside the image unlabelled, the ignore regions and the heads of people without all
    /// three head keypoints as crowds.
    fn sample(&self, index: usize) -> Result<Sample> {
        let frame = &self.frames[index];
        let image = read_image(&frame.file)?;
        let (w, h) = (image.width() as f32 - 1.0, image.height() as f32 - 1.0);
        let crowd = |bbox: [f32; 4]| GroundTruth { keypoints: vec![[0.0; 3]; self.n_keypoints], bbox, iscrowd: true };
        let (mut annotations, mut track_ids) = (Vec::new(), Vec::new());
        let mut heads = Vec::new();
        for (track, person) in &frame.people {
            let keypoints: Vec<[f32; 3]> = person
                .keypoints
                .iter()
                .map(|&[x, y, v]| {
                    let inside = (0.0..=w).contains(&x) && (0.0..=h).contains(&y);
                    [x, y, if v > 0.0 && inside { 2.0 } else { 0.0 }]
                })
                .collect();
            if keypoints.iter().take(3).any(|k| k[2] == 0.0)
                && let Some(head) = person.bbox_head
            {
                heads.push(crowd(head));
            }
            annotations.push(GroundTruth { keypoints, bbox: person.bbox.unwrap_or([0.0; 4]), iscrowd: false });
            track_ids.push(*track);
        }
        // in openpifpaf's order: the people, the ignore regions, the incomplete heads
        let crowds: Vec<GroundTruth> = frame.ignore_regions.iter().map(|&bbox| crowd(bbox)).chain(heads).collect();
        track_ids.extend(std::iter::repeat_n(CROWD_TRACK, crowds.len()));
        annotations.extend(crowds);
        Ok(Sample { track_ids, ..Sample::new(image, annotations) })
    }
}

/// The box `[x, y, w, h]` around an ignore region's polygon; `None` for an empty one.
fn polygon_box(xs: &[f64], ys: &[f64]) -> Option<[f32; 4]> {
    let range = |v: &[f64]| {
        let (lo, hi) =
            v.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &x| (lo.min(x as f32), hi.max(x as f32)));
        (lo.is_finite() && hi.is_finite()).then_some((lo, hi))
    };
    let ((x0, x1), (y0, y1)) = (range(xs)?, range(ys)?);
    Some([x0, y0, x1 - x0, y1 - y0])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sequence of `n` 64x48 frames, people in the frames `annotated`, one track each, the
    /// first with an ignore region; written to a fresh temp dir, removed when the returned
    /// guard drops.
    fn sequence(name: &str, n: u64, annotated: &[u64]) -> (tempfile::TempDir, PathBuf, PathBuf) {
        let tmp = tempfile::Builder::new().prefix(&format!("pifpaf-posetrack-{name}-")).tempdir().unwrap();
        let dir = tmp.path().to_path_buf();
        std::fs::create_dir_all(dir.join("images")).unwrap();
        let images: Vec<_> = (0..n)
            .map(|f| {
                let file = format!("images/{f:03}.png");
                image::RgbImage::new(64, 48).save(dir.join(&file)).unwrap();
                let mut image = serde_json::json!({"file_name": file, "frame_id": 100 + f, "id": 100 + f});
                if f == 0 {
                    image["ignore_regions_x"] = serde_json::json!([[1.0, 9.0, 5.0], []]);
                    image["ignore_regions_y"] = serde_json::json!([[2.0, 2.0, 8.0], []]);
                }
                image
            })
            .collect();
        let annotations: Vec<_> = annotated
            .iter()
            .map(|&f| {
                let mut keypoints = vec![0.0f32; 51];
                // nose labelled 1, head bottom outside the image, a shoulder labelled
                keypoints[..3].copy_from_slice(&[10.0, 10.0, 1.0]);
                keypoints[3..6].copy_from_slice(&[70.0, 10.0, 1.0]);
                keypoints[15..18].copy_from_slice(&[20.0, 30.0, 1.0]);
                serde_json::json!({"image_id": 100 + f, "track_id": 7, "keypoints": keypoints,
                                   "bbox": [5.0, 5.0, 30.0, 40.0], "bbox_head": [5.0, 5.0, 10.0, 10.0]})
            })
            .collect();
        let file = dir.join("seq.json");
        std::fs::write(&file, serde_json::json!({"images": images, "annotations": annotations}).to_string()).unwrap();
        (tmp, file, dir)
    }

    #[test]
    fn pairs_are_annotated_frames_4_8_and_12_apart() {
        let annotated: Vec<u64> = (0..20).step_by(4).collect();
        let (_tmp, file, dir) = sequence("pairs", 20, &annotated);
        let pairs = PoseTrackPairs::open(&[file], &dir, 17).unwrap();
        // 4 -> 0; 8 -> 4, 0; 12 -> 8, 4, 0; 16 -> 12, 8, 4
        assert_eq!(pairs.len(), 9);
        assert_eq!(pairs.pairs[0], (4, 0, 0));
    }

    #[test]
    fn frames_read_as_normalize_posetrack_leaves_them() {
        let (_tmp, file, dir) = sequence("frames", 5, &[0, 4]);
        let pairs = PoseTrackPairs::open(&[file], &dir, 17).unwrap();
        let [current, previous] = pairs.read(0).unwrap();
        assert_eq!(current.track_ids, [7, CROWD_TRACK]);
        // the previous frame (0): the person, its ignore region, its incomplete head
        assert_eq!(previous.track_ids, [7, CROWD_TRACK, CROWD_TRACK]);
        let person = &previous.annotations[0];
        assert_eq!(person.keypoints[0], [10.0, 10.0, 2.0]);
        assert_eq!(person.keypoints[1][2], 0.0, "outside the image");
        assert_eq!(previous.annotations[1].bbox, [1.0, 2.0, 8.0, 6.0]);
        assert!(previous.annotations[1].iscrowd && previous.annotations[2].iscrowd);
        assert_eq!(previous.annotations[2].bbox, [5.0, 5.0, 10.0, 10.0]);
    }

    #[test]
    fn bad_files_name_themselves() {
        let (_tmp, file, dir) = sequence("bad", 5, &[0]);
        let error = PoseTrackPairs::open(std::slice::from_ref(&file), &dir, 17).unwrap_err().to_string();
        assert!(error.contains("4, 8 or 12 apart"), "{error}");
        std::fs::write(&file, "{").unwrap();
        let error = PoseTrackPairs::open(std::slice::from_ref(&file), &dir, 17).unwrap_err().to_string();
        assert!(error.contains("seq.json"), "{error}");
    }
}
