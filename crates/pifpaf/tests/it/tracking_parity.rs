//! The tracking decoder against openpifpaf 0.13.11's `TrackingPose` on the oracle fields of
//! `shared/reference/fixtures/tracking` (made by `shared/reference/tracking_fixture.py`: a
//! camera pan over a coco-mini image, one clean sequence and one with noisy fields).
//!
//! The pose-similarity baselines against openpifpaf's `PoseSimilarity` on the same fields
//! (`reference/fixtures/tracking-baselines`, made by `reference/tracking_baseline_fixture.py`),
//! with every distance, on every frame and with one frame's fields zeroed.
//!
//! Per frame: the same tracked poses in the same order under the same track ids, keypoints
//! within 0.01 px (the fixture stores 4 decimals) and confidences and scores within 1e-4.

use std::path::{Path, PathBuf};

use pifpaf::headmeta::{Strides, TrackingHeads};
use pifpaf::metadata::Dataset;
use pifpaf::tracking::{PoseDistance, PoseSimilarity, PoseSimilarityConfig, TrackedPose, TrackingConfig, TrackingPose};
use serde::Deserialize;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference/fixtures/tracking")
}

#[derive(Deserialize)]
struct Meta {
    frames: usize,
    stride: usize,
}

#[derive(Deserialize)]
struct Tracked {
    track_id: u64,
    keypoints: Vec<f32>,
    score: f32,
}

fn read<T: for<'de> Deserialize<'de>>(path: &Path) -> T {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Where `ours` differs from `reference`, or `None`.
fn difference(ours: &TrackedPose, reference: &Tracked) -> Option<String> {
    if ours.track_id != reference.track_id {
        return Some(format!("track id {} vs {}", ours.track_id, reference.track_id));
    }
    if (ours.annotation.score - reference.score).abs() > 1e-4 {
        return Some(format!("score {} vs {}", ours.annotation.score, reference.score));
    }
    for (i, (k, r)) in ours.annotation.keypoints.iter().zip(reference.keypoints.chunks(3)).enumerate() {
        if (k.confidence - r[2]).abs() > 1e-4 || (k.x - r[0]).abs() > 0.01 || (k.y - r[1]).abs() > 0.01 {
            return Some(format!("keypoint {i}: ({}, {}, {}) vs {r:?}", k.x, k.y, k.confidence));
        }
    }
    None
}

/// Compares one frame's poses; `what` names the sequence and frame.
fn check_frame(what: &str, ours: &[TrackedPose], reference: &[Tracked]) {
    let ids = |ids: Vec<u64>| format!("{ids:?}");
    assert_eq!(
        ids(ours.iter().map(|p| p.track_id).collect()),
        ids(reference.iter().map(|p| p.track_id).collect()),
        "{what}: track ids"
    );
    for (o, r) in ours.iter().zip(reference) {
        if let Some(why) = difference(o, r) {
            panic!("{what}, track {}: {why}", r.track_id);
        }
    }
}

fn check_sequence(name: &str) {
    let dir = fixtures().join(name);
    let meta: Meta = read(&dir.join("meta.json"));
    let heads = TrackingHeads::new(Dataset::POSETRACK, Strides::new(meta.stride * 2, 2).unwrap());
    let mut tracker = TrackingPose::new(&heads.cif, &heads.caf, &heads.tcaf, TrackingConfig::default()).unwrap();
    let mut n_poses = 0;
    for frame in 0..meta.frames {
        let frame_dir = dir.join(format!("frame{frame}"));
        let fields = pifpaf::fields::read_npz(&frame_dir.join("fields.npz"), &["cif", "caf", "tcaf"]).unwrap();
        let ours = tracker.decode_frame(fields[0].view(), fields[1].view(), fields[2].view()).unwrap();
        let reference: Vec<Tracked> = read(&frame_dir.join("tracked.json"));
        check_frame(&format!("{name} frame {frame}"), &ours, &reference);
        n_poses += reference.len();
    }
    assert!(n_poses > 0, "{name}: the fixture tracks nobody");
    eprintln!("{name}: {} frames, {n_poses} tracked poses identical", meta.frames);
}

#[test]
fn clean_pan_tracks_as_openpifpaf() {
    check_sequence("seq-val217285");
}

#[test]
fn noisy_pan_tracks_as_openpifpaf() {
    check_sequence("seq-val350679-noise02");
}

#[test]
fn a_reset_starts_the_ids_again() {
    let dir = fixtures().join("seq-val217285");
    let meta: Meta = read(&dir.join("meta.json"));
    let heads = TrackingHeads::new(Dataset::POSETRACK, Strides::new(meta.stride * 2, 2).unwrap());
    let mut tracker = TrackingPose::new(&heads.cif, &heads.caf, &heads.tcaf, TrackingConfig::default()).unwrap();
    let run = |tracker: &mut TrackingPose| -> Vec<Vec<TrackedPose>> {
        (0..meta.frames)
            .map(|frame| {
                let path = dir.join(format!("frame{frame}/fields.npz"));
                let fields = pifpaf::fields::read_npz(&path, &["cif", "caf", "tcaf"]).unwrap();
                tracker.decode_frame(fields[0].view(), fields[1].view(), fields[2].view()).unwrap()
            })
            .collect()
    };
    let first = run(&mut tracker);
    tracker.reset();
    assert_eq!(run(&mut tracker), first);
}

fn check_baseline(name: &str, distance: &str, gap: Option<usize>) {
    let dir = fixtures().join(name);
    let meta: Meta = read(&dir.join("meta.json"));
    let heads = TrackingHeads::new(Dataset::POSETRACK, Strides::new(meta.stride * 2, 2).unwrap());
    let config = PoseSimilarityConfig {
        distance: match distance {
            "euclidean" => PoseDistance::euclidean(),
            "euclidean4" => PoseDistance::euclidean4(),
            _ => PoseDistance::oks(),
        },
        ..PoseSimilarityConfig::default()
    };
    let mut tracker = PoseSimilarity::new(&heads.cif, &heads.caf, config).unwrap();
    let suffix = gap.map_or(String::new(), |g| format!("-gap{g}"));
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../reference/fixtures/tracking-baselines")
        .join(name)
        .join(format!("{distance}{suffix}.json"));
    let reference: Vec<Vec<Tracked>> = read(&path);
    assert_eq!(reference.len(), meta.frames);
    for (frame, reference) in reference.iter().enumerate() {
        let path = dir.join(format!("frame{frame}/fields.npz"));
        let mut fields = pifpaf::fields::read_npz(&path, &["cif", "caf"]).unwrap();
        if gap == Some(frame) {
            fields.iter_mut().for_each(|f| f.fill(0.0));
        }
        let ours = tracker.decode_frame(fields[0].view(), fields[1].view()).unwrap();
        check_frame(&format!("{name} {distance}{suffix} frame {frame}"), &ours, reference);
    }
}

#[test]
fn pose_similarity_tracks_as_openpifpaf() {
    for name in ["seq-val217285", "seq-val350679-noise02"] {
        for distance in ["euclidean", "euclidean4", "oks"] {
            check_baseline(name, distance, None);
            check_baseline(name, distance, Some(3));
        }
    }
}
