//! `pifpaf video` end to end with the detector fixture (a shufflenetv2k16 fitted to six
//! coco-mini images, so it finds people only on those images as they are): a static "video"
//! of one of them as an image directory and as a lossless video file, through the
//! pose-similarity tracker; the tracking network fixture through the TCAF tracker. Needs the
//! `ffmpeg` program (`.ci/run` installs it).

use crate::common::{pifpaf, shared, temp_dir};

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

const FRAMES: usize = 4;

fn detector() -> PathBuf {
    shared().join("reference/fixtures/detector/shufflenetv2k16-detector.pkl")
}

fn image() -> PathBuf {
    shared().join("data/coco-mini/train2017/000000000790.jpg")
}

/// A directory of `FRAMES` copies of the image.
fn frames(dir: &Path) -> PathBuf {
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for k in 0..FRAMES {
        std::fs::copy(image(), frames.join(format!("{k:03}.jpg"))).unwrap();
    }
    frames
}

fn lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// The poses of `predict` on the image, for comparison.
fn predicted() -> Vec<Value> {
    let output = pifpaf(&[
        "predict",
        "--checkpoint",
        detector().to_str().unwrap(),
        "--long-edge",
        "321",
        image().to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let line: Value = serde_json::from_slice(&output.stdout).unwrap();
    line["predictions"].as_array().unwrap().clone()
}

/// Every frame has the predicted poses (keypoints within 0.01 px), under the same ids 1..N.
fn check_tracks(frames: &[Value], predicted: &[Value]) {
    assert_eq!(frames.len(), FRAMES);
    assert!(!predicted.is_empty());
    for (k, frame) in frames.iter().enumerate() {
        assert_eq!(frame["frame"], k + 1);
        let poses = frame["predictions"].as_array().unwrap();
        let ids: Vec<u64> = poses.iter().map(|p| p["id_"].as_u64().unwrap()).collect();
        assert_eq!(ids, (1..=predicted.len() as u64).collect::<Vec<_>>(), "frame {k}");
        for pose in poses {
            let keypoints =
                |p: &Value| p["keypoints"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect::<Vec<_>>();
            let ours = keypoints(pose);
            let same = predicted.iter().any(|p| keypoints(p).iter().zip(&ours).all(|(a, b)| (a - b).abs() <= 0.011));
            assert!(same, "frame {k}: pose {} is none of predict's", pose["id_"]);
        }
    }
}

#[test]
fn an_image_sequence_is_tracked_with_every_output() {
    let tmp = temp_dir("video-images");
    let dir = tmp.path();
    let frames = frames(dir);
    let (json, posetrack, video) = (dir.join("out.jsonl"), dir.join("posetrack.json"), dir.join("out.mp4"));
    let output = pifpaf(&[
        "video",
        "--source",
        frames.to_str().unwrap(),
        "--checkpoint",
        detector().to_str().unwrap(),
        "--long-edge",
        "321",
        "--json-output",
        json.to_str().unwrap(),
        "--posetrack-output",
        posetrack.to_str().unwrap(),
        "--video-output",
        video.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(String::from_utf8_lossy(&output.stderr).contains("fps"), "no FPS report");
    let predicted = predicted();
    check_tracks(&lines(&json), &predicted);

    let posetrack: Value = serde_json::from_str(&std::fs::read_to_string(&posetrack).unwrap()).unwrap();
    assert_eq!(posetrack["images"].as_array().unwrap().len(), FRAMES);
    let annotations = posetrack["annotations"].as_array().unwrap();
    assert_eq!(annotations.len(), FRAMES * predicted.len());
    assert!(annotations.iter().all(|a| a["keypoints"].as_array().unwrap().len() == 51 && a["track_id"].is_u64()));

    let probe = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-show_entries", "stream=width,height,nb_read_frames", "-of", "csv=p=0"])
        .arg(&video)
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&probe.stdout).trim(), format!("640,422,{FRAMES}"));
}

#[test]
fn a_video_file_is_tracked_and_frames_are_selected() {
    let tmp = temp_dir("video-file");
    let dir = tmp.path();
    // PNG frames decoded as predict decodes the JPEG, into lossless RGB video, so the fitted
    // detector sees the image as it is
    let pixels = pifpaf::preprocess::read_image(&image()).unwrap();
    for k in 0..FRAMES {
        pixels.save(dir.join(format!("{k:03}.png"))).unwrap();
    }
    let video = dir.join("static.mkv");
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-framerate", "5", "-i"])
        .arg(dir.join("%03d.png"))
        .args(["-c:v", "ffv1", "-pix_fmt", "bgr0"])
        .arg(&video)
        .status()
        .unwrap();
    assert!(status.success());
    let output = pifpaf(&[
        "video",
        "--source",
        video.to_str().unwrap(),
        "--checkpoint",
        detector().to_str().unwrap(),
        "--long-edge",
        "321",
        "--posesimilarity-distance",
        "oks",
    ]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let lines: Vec<Value> =
        String::from_utf8_lossy(&output.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    check_tracks(&lines, &predicted());

    let output = pifpaf(&[
        "video",
        "--source",
        video.to_str().unwrap(),
        "--checkpoint",
        detector().to_str().unwrap(),
        "--long-edge",
        "321",
        "--start-frame",
        "1",
        "--max-frames",
        "2",
        "-q",
    ]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(String::from_utf8_lossy(&output.stdout).lines().count(), 2);
}

#[test]
fn a_tracking_network_tracks_with_the_tcaf() {
    let tmp = temp_dir("video-tcaf");
    let dir = tmp.path();
    let frames = frames(dir);
    let checkpoint = shared().join("reference/fixtures/network/tshufflenetv2k16/tshufflenetv2k16.pkl");
    let output = pifpaf(&[
        "video",
        "--source",
        frames.to_str().unwrap(),
        "--checkpoint",
        checkpoint.to_str().unwrap(),
        "--long-edge",
        "161",
        "-q",
    ]);
    // the fixture's weights are random: it runs, frame by frame, and tracks whatever it finds
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert_eq!(String::from_utf8_lossy(&output.stdout).lines().count(), FRAMES);
}

#[test]
fn bad_sources_and_decoders_are_one_line_errors() {
    let tmp = temp_dir("video-errors");
    let dir = tmp.path();
    let frames = frames(dir);
    let not_a_video = dir.join("notes.mp4");
    std::fs::write(&not_a_video, "not a video").unwrap();
    let missing = dir.join("missing.mp4");
    let checkpoint = detector();
    let cases: [(&[&str], &str); 3] = [
        (&["--source", missing.to_str().unwrap()], "missing.mp4"),
        (&["--source", not_a_video.to_str().unwrap()], "notes.mp4"),
        (&["--source", frames.to_str().unwrap(), "--decoder", "trackingpose"], "tracking network"),
    ];
    for (extra, expected) in cases {
        let mut args = vec!["video", "--checkpoint", checkpoint.to_str().unwrap()];
        args.extend_from_slice(extra);
        let output = pifpaf(&args);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{extra:?} succeeded");
        assert!(stderr.contains(expected) && stderr.starts_with("pifpaf: error"), "{extra:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
fn a_frame_that_does_not_decode_is_skipped_with_a_warning() {
    let tmp = temp_dir("video-broken-frame");
    let dir = tmp.path();
    let frames = frames(dir);
    std::fs::write(frames.join("001b.jpg"), b"not a jpeg").unwrap();
    let checkpoint = detector();
    let output = pifpaf(&[
        "video",
        "--source",
        frames.to_str().unwrap(),
        "--checkpoint",
        checkpoint.to_str().unwrap(),
        "--long-edge",
        "321",
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("001b.jpg") && stderr.contains("frame skipped"), "{stderr}");
    let lines = String::from_utf8_lossy(&output.stdout).lines().count();
    assert_eq!(lines, FRAMES, "the other frames are all tracked");
}
