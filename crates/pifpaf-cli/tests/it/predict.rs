//! `pifpaf predict` and `pifpaf fields` end to end against openpifpaf 0.13.11: the detector
//! fixture (`../shared/reference/fixtures/detector/`: a checkpoint whose heads were fitted to six
//! coco-mini train images, and `openpifpaf.Predictor`'s predictions at `--long-edge 321`), and
//! the network fixture's head outputs.

use crate::common::{pifpaf, shared, temp_dir, tiny};

use std::path::Path;

use serde_json::Value;

pub(crate) fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Whether `ours` is `reference` to 1 px on every visible keypoint (and visible on the same
/// keypoints) with a score within 0.01.
pub(crate) fn same_pose(ours: &Value, reference: &Value) -> bool {
    let floats = |v: &Value| v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<_>>();
    let (a, b) = (floats(&ours["keypoints"]), floats(&reference["keypoints"]));
    let score = (ours["score"].as_f64().unwrap() - reference["score"].as_f64().unwrap()).abs() <= 0.01;
    score
        && a.len() == b.len()
        && a.chunks(3)
            .zip(b.chunks(3))
            .all(|(p, q)| (p[2] > 0.0) == (q[2] > 0.0) && (q[2] == 0.0 || ((p[0] - q[0]).hypot(p[1] - q[1]) <= 1.0)))
}

/// The coco-mini images the detector fixture's heads were fitted to.
pub(crate) fn detector_images() -> Vec<String> {
    let meta = read_json(&shared().join("reference/fixtures/detector/meta.json"));
    meta["ids"]
        .as_array()
        .unwrap()
        .iter()
        .map(|id| shared().join(format!("data/coco-mini/train2017/{:012}.jpg", id.as_u64().unwrap())))
        .map(|p| p.to_string_lossy().into_owned())
        .collect()
}

#[test]
fn predict_matches_openpifpaf_on_the_detector_fixture() {
    let fixture = shared().join("reference/fixtures/detector");
    let images = detector_images();
    let out_dir = temp_dir("detector");
    let out = out_dir.path();
    let checkpoint = fixture.join("shufflenetv2k16-detector.pkl");
    let mut args =
        vec!["predict", "--checkpoint", checkpoint.to_str().unwrap(), "--long-edge", "321", "--device", "cpu"];
    args.extend(["--json-output", out.to_str().unwrap(), "--image-output", out.to_str().unwrap()]);
    args.extend(images.iter().map(String::as_str));
    let output = pifpaf(&args);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));

    let (mut matched, mut n_reference, mut n_ours) = (0, 0, 0);
    for image in &images {
        let name = format!("{}.predictions.json", Path::new(image).file_name().unwrap().to_string_lossy());
        let reference = read_json(&fixture.join("predictions").join(&name));
        let ours = read_json(&out.join(&name));
        let drawn = out.join(name.replace(".predictions.json", ".predictions.jpeg"));
        let drawn = pifpaf::preprocess::read_image(&drawn).unwrap();
        assert_eq!(drawn.dimensions(), pifpaf::preprocess::read_image(Path::new(image)).unwrap().dimensions());
        let (reference, ours) = (reference.as_array().unwrap(), ours.as_array().unwrap());
        let mut used = vec![false; ours.len()];
        for pose in reference {
            if let Some(i) = (0..ours.len()).find(|&i| !used[i] && same_pose(&ours[i], pose)) {
                used[i] = true;
                matched += 1;
            }
        }
        println!("{name}: {} ours, {} reference", ours.len(), reference.len());
        n_reference += reference.len();
        n_ours += ours.len();
    }
    println!("matched {matched} of {n_reference} reference poses; {n_ours} ours");
    assert!(n_reference > 0);
    assert!(matched as f64 >= 0.95 * n_reference as f64, "matched {matched} of {n_reference}");
    assert!((n_ours as f64 - n_reference as f64).abs() <= 0.05 * n_reference as f64, "{n_ours} vs {n_reference}");
}

#[test]
fn fields_match_the_network_fixture() {
    let fixture = shared().join("reference/fixtures/network/shufflenetv2k16");
    let out_dir = temp_dir("fields");
    let out = out_dir.path().join("fields.npz");
    let checkpoint = fixture.join("shufflenetv2k16.pkl");
    for source in [["--input", "input.npy"], ["--image", "../../../../data/samples/000000081988.jpg"]] {
        let input = fixture.join(source[1]);
        let args = ["fields", "--checkpoint", checkpoint.to_str().unwrap(), source[0]];
        let output = pifpaf(&[&args[..], &[input.to_str().unwrap(), "--output", out.to_str().unwrap()]].concat());
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        for (i, name) in ["head0", "head1"].iter().enumerate() {
            let mut npz = ndarray_npy::NpzReader::new(std::fs::File::open(&out).unwrap()).unwrap();
            let ours: ndarray::ArrayD<f32> = npz.by_name(name).unwrap();
            let expected: ndarray::ArrayD<f32> = ndarray_npy::read_npy(fixture.join(format!("head{i}.npy"))).unwrap();
            assert_eq!(ours.shape(), expected.shape());
            let diff = ours.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(diff < 1e-3, "{name} from {}: max |diff| {diff}", source[0]);
        }
    }
}

/// Two frames of the tracking fixture in order (frame 1 in the feature cache): the heads of
/// frame 2 as openpifpaf's; frame 2 alone (paired with itself) gives another TCAF head.
#[test]
fn fields_of_a_frame_sequence_match_the_tracking_fixture() {
    let fixture = shared().join("reference/fixtures/network/tshufflenetv2k16");
    let out_dir = temp_dir("fields-frames");
    let out = out_dir.path().join("fields.npz");
    let path = |name: &str| fixture.join(name).to_string_lossy().into_owned();
    let (checkpoint, frame1, frame2) =
        (path("tshufflenetv2k16.pkl"), path("input_frame1.npy"), path("input_frame2.npy"));
    let diffs = |inputs: &[&str]| -> Vec<f32> {
        let mut args = vec!["fields", "--checkpoint", &checkpoint];
        inputs.iter().for_each(|input| args.extend(["--input", input]));
        args.extend(["--output", out.to_str().unwrap()]);
        let output = pifpaf(&args);
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        let mut npz = ndarray_npy::NpzReader::new(std::fs::File::open(&out).unwrap()).unwrap();
        (0..3)
            .map(|i| {
                let ours: ndarray::ArrayD<f32> = npz.by_name(&format!("head{i}")).unwrap();
                let expected: ndarray::ArrayD<f32> =
                    ndarray_npy::read_npy(fixture.join(format!("head{i}_frame2.npy"))).unwrap();
                assert_eq!(ours.shape(), expected.shape());
                ours.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max)
            })
            .collect()
    };
    let sequence = diffs(&[&frame1, &frame2]);
    assert!(sequence.iter().all(|&d| d < 1e-3), "frames 1, 2: max |diff| per head {sequence:?}");
    let alone = diffs(&[&frame2]);
    assert!(alone[0] < 1e-3 && alone[1] < 1e-3 && alone[2] > 1e-2, "frame 2 alone: {alone:?}");
    let bad = pifpaf(&[
        "fields",
        "--checkpoint",
        &checkpoint,
        "--input",
        &frame1,
        "--input",
        "absent.npy",
        "--output",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && stderr.contains("absent.npy") && !stderr.contains("panicked"), "{stderr}");
}

/// One bad image among good ones: reported by name, the others written, exit status 1; alone,
/// a one-line error.
#[test]
fn bad_images_are_reported_and_the_others_go_on() {
    let tmp = temp_dir("bad-images");
    let dir = tmp.path();
    let good = shared().join("data/samples/000000081988.jpg");
    let bytes = std::fs::read(&good).unwrap();
    let truncated = dir.join("truncated.jpg");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let text = dir.join("text.png");
    std::fs::write(&text, "not an image").unwrap();
    let checkpoint = tiny().join("tiny.pkl");
    let checkpoint = checkpoint.to_str().unwrap();
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let images = [good.to_str().unwrap(), truncated.to_str().unwrap(), text.to_str().unwrap()];
    let args =
        [&["predict", "--quiet", "--checkpoint", checkpoint, "--json-output", out.to_str().unwrap()][..], &images]
            .concat();
    let output = pifpaf(&args);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("truncated.jpg: cannot decode the image: the JPEG is truncated"), "{stderr}");
    assert!(
        stderr.contains("text.png: cannot decode the image") && stderr.contains("2 of 3 images failed"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let written = read_json(&out.join("000000081988.jpg.predictions.json"));
    assert!(written.is_array());

    for (image, needle) in [(truncated.to_str().unwrap(), "truncated"), ("absent.jpg", "absent.jpg")] {
        let output = pifpaf(&["predict", "--checkpoint", checkpoint, image]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(1), "{stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(needle), "{stderr}");
    }
    // a device this build has not (the CI builds without `--features cuda`), before any work
    let output = pifpaf(&["predict", "--checkpoint", checkpoint, "--device", "cuda:1", good.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("device cuda:1: this pifpaf is built without the `cuda` feature"), "{stderr}");
    let broken = tiny().join("shape-mismatch.pkl");
    let output = pifpaf(&["predict", "--checkpoint", broken.to_str().unwrap(), good.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("shape-mismatch.pkl") && stderr.contains("base_net.stage3.0.branch2.0.weight"), "{stderr}");
}

#[test]
fn a_converted_checkpoint_predicts_the_same_poses() {
    let fixture = shared().join("reference/fixtures/detector");
    let out_dir = temp_dir("converted");
    let out = out_dir.path();
    let checkpoint = fixture.join("shufflenetv2k16-detector.pkl");
    let converted = out.join("detector.safetensors");
    let output = pifpaf(&["convert", "--checkpoint", checkpoint.to_str().unwrap(), "-o", converted.to_str().unwrap()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let id = read_json(&fixture.join("meta.json"))["ids"][0].as_u64().unwrap();
    let image = shared().join(format!("data/coco-mini/train2017/{id:012}.jpg"));
    let mut predictions = Vec::new();
    for (name, file) in [("pkl", &checkpoint), ("safetensors", &converted)] {
        let dir = out.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let args = [
            "predict",
            "--checkpoint",
            file.to_str().unwrap(),
            "--long-edge",
            "321",
            "--json-output",
            dir.to_str().unwrap(),
        ];
        let output = pifpaf(&[&args[..], &[image.to_str().unwrap()]].concat());
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        let name = format!("{}.predictions.json", image.file_name().unwrap().to_string_lossy());
        predictions.push(std::fs::read_to_string(dir.join(name)).unwrap());
    }
    assert!(predictions[0].len() > 2, "no poses: {}", predictions[0]);
    assert_eq!(predictions[0], predictions[1]);
}
