//! The decoder against openpifpaf 0.13.11 on the oracle fields of
//! `shared/reference/fixtures/decoder` (made by `shared/reference/decoder_fixture.py`) and, for
//! the dense-connection decoder, `reference/fixtures/decoder-dense` (`reference/dense_fixture.py`).
//!
//! Per case: every reference pose has a pose of ours whose keypoints visible in
//! both lie within 0.5 px and whose score is within 0.01; pose counts differ by at most 5%; the
//! COCO AP of our poses is within 0.005 of the reference's. (Before the seeds and the NMS
//! were sorted in the order of the reference's unstable sort, 96% matched on clean fields,
//! where many seeds tie.) Decoding in parallel gives the same
//! poses as decoding sequentially.

use std::path::{Path, PathBuf};

use pifpaf::annotation::Annotation;
use pifpaf::decoder::{CifCaf, CifCafConfig};
use pifpaf::eval::{KeypointEvalParams, evaluate_keypoints};
use pifpaf::headmeta::{PoseHeads, Strides};
use pifpaf::metadata::Dataset;
use pifpaf::preprocess::InverseTransform;
use serde::Deserialize;

fn shared() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
}

#[derive(Deserialize)]
struct Meta {
    image_id: u64,
    stride: usize,
    offset: [f32; 2],
    scale: [f32; 2],
    force_complete_pose: bool,
    #[serde(default)]
    dense_connections: bool,
}

#[derive(Deserialize)]
struct RefPose {
    keypoints: Vec<f32>,
    score: f32,
}

#[derive(Deserialize)]
struct Summary {
    coco_stats: Vec<f64>,
    /// The images scored, where the fixture scored only the ones it decoded.
    image_ids: Option<Vec<u64>>,
}

fn read<T: for<'de> Deserialize<'de>>(path: &Path) -> T {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Whether `ours` matches `reference`: keypoints visible in both within 0.5 px, score within 0.01.
fn matches(ours: &Annotation, reference: &RefPose) -> bool {
    (ours.score - reference.score).abs() <= 0.01
        && ours.keypoints.iter().zip(reference.keypoints.chunks(3)).all(|(k, r)| {
            k.confidence <= 0.0 || r[2] <= 0.0 || ((k.x - r[0]).powi(2) + (k.y - r[1]).powi(2)).sqrt() <= 0.5
        })
}

fn check_case(dir: &Path) {
    let case = dir.file_name().unwrap().to_string_lossy();
    let mut images: Vec<PathBuf> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.join("fields.npz").exists()).collect();
    images.sort();
    let (mut n_ref, mut n_ours, mut n_matched) = (0, 0, 0);
    let mut results = Vec::new();
    for image in &images {
        let meta: Meta = read(&image.join("meta.json"));
        let reference: Vec<RefPose> = read(&image.join("decoded.json"));
        let strides = Strides::new(meta.stride * 2, 2).unwrap();
        let heads = PoseHeads::new(Dataset::COCOKP, strides, meta.dense_connections).unwrap();
        let mut config = CifCafConfig::default();
        if meta.force_complete_pose {
            config = config.with_force_complete(0.001);
        }
        let cafs: Vec<_> = std::iter::once(&heads.caf).chain(&heads.dense).collect();
        let decoder = CifCaf::new(&heads.cif, &cafs, config.clone()).unwrap();
        let parallel = CifCaf::new(&heads.cif, &cafs, CifCafConfig { parallel: true, ..config }).unwrap();
        let names: Vec<_> = std::iter::once("cif").chain(cafs.iter().map(|m| m.name.as_str())).collect();
        let fields = pifpaf::fields::read_npz(&image.join("fields.npz"), &names).unwrap();
        let caf_views: Vec<_> = fields[1..].iter().map(|f| f.view()).collect();
        let ours = decoder.decode(fields[0].view(), &caf_views).unwrap();
        assert_eq!(parallel.decode(fields[0].view(), &caf_views).unwrap(), ours, "parallel decoding differs");
        let matched = reference.iter().filter(|r| ours.iter().any(|o| matches(o, r))).count();
        if matched < reference.len() {
            eprintln!(
                "{case}/{}: {matched} of {} reference poses matched, {} ours",
                meta.image_id,
                reference.len(),
                ours.len()
            );
        }
        n_ref += reference.len();
        n_ours += ours.len();
        n_matched += matched;
        let inverse = InverseTransform { offset: meta.offset, scale: meta.scale };
        results.extend(ours.iter().map(|a| inverse.apply(a).to_coco_result(meta.image_id)));
    }
    let gt = shared().join("data/coco-mini/annotations/person_keypoints_val2017.json");
    let summary: Summary = read(&dir.join("summary.json"));
    let params = KeypointEvalParams { image_ids: summary.image_ids.clone(), ..KeypointEvalParams::default() };
    let stats = evaluate_keypoints(&gt, &results, &params).unwrap();
    let share = n_matched as f64 / n_ref as f64;
    eprintln!(
        "{case}: matched {n_matched}/{n_ref} ({:.1}%), poses ours {n_ours} ref {n_ref}, AP ours {:.4} ref {:.4}",
        100.0 * share,
        stats.stats[0],
        summary.coco_stats[0]
    );
    assert!(n_matched == n_ref, "{case}: only {:.1}% of the reference poses matched", 100.0 * share);
    assert!((n_ours as f64 - n_ref as f64).abs() <= 0.05 * n_ref as f64, "{case}: {n_ours} poses, reference {n_ref}");
    assert!(
        (stats.stats[0] - summary.coco_stats[0]).abs() <= 0.005,
        "{case}: AP {} vs {}",
        stats.stats[0],
        summary.coco_stats[0]
    );
}

fn sparse(case: &str) -> PathBuf {
    shared().join("reference/fixtures/decoder").join(case)
}

fn dense(case: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/decoder-dense").join(case)
}

#[test]
fn val_clean() {
    check_case(&sparse("val-clean"));
}

#[test]
fn val_clean_complete() {
    check_case(&sparse("val-clean-complete"));
}

#[test]
fn val_noise03() {
    check_case(&sparse("val-noise03"));
}

#[test]
fn val_noise03_complete() {
    check_case(&sparse("val-noise03-complete"));
}

#[test]
fn val_801_noise05() {
    check_case(&sparse("val-801-noise05"));
}

#[test]
fn dense_clean() {
    check_case(&dense("val-dense-clean"));
}

#[test]
fn dense_noise03() {
    check_case(&dense("val-dense-noise03"));
}
