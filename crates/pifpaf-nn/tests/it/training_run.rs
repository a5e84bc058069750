//! The library's training run in process, on four coco-mini train images and the small
//! `shufflenetv2k-mini`: its progress, its log lines as openpifpaf's, a validation with the COCO
//! AP, and a run stopped after its first epoch and resumed to the network of a run that went
//! through. On the CPU whatever `PIFPAF_TEST_DEVICE` says: the loop does not depend on the
//! device, and training on other devices is tested in `training`.

use std::path::{Path, PathBuf};

use pifpaf::augment::AugmentConfig;
use pifpaf::checkpoint::saved::SavedModel;
use pifpaf::dataset::multi::TrainingSet;
use pifpaf::metadata::Dataset;
use pifpaf_nn::train::DataSettings;
use pifpaf_nn::{DeviceName, Error, NetworkSource, RunSetting, TrainingProgress, TrainingRun, TrainingRunConfig};
use serde_json::Value;

/// A fresh temporary directory for one test, removed when the guard drops.
fn temp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("pifpaf-nn-{name}-")).tempdir().unwrap()
}

fn coco_mini() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/coco-mini")
}

/// A COCO file of the first `n` coco-mini train images with a person of more than 5 keypoints.
fn subset(dir: &Path, n: usize) -> PathBuf {
    let path = coco_mini().join("annotations/person_keypoints_train2017.json");
    let mut coco: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let annotations = coco["annotations"].as_array().unwrap().clone();
    let shown = |id: &Value| {
        annotations.iter().any(|a| &a["image_id"] == id && a["iscrowd"] == 0 && a["num_keypoints"].as_u64() > Some(5))
    };
    let keep: Vec<Value> =
        coco["images"].as_array().unwrap().iter().map(|i| i["id"].clone()).filter(shown).take(n).collect();
    coco["images"] = coco["images"].as_array().unwrap().iter().filter(|i| keep.contains(&i["id"])).cloned().collect();
    coco["annotations"] = annotations.into_iter().filter(|a| keep.contains(&a["image_id"])).collect();
    let out = dir.join("train.json");
    std::fs::write(&out, coco.to_string()).unwrap();
    out
}

fn log_types(out: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(format!("{}.log", out.display())).unwrap();
    text.lines().map(|l| serde_json::from_str::<Value>(l).unwrap()["type"].as_str().unwrap().to_owned()).collect()
}

#[test]
fn a_run_validates_logs_and_resumes_to_the_same_network() {
    let tmp = temp("training-run");
    let dir = tmp.path();
    let paths = (subset(dir, 4), coco_mini().join("train2017"));
    let base = DataSettings::new(Dataset::COCOKP, paths.clone()).unwrap();
    let data = DataSettings {
        val: Some(paths),
        upsample: 2,
        square_edge: 161,
        augment: Some(AugmentConfig { square_edge: 161, ..AugmentConfig::for_dataset(base.defaults) }),
        ..base
    };
    let config = |out: PathBuf, epochs: usize| TrainingRunConfig {
        network: NetworkSource::Scratch("shufflenetv2k-mini".into()),
        epochs,
        batch_size: 2,
        val_batches: Some(1),
        seed: 3,
        ..TrainingRunConfig::new(vec![(TrainingSet::Dataset(Dataset::COCOKP), data.clone())], DeviceName::Cpu, out)
            .unwrap()
    };

    // two epochs straight, the second validation with the COCO AP
    let whole = dir.join("whole.safetensors");
    let mut run = TrainingRun::new(TrainingRunConfig { val_coco_ap: true, ..config(whole.clone(), 2) }).unwrap();
    assert_eq!((run.steps_per_epoch(), run.first_epoch()), (2, 0));
    let mut events = Vec::new();
    let summary = run
        .run(&mut |progress| {
            events.push(match progress {
                TrainingProgress::Epoch { epoch, epochs } => format!("epoch {epoch}/{epochs}"),
                TrainingProgress::Step { report } => format!("step {}", report.loss.is_finite()),
                TrainingProgress::CocoAp { epoch, evaluated } => format!("ap {epoch} {}", evaluated.stats.len()),
            })
        })
        .unwrap();
    assert_eq!(
        events,
        ["epoch 0/2", "step true", "step true", "ap 1 10", "epoch 1/2", "step true", "step true", "ap 2 10"]
    );
    assert_eq!((summary.checkpoint.as_path(), summary.steps), (whole.as_path(), 4));
    let epoch = ["train", "train", "train-epoch", "val-epoch"];
    let expected: Vec<&str> = std::iter::once("config").chain(epoch).chain(epoch).collect();
    assert_eq!(log_types(&whole), expected);

    // one epoch, then resumed to two: the same network, and the log continued
    let part = dir.join("part.safetensors");
    TrainingRun::new(config(part.clone(), 1)).unwrap().run(&mut |_| {}).unwrap();
    let mut resumed = TrainingRun::new(TrainingRunConfig { resume: true, ..config(part.clone(), 2) }).unwrap();
    assert_eq!(resumed.first_epoch(), 1);
    assert_eq!(resumed.run(&mut |_| {}).unwrap().steps, 4);
    let expected: Vec<&str> = std::iter::once("config").chain(epoch).chain(["config"]).chain(epoch).collect();
    assert_eq!(log_types(&part), expected);
    let (mut a, mut b) = (SavedModel::open(&whole).unwrap(), SavedModel::open(&part).unwrap());
    let names: Vec<String> = a.tensors().iter().map(|(n, _)| n.to_string()).collect();
    assert!(!names.is_empty());
    for name in names {
        assert!(a.read_f32(&name).unwrap() == b.read_f32(&name).unwrap(), "{name} differs after resuming");
    }

    // a finished run, and a run resumed with other settings, say which setting is at fault
    for config in [config(part.clone(), 2), TrainingRunConfig { seed: 4, ..config(part.clone(), 3) }] {
        let error = TrainingRun::new(TrainingRunConfig { resume: true, ..config }).err().unwrap();
        assert!(matches!(error, Error::Run { setting: RunSetting::Resume, .. }), "{error}");
    }
    let error = TrainingRun::new(TrainingRunConfig { batch_size: 0, ..config(part, 1) }).err().unwrap();
    assert!(matches!(error, Error::Run { setting: RunSetting::Counts, .. }), "{error}");
}

/// openpifpaf's `--head-consolidation` on the detector fixture (a COCO ShuffleNetV2K16, heads
/// upsampled 2x): the
/// base network as it was, the heads of the same dataset and name kept under their new place,
/// fresh heads for the others, and the network builds.
#[test]
fn a_checkpoints_heads_are_consolidated_as_openpifpafs() {
    use pifpaf::headmeta::{HeadMeta, PoseHeads, Strides};
    use pifpaf_nn::factory::{HeadConsolidation, consolidate_heads};
    use pifpaf_nn::{LoadOptions, Network};

    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference/fixtures/detector");
    let checkpoint = root.join("shufflenetv2k16-detector.pkl");
    let pose = |dataset| {
        let heads = PoseHeads::new(dataset, Strides::new(16, 2).unwrap(), false).unwrap();
        [HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf)]
    };
    // the animal heads first, then COCO's
    let metas: Vec<HeadMeta> = pose(Dataset::ANIMALPOSE).into_iter().chain(pose(Dataset::COCOKP)).collect();
    let tmp = temp("consolidate");
    let out = tmp.path().join("both.safetensors");
    let mut original = SavedModel::open(&checkpoint).unwrap();
    let saved = SavedModel::open(&checkpoint).unwrap();
    let mut both = consolidate_heads(saved, &metas, HeadConsolidation::FilterAndExtend, 1, &out).unwrap();
    let names: Vec<(String, String)> =
        both.heads().unwrap().iter().map(|h| (h.dataset().to_owned(), h.name().to_owned())).collect();
    assert_eq!(
        names,
        [("animal", "cif"), ("animal", "caf"), ("cocokp", "cif"), ("cocokp", "caf")].map(|(d, n)| (d.into(), n.into()))
    );
    let tensors: Vec<String> = original.tensors().iter().map(|(n, _)| n.to_string()).collect();
    for name in tensors {
        let new = match name.strip_prefix("head_nets.") {
            Some(rest) => format!("head_nets.{}{}", rest[..1].parse::<usize>().unwrap() + 2, &rest[1..]),
            None => name.clone(),
        };
        assert!(original.read_f32(&name).unwrap() == both.read_f32(&new).unwrap(), "{name} -> {new}");
    }
    let fresh = both.read_f32("head_nets.0.conv.weight").unwrap();
    assert_eq!(both.shape("head_nets.0.conv.weight").unwrap(), [20 * 5 * 4, 1392, 1, 1]);
    assert!(fresh.iter().all(|w| w.abs() <= 1.0 / 1392f32.sqrt()) && fresh.iter().any(|&w| w != 0.0));
    let network = Network::from_saved(both, &DeviceName::Cpu.device().unwrap(), LoadOptions::default()).unwrap();
    assert_eq!(network.heads.len(), 4);

    // `create` makes every head fresh; `keep` leaves the checkpoint as it is
    let saved = SavedModel::open(&checkpoint).unwrap();
    let mut created = consolidate_heads(saved, &metas[2..], HeadConsolidation::Create, 1, &out).unwrap();
    let (a, b) =
        (original.read_f32("head_nets.0.conv.weight").unwrap(), created.read_f32("head_nets.0.conv.weight").unwrap());
    assert_eq!(a.len(), b.len());
    assert!(a != b);
    let saved = SavedModel::open(&checkpoint).unwrap();
    let kept = consolidate_heads(saved, &metas[..2], HeadConsolidation::Keep, 1, &out).unwrap();
    assert_eq!(kept.heads().unwrap().len(), 2);
    assert_eq!(kept.heads().unwrap()[0].dataset(), "cocokp");
}
