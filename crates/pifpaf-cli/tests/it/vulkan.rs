//! The commands that run a network, on `--device vulkan` (a build with `--features vulkan`;
//! `.ci/run` runs these on lavapipe, Mesa's Vulkan driver on the CPU): the same fields as
//! openpifpaf's within 1e-3, the CPU's poses, training steps whose checkpoint the CPU predicts
//! with, and one-line errors for adapters the machine lacks.

use std::path::Path;

use serde_json::Value;

use crate::common::{pifpaf, shared, temp_dir};
use crate::predict::{detector_images, read_json, same_pose};
use crate::train::{LEARNING, log, predict_790, subset, train_args};

/// The largest absolute difference between `head<i>` of `npz` and the fixture's `<stem>.npy`.
fn head_diff(npz: &Path, i: usize, expected: &Path) -> f32 {
    let mut npz = ndarray_npy::NpzReader::new(std::fs::File::open(npz).unwrap()).unwrap();
    let ours: ndarray::ArrayD<f32> = npz.by_name(&format!("head{i}")).unwrap();
    let expected: ndarray::ArrayD<f32> = ndarray_npy::read_npy(expected).unwrap();
    assert_eq!(ours.shape(), expected.shape());
    ours.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max)
}

#[test]
fn vulkan_fields_match_openpifpaf_within_1e_3() {
    let out_dir = temp_dir("vulkan-fields");
    let out = out_dir.path().join("fields.npz");
    let out_arg = out.to_str().unwrap();
    let single = shared().join("reference/fixtures/network/shufflenetv2k16");
    let checkpoint = single.join("shufflenetv2k16.pkl");
    let input = single.join("input.npy");
    let args = ["fields", "--device", "vulkan", "--checkpoint", checkpoint.to_str().unwrap()];
    let run = pifpaf(&[&args[..], &["--input", input.to_str().unwrap(), "--output", out_arg]].concat());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for i in 0..2 {
        let diff = head_diff(&out, i, &single.join(format!("head{i}.npy")));
        println!("shufflenetv2k16 head {i} on vulkan: max |diff| {diff:.2e}");
        assert!(diff <= 1e-3, "head {i}: {diff}");
    }
    // the tracking network over two frames, its feature cache on the device
    let tracking = shared().join("reference/fixtures/network/tshufflenetv2k16");
    let checkpoint = tracking.join("tshufflenetv2k16.pkl");
    let frames = [tracking.join("input_frame1.npy"), tracking.join("input_frame2.npy")];
    let args = ["fields", "--device", "vulkan", "--checkpoint", checkpoint.to_str().unwrap()];
    let inputs = ["--input", frames[0].to_str().unwrap(), "--input", frames[1].to_str().unwrap()];
    let run = pifpaf(&[&args[..], &inputs, &["--output", out_arg]].concat());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for i in 0..3 {
        let diff = head_diff(&out, i, &tracking.join(format!("head{i}_frame2.npy")));
        println!("tshufflenetv2k16 frame 2 head {i} on vulkan: max |diff| {diff:.2e}");
        assert!(diff <= 1e-3, "head {i}: {diff}");
    }
}

#[test]
fn vulkan_predict_gives_the_cpus_poses_on_the_detector_fixture() {
    let images = detector_images();
    let checkpoint = shared().join("reference/fixtures/detector/shufflenetv2k16-detector.pkl");
    let predict = |device: &str| {
        // the guard, so that the folder lives until both devices' poses are compared
        let out = temp_dir(&format!("vulkan-predict-{device}"));
        let mut args = vec!["predict", "--checkpoint", checkpoint.to_str().unwrap(), "--long-edge", "321"];
        args.extend(["--device", device, "--json-output", out.path().to_str().unwrap()]);
        args.extend(images.iter().map(String::as_str));
        let run = pifpaf(&args);
        assert!(run.status.success(), "{device}: {}", String::from_utf8_lossy(&run.stderr));
        out
    };
    let (cpu, vulkan) = (predict("cpu"), predict("vulkan"));
    let mut n = 0;
    for image in &images {
        let name = format!("{}.predictions.json", Path::new(image).file_name().unwrap().to_string_lossy());
        let (cpu, vulkan) = (read_json(&cpu.path().join(&name)), read_json(&vulkan.path().join(&name)));
        let (cpu, vulkan) = (cpu.as_array().unwrap(), vulkan.as_array().unwrap());
        assert_eq!(cpu.len(), vulkan.len(), "{name}: poses on the CPU and on Vulkan");
        for (a, b) in cpu.iter().zip(vulkan) {
            assert!(same_pose(b, a), "{name}: {b} on Vulkan, {a} on the CPU");
        }
        n += cpu.len();
    }
    println!("{n} poses, the same on the CPU and on Vulkan");
    assert!(n > 0);
}

#[test]
fn vulkan_training_lowers_the_loss_and_the_cpu_predicts_with_its_checkpoint() {
    let tmp = temp_dir("vulkan-train");
    let dir = tmp.path();
    let annotations = subset(dir, 2);
    let out = dir.join("model.pt");
    let args = train_args(&annotations, &out, &[&["--epochs", "3", "--device", "vulkan"][..], &LEARNING].concat());
    let run = pifpaf(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let steps: Vec<f64> =
        log(&out).iter().filter(|l| l["type"] == "train").map(|l| l["loss"].as_f64().unwrap()).collect();
    println!("losses on Vulkan: {steps:?}");
    assert_eq!(steps.len(), 3, "one batch of two images an epoch");
    assert!(steps.iter().all(|l| l.is_finite() && *l > 0.0), "{steps:?}");
    assert!(steps[2] < steps[0], "the loss on the same batch does not fall: {steps:?}");
    let json = dir.join("predictions");
    predict_790(&out, &json, "the CPU with the Vulkan-trained checkpoint");
    let poses: Value = read_json(&json.join("000000000790.jpg.predictions.json"));
    assert!(poses.is_array());
}

#[test]
fn vulkan_adapters_are_listed_and_a_missing_one_is_a_one_line_error() {
    let run = pifpaf(&["devices", "--json"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let listed: Vec<Value> =
        String::from_utf8_lossy(&run.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(listed[0]["name"], "cpu");
    assert!(listed.iter().any(|d| d["name"] == "vulkan:0"), "{listed:?}");
    let image = shared().join("data/samples/000000081988.jpg");
    let checkpoint = shared().join("reference/fixtures/detector/shufflenetv2k16-detector.pkl");
    let run = pifpaf(&[
        "predict",
        image.to_str().unwrap(),
        "--checkpoint",
        checkpoint.to_str().unwrap(),
        "--device",
        "vulkan:99",
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("device vulkan:99: no Vulkan adapter number 99"), "{stderr}");
}
