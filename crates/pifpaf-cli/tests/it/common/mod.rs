//! Helpers shared by the integration tests of the `pifpaf` binary.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `../shared` beside the checkout.
pub fn shared() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
}

/// The tiny checkpoints of `reference/tiny_checkpoints.py`.
pub fn tiny() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/tiny")
}

/// Runs the binary.
pub fn pifpaf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pifpaf")).args(args).output().unwrap()
}

/// A fresh, empty directory for one test, removed (with what it holds) when the guard drops,
/// also when the test panics: bind it for the whole test (`let tmp = temp_dir("x");
/// let dir = tmp.path();`), never `temp_dir("x").path()`, which removes it at once.
pub fn temp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("pifpaf-cli-{name}-")).tempdir().unwrap()
}

/// A PoseTrack 2018 sequence folder under `root`: 13 frames, crops of a coco-mini image moving
/// 2 px a frame, its people annotated (as tracks 0, 1, ...) in every fourth frame, PoseTrack's
/// person category.
pub fn posetrack_sequence(root: &Path) -> PathBuf {
    let image_id = 790;
    let coco_path = shared().join("data/coco-mini/annotations/person_keypoints_train2017.json");
    let coco: serde_json::Value = serde_json::from_slice(&std::fs::read(coco_path).unwrap()).unwrap();
    let image = pifpaf::preprocess::read_image(&shared().join("data/coco-mini/train2017/000000000790.jpg")).unwrap();
    std::fs::create_dir_all(root.join("images/seq")).unwrap();
    let people: Vec<&serde_json::Value> = coco["annotations"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["image_id"] == image_id && a["iscrowd"] == 0)
        .collect();
    let (mut images, mut annotations) = (Vec::new(), Vec::new());
    for frame in 0..13u32 {
        let dx = 2 * frame;
        let crop = pifpaf::image::imageops::crop_imm(&image, dx, 0, 560, 400).to_image();
        let file_name = format!("images/seq/{frame:06}.png");
        crop.save(root.join(&file_name)).unwrap();
        images.push(serde_json::json!({"file_name": file_name, "frame_id": frame, "id": frame}));
        if frame % 4 != 0 {
            continue;
        }
        for (track, person) in people.iter().enumerate() {
            let mut keypoints: Vec<f64> =
                person["keypoints"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            for k in keypoints.chunks_mut(3) {
                k[0] -= f64::from(dx);
            }
            let bbox: Vec<f64> = person["bbox"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            annotations.push(serde_json::json!({
                "image_id": frame, "track_id": track, "keypoints": keypoints,
                "bbox": [bbox[0] - f64::from(dx), bbox[1], bbox[2], bbox[3]],
                "bbox_head": [bbox[0] - f64::from(dx), bbox[1], bbox[2] / 3.0, bbox[3] / 5.0],
            }));
        }
    }
    let dir = root.join("annotations/train");
    std::fs::create_dir_all(&dir).unwrap();
    let categories = [serde_json::to_value(pifpaf::posetrack::PoseTrackCategory::person()).unwrap()];
    let sequence = serde_json::json!({"images": images, "annotations": annotations, "categories": categories});
    std::fs::write(dir.join("seq.json"), sequence.to_string()).unwrap();
    dir
}
