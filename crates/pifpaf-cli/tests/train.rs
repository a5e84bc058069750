//! `pifpaf train` end to end on two coco-mini train images (the CI smoke version of the
//! learning run): the loss is finite and falls over a few steps on the same batch, every epoch
//! writes a checkpoint that `pifpaf predict` loads, and bad inputs fail with one-line errors.

mod common;

use common::{pifpaf, shared, temp_dir};

use std::path::{Path, PathBuf};

use pifpaf::checkpoint::saved::SavedModel;
use serde_json::Value;

/// A COCO file with the first `n` images of coco-mini train that show people with keypoints.
fn subset(dir: &Path, n: usize) -> PathBuf {
    let path = shared().join("data/coco-mini/annotations/person_keypoints_train2017.json");
    let mut coco: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let mut keep = Vec::new();
    for image in coco["images"].as_array().unwrap() {
        let id = image["id"].as_u64().unwrap();
        let people = coco["annotations"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|a| a["image_id"] == id && a["iscrowd"] == 0 && a["num_keypoints"].as_u64().unwrap_or(0) > 5);
        if people.count() > 0 && keep.len() < n {
            keep.push(id);
        }
    }
    coco["images"] = coco["images"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|i| keep.contains(&i["id"].as_u64().unwrap()))
        .cloned()
        .collect();
    let annotations: Vec<Value> = coco["annotations"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| keep.contains(&a["image_id"].as_u64().unwrap()))
        .cloned()
        .collect();
    coco["annotations"] = annotations.into();
    let out = dir.join("train.json");
    std::fs::write(&out, coco.to_string()).unwrap();
    out
}

fn train_args(annotations: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let images = shared().join("data/coco-mini/train2017");
    let mut args: Vec<String> = [
        "train",
        "--cocokp-train-annotations",
        &annotations.display().to_string(),
        "--cocokp-train-image-dir",
        &images.display().to_string(),
        "--cocokp-square-edge",
        "161",
        "--cocokp-upsample",
        "2",
        "--batch-size",
        "2",
        "--out",
        &out.display().to_string(),
        "--quiet",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    if !extra.contains(&"--basenet") {
        args.extend(["--basenet".to_owned(), "shufflenetv2k-mini".to_owned()]);
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

fn log(out: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(format!("{}.log", out.display())).unwrap();
    text.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn training_lowers_the_loss_and_writes_checkpoints_predict_loads() {
    let dir = temp_dir("train");
    let annotations = subset(&dir, 2);
    let out = dir.join("model.pt");
    let args = train_args(
        &annotations,
        &out,
        &[
            "--epochs",
            "4",
            "--cocokp-no-augmentation",
            "--lr",
            "0.001",
            "--momentum",
            "0.95",
            "--clip-grad-value",
            "10",
            "--lr-warm-up-start-epoch=-1",
            "--lr-warm-up-epochs",
            "0",
        ],
    );
    let run = pifpaf(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));

    let steps: Vec<f64> =
        log(&out).iter().filter(|l| l["type"] == "train").map(|l| l["loss"].as_f64().unwrap()).collect();
    assert_eq!(steps.len(), 4, "one batch of two images a epoch");
    assert!(steps.iter().all(|l| l.is_finite() && *l > 0.0), "{steps:?}");
    assert!(steps[3] < steps[0], "the loss on the same batch does not fall: {steps:?}");
    for epoch in 1..=4 {
        assert!(Path::new(&format!("{}.epoch{epoch:03}", out.display())).exists());
    }

    let image = shared().join("data/coco-mini/train2017").join("000000000036.jpg");
    let image = if image.exists() {
        image
    } else {
        std::fs::read_dir(shared().join("data/coco-mini/train2017")).unwrap().next().unwrap().unwrap().path()
    };
    let predictions = dir.join("predictions");
    std::fs::create_dir_all(&predictions).unwrap();
    let run = pifpaf(&[
        "predict",
        &image.display().to_string(),
        "--checkpoint",
        &out.display().to_string(),
        "--json-output",
        &predictions.display().to_string(),
        "--quiet",
    ]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let name = format!("{}.predictions.json", image.file_name().unwrap().to_string_lossy());
    let poses: Value = serde_json::from_slice(&std::fs::read(predictions.join(name)).unwrap()).unwrap();
    assert!(poses.is_array());
}

#[test]
fn bad_training_inputs_fail_with_one_line() {
    let dir = temp_dir("train-bad");
    let out = dir.join("model.pt");
    let missing = dir.join("missing.json");
    let empty = dir.join("empty.json");
    std::fs::write(&empty, r#"{"images": [], "annotations": []}"#).unwrap();
    let broken = dir.join("broken.json");
    std::fs::write(&broken, "{").unwrap();
    for (annotations, extra, needle) in [
        (&missing, &[][..], "missing.json"),
        (&empty, &[][..], "no image"),
        (&broken, &[][..], "broken.json"),
        (&empty, &["--basenet", "vgg16"][..], "unknown base network"),
        (&empty, &["--batch-size", "0"][..], "batch-size"),
    ] {
        let args = train_args(annotations, &out, extra);
        let run = pifpaf(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{annotations:?} {extra:?}");
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(needle), "{needle}: {stderr}");
    }
}

#[test]
fn a_run_killed_mid_epoch_resumes_to_the_same_network() {
    let dir = temp_dir("train-resume");
    let annotations = subset(&dir, 8);
    let extra = ["--epochs", "3", "--lr", "0.001", "--momentum", "0.95", "--clip-grad-value", "10", "--seed", "5"];
    let (whole, killed) = (dir.join("whole.pt"), dir.join("killed.pt"));
    let args = train_args(&annotations, &whole, &extra);
    let run = pifpaf(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));

    // kill the second run once its second epoch has begun
    let args = train_args(&annotations, &killed, &extra);
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_pifpaf")).args(&args).spawn().unwrap();
    let log_path = PathBuf::from(format!("{}.log", killed.display()));
    let started = std::time::Instant::now();
    loop {
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        if text.lines().any(|l| l.contains(r#""type":"train""#) && l.contains(r#""epoch":1,"#)) {
            break;
        }
        assert!(started.elapsed().as_secs() < 120, "the second epoch never started");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!Path::new(&format!("{}.epoch003", killed.display())).exists(), "killed too late");
    let state: Value =
        serde_json::from_slice(&std::fs::read(format!("{}.state.json", killed.display())).unwrap()).unwrap();
    assert_eq!(state["epoch"], 1);

    let mut args = train_args(&annotations, &killed, &extra);
    args.push("--resume".into());
    let run = pifpaf(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let (mut a, mut b) = (SavedModel::open(&whole).unwrap(), SavedModel::open(&killed).unwrap());
    assert_eq!(a.tree(), b.tree());
    let names: Vec<String> = a.tensors().iter().map(|(n, _)| n.to_string()).collect();
    assert_eq!(names.len(), b.tensors().len());
    for name in names {
        assert!(a.read_f32(&name).unwrap() == b.read_f32(&name).unwrap(), "{name} differs after resuming");
    }

    // resuming a finished run says so
    let run = pifpaf(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("epochs are done"));
}

#[test]
fn a_tracking_network_trains_on_frame_pairs_and_tracks_in_video() {
    let dir = temp_dir("train-tracking");
    let annotations = subset(&dir, 2);
    let out = dir.join("tracking");
    let args = train_args(
        &annotations,
        &out,
        &["--dataset", "cocokpst", "--basenet", "tshufflenetv2k-mini", "--epochs", "2", "--adam", "--lr", "0.001"],
    );
    let run = pifpaf(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let steps: Vec<Value> = log(&out).into_iter().filter(|l| l["type"] == "train").collect();
    assert_eq!(steps.len(), 2);
    for step in &steps {
        // confidence, vector and scale losses of the cif, caf and tcaf heads
        let heads = step["head_losses"].as_array().unwrap();
        assert_eq!(heads.len(), 9, "{step}");
        assert!(heads.iter().all(|l| l.as_f64().is_some_and(f64::is_finite)), "{step}");
    }

    // the trained tracking network runs in `pifpaf video`, through its TCAF decoder
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    let image = shared().join("data/coco-mini/train2017/000000000790.jpg");
    for k in 0..3 {
        std::fs::copy(&image, frames.join(format!("{k}.jpg"))).unwrap();
    }
    let checkpoint = format!("{}.epoch002", out.display());
    let frames = frames.display().to_string();
    let run = pifpaf(&["video", "--source", &frames, "--checkpoint", &checkpoint, "--long-edge", "161", "--quiet"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert_eq!(String::from_utf8_lossy(&run.stdout).lines().count(), 3);
}
