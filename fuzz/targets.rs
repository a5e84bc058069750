//! The fuzz targets' bodies: one function per parser that reads user files, given the input
//! as a file (the readers take paths, as the commands do). The libFuzzer binaries
//! (`fuzz_targets/`) call them; `crates/pifpaf/tests/it/fuzz_corpus.rs` replays every corpus
//! file through them in the ordinary test run. What must hold is that each returns: an input
//! is a value or an error, never a panic, with memory and time bounded (`pifpaf::limits`; the
//! fuzzer's `-rss_limit_mb` and `-timeout` enforce them).

// each libFuzzer binary uses one target of the list
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use pifpaf::checkpoint::saved::SavedModel;
use pifpaf::eval::{KeypointEvalParams, KeypointEvaluator};

/// A target's body: it reads the input file `path`.
pub type Target = fn(path: &Path);

/// Every target: its name (its corpus folder) and its body.
pub const TARGETS: &[(&str, Target)] = &[
    ("checkpoint", checkpoint),
    ("npz", npz),
    ("coco", coco),
    ("posetrack", posetrack),
    ("voc", voc),
    ("image", image),
    ("spec", spec),
    ("training_log", training_log),
];

/// Writes `data` to this process's input file for `target` and returns its path (on tmpfs
/// where there is one).
pub fn input_file(target: &str, data: &[u8]) -> PathBuf {
    let shm = Path::new("/dev/shm");
    let dir = if shm.is_dir() { shm.to_owned() } else { std::env::temp_dir() };
    let path = dir.join(format!("pifpaf-fuzz-{}-{target}", std::process::id()));
    std::fs::write(&path, data).expect("the fuzz input file is writable");
    path
}

/// openpifpaf checkpoints (a zip archive with a pickle and tensor records) and pifpaf's
/// safetensors files, as `predict --checkpoint` opens them: the module tree, the head metas,
/// every tensor.
pub fn checkpoint(path: &Path) {
    let Ok(mut model) = SavedModel::open(path) else { return };
    let _ = model.heads();
    let names: Vec<String> = model.tensors().iter().map(|(name, _)| name.to_string()).collect();
    for name in names {
        let _ = model.read_f32(&name);
    }
}

/// Fields as `.npz` archives and `.npy` arrays (`pifpaf decode`'s input).
pub fn npz(path: &Path) {
    let _ = pifpaf::fields::read_npz(path, &["cif", "caf"]);
    let _ = pifpaf::fields::read_npy(path);
}

/// COCO keypoint annotation files (training and evaluation, COCO-WholeBody's too) and COCO
/// results files (`eval-coco --predictions`), the file scored against itself.
pub fn coco(path: &Path) {
    let _ = pifpaf::dataset::coco::CocoKeypoints::open(path, 1, 17);
    let _ = pifpaf::dataset::coco::CocoKeypoints::open(path, 1, 133);
    let results = pifpaf::eval::read_results(path);
    if let (Ok(evaluator), Ok(results)) = (KeypointEvaluator::new(path, &KeypointEvalParams::default()), &results) {
        let _ = evaluator.evaluate(results);
    }
    let _ = pifpaf::eval::wholebody::WholebodyEvaluator::new(path, &KeypointEvalParams::default());
}

/// PoseTrack 2018 sequence files, as training, `eval --dataset posetrack2018` and
/// `eval-posetrack` read them.
pub fn posetrack(path: &Path) {
    let _ = pifpaf::posetrack::PoseTrack18::read(path);
    let _ = pifpaf::eval::posetrack::annolist::read_annolist(path);
}

/// Animal-Pose's VOC XML annotations (`convert-animalpose`).
pub fn voc(path: &Path) {
    let _ = pifpaf::dataset::convert::animalpose::annotation(path, 1);
}

/// Images through the predictor's reader (JPEG through libjpeg-turbo, PNG).
pub fn image(path: &Path) {
    let _ = pifpaf::preprocess::read_image(path);
}

/// Dataset spec files (`--dataset-spec`), read and validated (not leaked into a dataset: the
/// fuzzer would accumulate them).
pub fn spec(path: &Path) {
    if let Ok(spec) = pifpaf::metadata::custom::read(path) {
        let _ = spec.validate();
    }
}

/// Training logs (`pifpaf plot-log`), read into their curves: every point must be finite.
pub fn training_log(path: &Path) {
    let Ok(curves) = pifpaf::logs::TrainingCurves::read(path) else { return };
    let field_points = curves.fields.iter().flat_map(|(_, points)| points);
    let points = [&curves.step_loss, &curves.lr, &curves.train_epoch, &curves.val_epoch].into_iter().flatten();
    assert!(points.chain(field_points).all(|(x, y)| x.is_finite() && y.is_finite()));
}
