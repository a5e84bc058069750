//! `pifpaf train` end to end on two coco-mini train images (the CI smoke version of the
//! learning run): the loss is finite and falls over a few steps on the same batch, every epoch
//! writes a checkpoint that `pifpaf predict` loads, and bad inputs fail with one-line errors.

use crate::common::{pifpaf, posetrack_sequence, shared, temp_dir};

use std::path::{Path, PathBuf};

use pifpaf::checkpoint::saved::SavedModel;
use serde_json::Value;

/// A COCO file with the first `n` images of coco-mini train that show people with keypoints.
pub(crate) fn subset(dir: &Path, n: usize) -> PathBuf {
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

pub(crate) fn train_args(annotations: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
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

/// Runs `pifpaf` with `args` and `extra` (a training of `what` writing `out`), which must
/// succeed; the log's train lines.
pub(crate) fn train_lines<'a>(mut args: Vec<&'a str>, extra: &[&'a str], out: &Path, what: &str) -> Vec<Value> {
    args.extend(extra);
    let run = pifpaf(&args);
    assert!(run.status.success(), "{what}: {}", String::from_utf8_lossy(&run.stderr));
    log(out).into_iter().filter(|l| l["type"] == "train").collect()
}

/// `pifpaf predict` of coco-mini train image 790 at `--long-edge 161` with `checkpoint` (of
/// `what`) into `json`, which must succeed.
pub(crate) fn predict_790(checkpoint: &Path, json: &Path, what: &str) {
    std::fs::create_dir_all(json).unwrap();
    let image = shared().join("data/coco-mini/train2017/000000000790.jpg").display().to_string();
    let (checkpoint, json) = (checkpoint.display().to_string(), json.display().to_string());
    let args =
        ["predict", &image, "--checkpoint", &checkpoint, "--json-output", &json, "--long-edge", "161", "--quiet"];
    let run = pifpaf(&args);
    assert!(run.status.success(), "{what}: {}", String::from_utf8_lossy(&run.stderr));
}

pub(crate) fn log(out: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(format!("{}.log", out.display())).unwrap();
    text.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// A learning run of a few steps on the same batch: no augmentation, a fixed learning rate.
pub(crate) const LEARNING: [&str; 10] = [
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
];

#[test]
fn training_lowers_the_loss_and_writes_checkpoints_predict_loads() {
    let tmp = temp_dir("train");
    let dir = tmp.path();
    let annotations = subset(dir, 2);
    let out = dir.join("model.pt");
    let validation = shared().join("data/coco-mini/train2017").display().to_string();
    let annotations_arg = annotations.display().to_string();
    let validate = [
        "--cocokp-val-annotations",
        &annotations_arg,
        "--cocokp-val-image-dir",
        &validation,
        "--val-interval",
        "2",
        "--val-coco-ap",
    ];
    let args =
        train_args(&annotations, &out, &[&["--epochs", "4", "--device", "cpu"][..], &LEARNING, &validate].concat());
    let run = pifpaf(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    // validation every second epoch, with the loss and COCO AP of the averaged network
    let validations: Vec<Value> = log(&out).into_iter().filter(|l| l["type"] == "val-epoch").collect();
    assert_eq!(validations.iter().map(|l| l["epoch"].as_u64().unwrap()).collect::<Vec<_>>(), [2, 4]);
    for line in &validations {
        let stats = line["coco_stats"].as_array().unwrap();
        assert_eq!(stats.len(), 10, "{line}");
        assert!(stats.iter().all(|s| s.as_f64().is_some_and(|s| (-1.0..=1.0).contains(&s))), "{line}");
        assert_eq!(line["coco_text_labels"][0], "AP");
    }

    let steps: Vec<f64> =
        log(&out).iter().filter(|l| l["type"] == "train").map(|l| l["loss"].as_f64().unwrap()).collect();
    assert_eq!(steps.len(), 4, "one batch of two images a epoch");
    assert!(steps.iter().all(|l| l.is_finite() && *l > 0.0), "{steps:?}");
    assert!(steps[3] < steps[0], "the loss on the same batch does not fall: {steps:?}");
    for epoch in 1..=4 {
        assert!(Path::new(&format!("{}.epoch{epoch:03}", out.display())).exists());
    }

    // the log's curves: steps, epochs, validation, learning rate and the six fields, two a row
    let png = dir.join("curves.png");
    let log_path = format!("{}.log", out.display());
    let run = pifpaf(&["plot-log", &log_path, "--output", &png.display().to_string(), "--quiet"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let curves = pifpaf::preprocess::read_image(&png).unwrap();
    assert_eq!(curves.dimensions(), (1280, 5 * 360));
    let run = pifpaf(&["plot-log", &dir.join("missing.log").display().to_string()]);
    assert!(!run.status.success() && String::from_utf8_lossy(&run.stderr).trim().lines().count() == 1);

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
    let tmp = temp_dir("train-bad");
    let dir = tmp.path();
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
        (&empty, &["--cocokp-blur", "2"][..], "--cocokp-blur 2: not a probability"),
        (&empty, &["--orientation-invariant", "1.5"][..], "not a probability"),
        (&empty, &["--device", "gpu"][..], "unknown device \"gpu\""),
        (&empty, &["--device", "cuda:1"][..], "built without the `cuda` feature"),
        (&empty, &["--devices", "cuda:0,cuda:0"][..], "names cuda:0 twice"),
        (&empty, &["--devices", "cpu,cuda:1"][..], "only between CUDA devices (cpu has none)"),
        (&empty, &["--devices", "vulkan:0,vulkan:1"][..], "only between CUDA devices (vulkan:0 has none)"),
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
    let tmp = temp_dir("train-resume");
    let dir = tmp.path();
    let annotations = subset(dir, 8);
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
    let tmp = temp_dir("train-tracking");
    let dir = tmp.path();
    let annotations = subset(dir, 2);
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

/// The first `n` images of the COCO-format `source` that show a person (not a crowd) with more
/// than five labelled keypoints, with all their annotations, written to `dir/name`.
fn subset_of(source: &Path, dir: &Path, n: usize, name: &str) -> PathBuf {
    let mut coco: Value = serde_json::from_slice(&std::fs::read(source).unwrap()).unwrap();
    let annotations = coco["annotations"].as_array().unwrap().clone();
    let shown = |id: &Value| {
        annotations
            .iter()
            .any(|a| &a["image_id"] == id && a["iscrowd"] == 0 && a["num_keypoints"].as_u64().unwrap_or(0) > 5)
    };
    let keep: Vec<Value> =
        coco["images"].as_array().unwrap().iter().map(|i| i["id"].clone()).filter(shown).take(n).collect();
    coco["images"] = coco["images"].as_array().unwrap().iter().filter(|i| keep.contains(&i["id"])).cloned().collect();
    coco["annotations"] = annotations.into_iter().filter(|a| keep.contains(&a["image_id"])).collect();
    let out = dir.join(name);
    std::fs::write(&out, coco.to_string()).unwrap();
    out
}

/// The COCO person file `people` with every person re-labelled as an object of `dataset`: its
/// upright pose stretched over the person's box, all keypoints visible; crowds without
/// keypoints, as in openpifpaf's converted car and animal files; its category names the
/// dataset's keypoints.
fn relabelled(people: &Path, dataset: pifpaf::metadata::Dataset, name: &str) -> PathBuf {
    let pose = dataset.pose().upright_pose;
    let range = |d: usize| {
        let values = pose.iter().map(|p| p[d]);
        (values.clone().fold(f32::INFINITY, f32::min), values.fold(f32::NEG_INFINITY, f32::max))
    };
    let ((x0, x1), (y0, y1)) = (range(0), range(1));
    let mut coco: Value = serde_json::from_slice(&std::fs::read(people).unwrap()).unwrap();
    for ann in coco["annotations"].as_array_mut().unwrap() {
        let b: Vec<f32> = ann["bbox"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
        let keypoints: Vec<f32> = match ann["iscrowd"] == 0 {
            true => pose
                .iter()
                .flat_map(|p| {
                    let u = (p[0] - x0) / (x1 - x0).max(1e-3);
                    let v = (y1 - p[1]) / (y1 - y0).max(1e-3);
                    [b[0] + b[2] * (0.1 + 0.8 * u), b[1] + b[3] * (0.1 + 0.8 * v), 2.0]
                })
                .collect(),
            false => Vec::new(),
        };
        ann["num_keypoints"] = (keypoints.len() / 3).into();
        ann["keypoints"] = keypoints.into();
    }
    let pose = dataset.pose();
    coco["categories"] = serde_json::json!([{
        "id": 1, "name": dataset.name(), "keypoints": pose.keypoints, "skeleton": pose.skeleton_one_based()
    }]);
    let out = people.with_file_name(name);
    std::fs::write(&out, coco.to_string()).unwrap();
    out
}

/// Two steps of `shufflenetv2k-mini` on `dataset` through openpifpaf's spellings of the data
/// flags (`--<module>-...`, `image_flag` for the images); the log's train lines.
fn train_two_steps(
    dataset: &str,
    module: &str,
    annotations: &Path,
    images: (&str, &Path),
    out: &Path,
    extra: &[&str],
) -> Vec<Value> {
    let (annotations, image_dir, out_path) =
        (annotations.display().to_string(), images.1.display().to_string(), out.display().to_string());
    let flags =
        [format!("--{module}-train-annotations"), format!("--{module}-square-edge"), format!("--{module}-upsample")];
    let args = vec![
        "train",
        "--dataset",
        dataset,
        &flags[0],
        &annotations,
        images.0,
        &image_dir,
        &flags[1],
        "161",
        &flags[2],
        "2",
        "--basenet",
        "shufflenetv2k-mini",
        "--batch-size",
        "2",
        "--epochs",
        "2",
        "--out",
        &out_path,
        "--quiet",
    ];
    train_lines(args, extra, out, dataset)
}

/// The checks every dataset's run passes: two finite steps of a CIF and a CAF head (three
/// losses each), checkpoints whose heads carry the dataset's name and keypoints, and that
/// `pifpaf predict` loads.
fn check_run(steps: &[Value], out: &Path, headmeta_dataset: &str, n_keypoints: usize, n_connections: usize) {
    assert_eq!(steps.len(), 2, "{headmeta_dataset}: one batch of two images an epoch");
    for step in steps {
        assert!(step["loss"].as_f64().is_some_and(f64::is_finite), "{step}");
        let heads = step["head_losses"].as_array().unwrap();
        assert_eq!(heads.len(), 6, "confidence, vector and scale losses of cif and caf: {step}");
        assert!(heads.iter().all(|l| l.as_f64().is_some_and(f64::is_finite)), "{step}");
    }
    let checkpoint = PathBuf::from(format!("{}.epoch001", out.display()));
    let heads = SavedModel::open(&checkpoint).unwrap().heads().unwrap();
    match &heads[..] {
        [pifpaf::headmeta::HeadMeta::Cif(cif), pifpaf::headmeta::HeadMeta::Caf(caf)] => {
            assert_eq!((cif.dataset.as_str(), caf.dataset.as_str()), (headmeta_dataset, headmeta_dataset));
            assert_eq!((cif.keypoints.len(), caf.skeleton.len()), (n_keypoints, n_connections));
        }
        other => panic!("{headmeta_dataset}: heads {other:?}"),
    }

    let predictions = out.with_extension("predictions");
    predict_790(&checkpoint, &predictions, headmeta_dataset);
    let poses: Value =
        serde_json::from_slice(&std::fs::read(predictions.join("000000000790.jpg.predictions.json")).unwrap()).unwrap();
    assert!(poses.is_array());
}

#[test]
fn crowdpose_trains_with_its_flags() {
    // the CrowdPose-format fixture (coco-mini val people with head and neck) and its images
    let tmp = temp_dir("train-crowdpose");
    let dir = tmp.path();
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/crowdpose/ground_truth.json");
    let annotations = subset_of(&fixture, dir, 2, "crowdpose_train.json");
    let images = shared().join("data/coco-mini/val2017");
    let out = dir.join("crowdpose.pt");
    let steps = train_two_steps("crowdpose", "crowdpose", &annotations, ("--crowdpose-image-dir", &images), &out, &[]);
    check_run(&steps, &out, "crowdpose", 14, 15);
}

#[test]
fn cars_train_with_24_and_66_keypoints() {
    use pifpaf::metadata::Dataset;
    let tmp = temp_dir("train-apollo");
    let dir = tmp.path();
    let people = subset(dir, 2);
    let images = shared().join("data/coco-mini/train2017");
    for (dataset, name, extra) in [
        (Dataset::APOLLOCAR_24, "apollo-24", &[][..]),
        (Dataset::APOLLOCAR_66, "apollo-66", &["--apollo-apply-local-centrality-weights", "--apollo-bmin", "2"][..]),
    ] {
        let annotations = relabelled(&people, dataset, &format!("{name}.json"));
        let out = dir.join(format!("{name}.pt"));
        let steps = train_two_steps(name, "apollo", &annotations, ("--apollo-train-image-dir", &images), &out, extra);
        check_run(&steps, &out, "apollo", dataset.pose().n_keypoints(), dataset.pose().skeleton.len());
    }
}

#[test]
fn animals_train_and_validate() {
    use pifpaf::metadata::Dataset;
    let tmp = temp_dir("train-animal");
    let dir = tmp.path();
    let people = subset(dir, 2);
    let annotations = relabelled(&people, Dataset::ANIMALPOSE, "animal_keypoints_20_train.json");
    let images = shared().join("data/coco-mini/train2017");
    let out = dir.join("animal.pt");
    let (val, val_images) = (annotations.display().to_string(), images.display().to_string());
    // with every rotation by multiples of 90 degrees and every image blurred
    let extra = [
        "--animal-val-annotations",
        &val,
        "--animal-val-image-dir",
        &val_images,
        "--animal-orientation-invariant",
        "1",
        "--animal-blur",
        "1",
    ];
    let steps = train_two_steps("animal", "animal", &annotations, ("--animal-train-image-dir", &images), &out, &extra);
    check_run(&steps, &out, "animal", 20, 20);
    let val_epochs = log(&out).into_iter().filter(|l| l["type"] == "val-epoch").count();
    assert_eq!(val_epochs, 2);
}

#[test]
fn a_checkpoint_of_another_dataset_gets_fresh_heads_or_is_refused() {
    let tmp = temp_dir("train-mismatch");
    let dir = tmp.path();
    let annotations = subset(dir, 2);
    let out = dir.join("coco.pt");
    let args = train_args(&annotations, &out, &["--epochs", "1"]);
    let run = pifpaf(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/crowdpose/ground_truth.json");
    let crowdpose = subset_of(&fixture, dir, 2, "crowdpose.json").display().to_string();
    let images = shared().join("data/coco-mini/val2017").display().to_string();
    let (checkpoint, tuned) = (out.display().to_string(), dir.join("tuned.pt"));
    let tuned_arg = tuned.display().to_string();
    let base = [
        "train",
        "--dataset",
        "crowdpose",
        "--train-annotations",
        &crowdpose,
        "--train-image-dir",
        &images,
        "--square-edge",
        "161",
        "--upsample",
        "2",
        "--batch-size",
        "2",
        "--checkpoint",
        &checkpoint,
        "--out",
        &tuned_arg,
        "--quiet",
    ];
    // the checkpoint's COCO heads kept: refused
    let run = pifpaf(&[&base[..], &["--head-consolidation", "keep"]].concat());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(stderr.contains("--dataset: the network's head") && stderr.contains("not for crowdpose"), "{stderr}");

    // openpifpaf's default: fresh CrowdPose heads on the checkpoint's base network
    let run = pifpaf(&base);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let (coco, tuned) = (SavedModel::open(&out).unwrap(), SavedModel::open(&tuned).unwrap());
    let heads: Vec<(String, String)> =
        tuned.heads().unwrap().iter().map(|h| (h.dataset().to_owned(), h.name().to_owned())).collect();
    assert_eq!(heads, [("crowdpose".into(), "cif".into()), ("crowdpose".into(), "caf".into())]);
    let base_net = |m: &SavedModel| -> Vec<String> {
        m.tensors().iter().map(|(n, _)| n.to_string()).filter(|n| n.starts_with("base_net.")).collect()
    };
    assert_eq!(base_net(&coco), base_net(&tuned));
    assert_eq!(tuned.shape("head_nets.0.conv.weight").unwrap()[0], 14 * 5 * 4, "14 keypoints, upsample 2");
}

#[test]
fn a_tracking_network_trains_on_posetrack_pairs() {
    let tmp = temp_dir("train-posetrack");
    let dir = tmp.path();
    let annotations = posetrack_sequence(dir);
    let out = dir.join("posetrack");
    let out_arg = out.display().to_string();
    let (annotations, root) = (annotations.display().to_string(), dir.display().to_string());
    let args = vec![
        "train",
        "--dataset",
        "posetrack2018",
        "--posetrack2018-train-annotations",
        &annotations,
        "--posetrack2018-data-root",
        &root,
        "--basenet",
        "tshufflenetv2k-mini",
        "--square-edge",
        "161",
        "--batch-size",
        "2",
        "--epochs",
        "1",
        "--train-batches",
        "2",
        "--adam",
        "--lr",
        "0.001",
        "--out",
        &out_arg,
        "--quiet",
    ];
    let steps = train_lines(args, &[], &out, "posetrack2018");
    assert_eq!(steps.len(), 2);
    for step in &steps {
        let heads = step["head_losses"].as_array().unwrap();
        assert_eq!(heads.len(), 9, "{step}");
        assert!(heads.iter().all(|l| l.as_f64().is_some_and(f64::is_finite)), "{step}");
    }
    let saved = SavedModel::open(Path::new(&format!("{out_arg}.epoch001"))).unwrap();
    let datasets: Vec<String> =
        saved.head_metas().iter().map(|m| m["dataset"].as_str().unwrap_or_default().to_owned()).collect();
    assert_eq!(datasets, ["posetrack2018"; 3]);
}

/// `--dataset cocokp-animal` on two coco-mini people images and the same people relabelled as
/// animals, one image a batch, with the flags `extra`; the log's train lines.
fn train_people_and_animals(dir: &Path, out: &Path, extra: &[&str]) -> Vec<Value> {
    let people = subset(dir, 2);
    let animals = relabelled(&people, pifpaf::metadata::Dataset::ANIMALPOSE, "animal_keypoints_20_train.json");
    let images = shared().join("data/coco-mini/train2017").display().to_string();
    let (people, animals, out_path) =
        (people.display().to_string(), animals.display().to_string(), out.display().to_string());
    let args = vec![
        "train",
        "--dataset",
        "cocokp-animal",
        "--cocokp-train-annotations",
        &people,
        "--cocokp-train-image-dir",
        &images,
        "--animal-train-annotations",
        &animals,
        "--animal-train-image-dir",
        &images,
        "--square-edge",
        "161",
        "--upsample",
        "2",
        "--basenet",
        "shufflenetv2k-mini",
        "--batch-size",
        "1",
        "--lr",
        "0.001",
        "--out",
        &out_path,
        "--quiet",
    ];
    train_lines(args, extra, out, "cocokp-animal")
}

#[test]
fn two_datasets_train_one_network_in_alternating_batches() {
    let tmp = temp_dir("train-multi");
    let dir = tmp.path();
    let out = dir.join("both.pt");
    let (val, images) = (dir.join("train.json").display().to_string(), shared().join("data/coco-mini/train2017"));
    let images = images.display().to_string();
    let extra =
        ["--epochs", "2", "--stride-apply", "2", "--cocokp-val-annotations", &val, "--cocokp-val-image-dir", &images];
    let steps = train_people_and_animals(dir, &out, &extra);
    // openpifpaf's MultiLoader: min(2 / 0.5, 2 / 0.5) = 4 batches an epoch, the first dataset
    // first; --stride-apply 2: optimizer steps at batches 0 and 2 of each epoch
    assert_eq!(steps.len(), 8);
    for (i, step) in steps.iter().enumerate() {
        let (dataset, own) = if i % 2 == 0 { ("cocokp", 0..6) } else { ("animal", 6..12) };
        assert_eq!(step["dataset"], dataset, "{step}");
        assert_eq!(step["batch"], i % 4);
        assert_eq!(step["optimizer_step"], i % 2 == 0, "{step}");
        assert!(step["loss"].as_f64().is_some_and(|l| l.is_finite() && l > 0.0), "{step}");
        let losses = step["head_losses"].as_array().unwrap();
        assert_eq!(losses.len(), 12, "{step}");
        for (k, loss) in losses.iter().enumerate() {
            assert_eq!(own.contains(&k), loss.as_f64().is_some_and(f64::is_finite), "{k}: {step}");
        }
    }
    // the schedule counts batches: warm-up over the 4 batches of the first epoch
    let rates: Vec<f64> = steps.iter().map(|s| s["lr"].as_f64().unwrap()).collect();
    assert!(rates.windows(2).take(4).all(|w| w[1] > w[0]) && (rates[4] - 0.001).abs() < 1e-12, "{rates:?}");
    let val: Vec<Value> = log(&out).into_iter().filter(|l| l["type"] == "val-epoch").collect();
    assert_eq!(val.len(), 2);
    let val_losses = val[0]["head_losses"].as_array().unwrap();
    assert!(val_losses[..6].iter().all(|l| l.as_f64().unwrap() > 0.0), "{}", val[0]);

    // both datasets' heads, and both changed between the epochs
    let epoch = |n: usize| SavedModel::open(Path::new(&format!("{}.epoch00{n}", out.display()))).unwrap();
    let (mut first, mut second) = (epoch(1), epoch(2));
    let datasets: Vec<String> =
        first.heads().unwrap().iter().map(|h| format!("{}.{}", h.dataset(), h.name())).collect();
    assert_eq!(datasets, ["cocokp.cif", "cocokp.caf", "animal.cif", "animal.caf"]);
    for head in 0..4 {
        let name = format!("head_nets.{head}.conv.bias");
        assert!(first.read_f32(&name).unwrap() != second.read_f32(&name).unwrap(), "{name} did not train");
    }

    // predict decodes the first CIF and CAF: the people
    predict_790(&out, &dir.join("predictions"), "cocokp-animal");

    // resuming after the first epoch gives the network of the uninterrupted run
    // (validating as it did: validation updates the BatchNorm statistics, as openpifpaf's)
    let resumed = dir.join("resumed.pt");
    let mut first_epoch = extra.to_vec();
    first_epoch[1] = "1";
    train_people_and_animals(dir, &resumed, &first_epoch);
    let mut again = extra.to_vec();
    again.push("--resume");
    let all = train_people_and_animals(dir, &resumed, &again);
    assert_eq!(all.len(), 8, "the log goes on");
    let mut resumed = SavedModel::open(&resumed).unwrap();
    let mut whole = SavedModel::open(&out).unwrap();
    let names: Vec<String> = whole.tensors().iter().map(|(n, _)| n.to_string()).collect();
    for name in names {
        assert!(whole.read_f32(&name).unwrap() == resumed.read_f32(&name).unwrap(), "{name} differs after resuming");
    }
}

/// Paper Sec. V-C: a tracking network on PoseTrack pairs and COCO pairs, batches alternating,
/// one optimizer step per two batches; the network holds both datasets' CIF, CAF and TCAF heads
/// (openpifpaf `MultiDataModule.head_metas`), the TCAF heads sharing their features.
#[test]
fn posetrack_and_coco_pairs_train_one_tracking_network() {
    let tmp = temp_dir("train-posetrack-cocokpst");
    let dir = tmp.path();
    let posetrack = posetrack_sequence(dir).display().to_string();
    let people = subset(dir, 2).display().to_string();
    let images = shared().join("data/coco-mini/train2017").display().to_string();
    let (root, out) = (dir.display().to_string(), dir.join("both"));
    let out_arg = out.display().to_string();
    let args = vec![
        "train",
        "--dataset",
        "posetrack2018-cocokpst",
        "--posetrack2018-train-annotations",
        &posetrack,
        "--posetrack2018-data-root",
        &root,
        "--cocokp-train-annotations",
        &people,
        "--cocokp-train-image-dir",
        &images,
        // the single-image pairs all turn by multiples of 90 degrees and blur
        "--cocokp-orientation-invariant",
        "1",
        "--cocokp-blur",
        "1",
        "--basenet",
        "tshufflenetv2k-mini",
        "--square-edge",
        "161",
        "--batch-size",
        "1",
        "--epochs",
        "2",
        "--train-batches",
        "4",
        "--stride-apply",
        "2",
        "--adam",
        "--lr",
        "0.001",
        "--out",
        &out_arg,
        "--quiet",
    ];
    let steps = train_lines(args, &[], &out, "posetrack2018-cocokpst");
    // the datasets alternate, PoseTrack first; --stride-apply 2: optimizer steps at batches 0
    // and 2 of each epoch, the second with the COCO pairs of batch 1
    assert_eq!(steps.len(), 8);
    for (i, step) in steps.iter().enumerate() {
        let (dataset, own) = if i % 2 == 0 { ("posetrack2018", 0..9) } else { ("cocokpst", 9..18) };
        assert_eq!(step["dataset"], dataset, "{step}");
        assert_eq!(step["batch"], i % 4, "{step}");
        assert_eq!(step["optimizer_step"], i % 2 == 0, "{step}");
        // confidence, vector and scale losses of each dataset's cif, caf and tcaf
        let losses = step["head_losses"].as_array().unwrap();
        assert_eq!(losses.len(), 18, "{step}");
        for (k, loss) in losses.iter().enumerate() {
            assert_eq!(own.contains(&k), loss.as_f64().is_some_and(f64::is_finite), "{k}: {step}");
        }
    }

    let epoch = |n: usize| SavedModel::open(Path::new(&format!("{out_arg}.epoch00{n}"))).unwrap();
    let (mut first, mut second) = (epoch(1), epoch(2));
    let heads: Vec<String> = first.heads().unwrap().iter().map(|h| format!("{}.{}", h.dataset(), h.name())).collect();
    let expected = ["cif", "caf", "tcaf"];
    let expected: Vec<String> =
        ["posetrack2018", "cocokpst"].iter().flat_map(|d| expected.map(|h| format!("{d}.{h}"))).collect();
    assert_eq!(heads, expected);
    // every head trained, the TCAF heads' shared features too, saved under both heads
    for head in 0..6 {
        let name = format!("head_nets.{head}.head.conv.bias");
        assert!(first.read_f32(&name).unwrap() != second.read_f32(&name).unwrap(), "{name} did not train");
    }
    let shared_weight = |saved: &mut SavedModel, head: usize| {
        saved.read_f32(&format!("head_nets.{head}.feature_compute.0.weight")).unwrap()
    };
    assert!(shared_weight(&mut first, 2) != shared_weight(&mut second, 2), "the TCAF features did not train");
    assert!(shared_weight(&mut second, 2) == shared_weight(&mut second, 5), "the TCAF heads share their features");

    // all six heads' fields, in head order
    let checkpoint = format!("{out_arg}.epoch002");
    let input = dir.join("input.npy");
    ndarray_npy::write_npy(&input, &ndarray::Array4::<f32>::zeros((1, 3, 65, 97))).unwrap();
    let fields = dir.join("fields.npz");
    let (input, fields_arg) = (input.display().to_string(), fields.display().to_string());
    let run = pifpaf(&["fields", "--checkpoint", &checkpoint, "--input", &input, "--output", &fields_arg]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let mut npz = ndarray_npy::NpzReader::new(std::fs::File::open(&fields).unwrap()).unwrap();
    let shapes: Vec<Vec<usize>> = (0..6)
        .map(|i| npz.by_name::<ndarray::OwnedRepr<f32>, ndarray::IxDyn>(&format!("head{i}")).unwrap().shape().to_vec())
        .collect();
    // PoseTrack's 17 keypoints and 18 connections (COCO: 19), TCAF 17 associations
    let fields: Vec<[usize; 2]> = shapes.iter().map(|s| [s[1], s[2]]).collect();
    assert_eq!(fields, [[17, 5], [18, 8], [17, 8], [17, 5], [19, 8], [17, 8]], "{shapes:?}");

    // the first CIF, CAF and TCAF track in `pifpaf video`
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    let image = shared().join("data/coco-mini/train2017/000000000790.jpg");
    for k in 0..2 {
        std::fs::copy(&image, frames.join(format!("{k}.jpg"))).unwrap();
    }
    let frames = frames.display().to_string();
    let run = pifpaf(&["video", "--source", &frames, "--checkpoint", &checkpoint, "--long-edge", "161", "--quiet"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert_eq!(String::from_utf8_lossy(&run.stdout).lines().count(), 2);
}

#[test]
fn bad_dataset_combinations_fail_with_one_line() {
    let tmp = temp_dir("train-multi-bad");
    let dir = tmp.path();
    let people = subset(dir, 2).display().to_string();
    let images = shared().join("data/coco-mini/train2017").display().to_string();
    let out = dir.join("x.pt").display().to_string();
    let base =
        ["train", "--basenet", "shufflenetv2k-mini", "--out", &out, "--quiet", "--cocokp-train-image-dir", &images];
    for (extra, needle) in [
        (&["--dataset", "cocokp-foo"][..], "`foo` is not one of"),
        (&["--dataset", "animal-cocokp-animal"][..], "animal is given twice"),
        (
            &["--dataset", "cocokp-crowdpose", "--cocokp-train-annotations", &people][..],
            "set it with --crowdpose-image-dir",
        ),
        (&["--dataset", "cocokp-animal", "--train-annotations", &people][..], "give each its own"),
        (&["--dataset", "cocokp", "--animal-square-edge", "161"][..], "a flag of animal, which --dataset cocokp"),
        (&["--dataset", "cocokp-animal", "--dataset-weights", "1", "2", "3"][..], "--dataset-weights"),
        (&["--dataset", "cocokpst-cocokp"][..], "one or the other"),
    ] {
        let mut args = base.to_vec();
        args.extend(extra);
        let run = pifpaf(&args);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{extra:?}");
        assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(needle), "{needle}: {stderr}");
    }
}

#[test]
fn wholebody_trains_with_its_flags() {
    use pifpaf::metadata::Dataset;
    let tmp = temp_dir("train-wholebody");
    let dir = tmp.path();
    let people = subset(dir, 2);
    let annotations = relabelled(&people, Dataset::WHOLEBODY, "wholebody_train.json");
    let images = shared().join("data/coco-mini/train2017");
    let out = dir.join("wholebody.pt");
    let extra = ["--wholebody-apply-local-centrality-weights", "--wholebody-bmin", "2"];
    let images = ("--wholebody-train-image-dir", images.as_path());
    let steps = train_two_steps("wholebody", "wholebody", &annotations, images, &out, &extra);
    let pose = Dataset::WHOLEBODY.pose();
    check_run(&steps, &out, "wholebody", pose.n_keypoints(), pose.skeleton.len());
}

/// A dataset spec of five keypoints, its files in `dir` (annotations relative to the spec).
fn hand_spec(dir: &Path, images: &Path) -> PathBuf {
    let spec = dir.join("hand.toml");
    let text = format!(
        r#"name = "hand"
keypoints = ["wrist", "thumb", "index", "middle", "pinky"]
skeleton = [[1, 2], [1, 3], [1, 4], [1, 5], [3, 4]]
sigmas = [0.05, 0.04, 0.04, 0.04, 0.04]
hflip = [["thumb", "pinky"], ["index", "middle"]]
upright_pose = [[0, 0, 2], [-2, 1, 2], [-1, 2, 2], [1, 2, 2], [2, 1, 2]]

[training]
train_annotations = "hand_train.json"
train_image_dir = "{images}"
val_annotations = "hand_train.json"

[evaluation]
annotations = "hand_train.json"
image_dir = "{images}"
long_edge = 161
"#,
        images = images.display()
    );
    std::fs::write(&spec, text).unwrap();
    spec
}

#[test]
fn a_dataset_of_ones_own_trains_validates_evaluates_and_predicts() {
    let tmp = temp_dir("train-custom");
    let dir = tmp.path();
    let people = subset(dir, 2);
    let images = shared().join("data/coco-mini/train2017");
    let spec = hand_spec(dir, &images);
    let hand = pifpaf::metadata::Dataset::from_spec_file(&spec).unwrap();
    relabelled(&people, hand, "hand_train.json");
    let out = dir.join("hand.pt");
    let (spec_arg, out_arg) = (spec.display().to_string(), out.display().to_string());
    let args = vec![
        "train",
        "--dataset",
        "hand",
        "--dataset-spec",
        &spec_arg,
        "--square-edge",
        "161",
        "--upsample",
        "2",
        "--basenet",
        "shufflenetv2k-mini",
        "--batch-size",
        "2",
        "--epochs",
        "2",
        "--out",
        &out_arg,
        "--quiet",
    ];
    let steps = train_lines(args, &[], &out, "hand");
    // the spec's heads (and predict, which needs no spec: the checkpoint carries the pose)
    check_run(&steps, &out, "hand", 5, 5);
    // validated on the spec's val_annotations
    assert_eq!(log(&out).into_iter().filter(|l| l["type"] == "val-epoch").count(), 2);

    let checkpoint = format!("{out_arg}.epoch002");
    let eval = |extra: &[&str]| {
        let prefix = dir.join("hand-eval").display().to_string();
        let mut args = vec!["eval", "--checkpoint", &checkpoint, "--output", &prefix, "--json", "--quiet"];
        args.extend(extra);
        args.push("--eval-no-skip-existing");
        pifpaf(&args)
    };
    let run = eval(&["--dataset", "hand", "--dataset-spec", &spec_arg]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let stdout = String::from_utf8_lossy(&run.stdout);
    let last: Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(last["stats"].as_array().map(Vec::len), Some(10), "{stdout}");
    let stats: Value = serde_json::from_slice(&std::fs::read(dir.join("hand-eval.stats.json")).unwrap()).unwrap();
    assert_eq!((stats["dataset"].as_str(), stats["n_images"].as_u64()), (Some("hand"), Some(2)));

    // video tracks its poses with a pose-similarity tracker, no spec needed either
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for (i, name) in ["000000000790.jpg", "000000000790.jpg"].iter().enumerate() {
        std::fs::copy(images.join(name), frames.join(format!("{i:03}.jpg"))).unwrap();
    }
    let frames_arg = frames.display().to_string();
    let video = ["video", "--source", &frames_arg, "--checkpoint", &checkpoint, "--long-edge", "161"];
    let run = pifpaf(&[&video[..], &["--posesimilarity-distance", "euclidean", "-q"]].concat());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let lines: Vec<Value> =
        String::from_utf8_lossy(&run.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2);
    for pose in lines.iter().flat_map(|l| l["predictions"].as_array().unwrap()) {
        assert_eq!(pose["keypoints"].as_array().map(Vec::len), Some(5 * 3), "{pose}");
    }

    // fresh hand heads on the base network of openpifpaf's ShuffleNetV2K16 (the detector
    // fixture, a published-format checkpoint), as `--checkpoint shufflenetv2k16` would
    let detector = shared().join("reference/fixtures/detector/shufflenetv2k16-detector.pkl").display().to_string();
    let tuned = dir.join("tuned.pt");
    let tuned_arg = tuned.display().to_string();
    let mut args: Vec<&str> =
        vec!["train", "--dataset", "hand", "--dataset-spec", &spec_arg, "--checkpoint", &detector];
    args.extend(["--square-edge", "161", "--batch-size", "2", "--epochs", "1", "--out", &tuned_arg, "--quiet"]);
    let run = pifpaf(&args);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let heads: Vec<String> = SavedModel::open(&tuned)
        .unwrap()
        .heads()
        .unwrap()
        .iter()
        .map(|h| format!("{}.{}", h.dataset(), h.name()))
        .collect();
    assert_eq!(heads, ["hand.cif", "hand.caf"]);

    // without the spec, `hand` is unknown; a broken spec names its file and the problem
    let run = eval(&["--dataset", "hand"]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && err.contains("`hand` is not one of"), "{err}");
    let broken = dir.join("broken.toml");
    let text = std::fs::read_to_string(&spec).unwrap().replace("sigmas = [0.05, 0.04,", "sigma = [0.05, 0.04,");
    std::fs::write(&broken, text).unwrap();
    let run = eval(&["--dataset", "hand", "--dataset-spec", &broken.display().to_string()]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && err.contains("broken.toml") && err.contains("sigma"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}
