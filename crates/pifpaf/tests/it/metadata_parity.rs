//! Every [`Dataset`]'s pose against openpifpaf 0.13.11's head metas, as dumped by
//! `reference/metas_fixture.py` into `reference/fixtures/metas.json`.

use std::collections::BTreeMap;

use pifpaf::metadata::{Connection, Dataset, PoseMeta};
use serde::Deserialize;

/// One dataset's head-meta values as openpifpaf builds them; skeletons 1-based.
#[derive(Debug, Deserialize)]
struct Fixture {
    dataset: String,
    keypoints: Vec<String>,
    skeleton: Vec<[usize; 2]>,
    sigmas: Vec<f64>,
    /// `None` where the data module sets none: openpifpaf's `Annotation` then uses ones.
    score_weights: Option<Vec<f64>>,
    /// As the data module hands it to `HFlip`; may name keypoints the pose lacks.
    hflip: BTreeMap<String, String>,
    /// The permutation `HFlip` applies, 0-based.
    hflip_indices: Vec<usize>,
    pose: Vec<[f64; 3]>,
    draw_skeleton: Option<Vec<[usize; 2]>>,
    dense_connections: Option<Vec<[usize; 2]>>,
}

fn fixtures() -> BTreeMap<String, Fixture> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../reference/fixtures/metas.json");
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn one_based(connections: &[Connection]) -> Vec<[usize; 2]> {
    connections.iter().map(|&(a, b)| [a + 1, b + 1]).collect()
}

fn assert_close(what: &str, ours: impl IntoIterator<Item = f32>, theirs: &[f64]) {
    let ours: Vec<f64> = ours.into_iter().map(f64::from).collect();
    assert_eq!(ours.len(), theirs.len(), "{what}: length");
    for (i, (a, b)) in ours.iter().zip(theirs).enumerate() {
        assert!((a - b).abs() <= 1e-6, "{what}[{i}]: ours {a}, openpifpaf {b}");
    }
}

fn assert_parity(dataset: Dataset) {
    let fixtures = fixtures();
    let fixture = fixtures
        .get(dataset.name())
        .unwrap_or_else(|| panic!("{dataset}: not in the fixture; rerun reference/metas_fixture.py"));
    let pose: &PoseMeta = dataset.pose();

    assert_eq!(dataset.headmeta_dataset(), fixture.dataset, "{dataset}: head-meta dataset");
    assert_eq!(pose.keypoints, fixture.keypoints, "{dataset}: keypoints");
    assert_eq!(pose.skeleton_one_based(), fixture.skeleton, "{dataset}: skeleton");
    let draw = fixture.draw_skeleton.as_ref().expect("openpifpaf metas have a draw skeleton");
    assert_eq!(&one_based(pose.draw_skeleton), draw, "{dataset}: draw skeleton");
    assert_eq!(dataset.dense_connections().map(one_based), fixture.dense_connections, "{dataset}: dense connections");

    assert_close(&format!("{dataset}: sigmas"), pose.sigmas.iter().copied(), &fixture.sigmas);
    let ones = vec![1.0; fixture.keypoints.len()];
    let weights = fixture.score_weights.as_deref().unwrap_or(&ones);
    assert_close(&format!("{dataset}: score weights"), pose.score_weights.iter().copied(), weights);
    assert_eq!(pose.upright_pose.len(), fixture.pose.len(), "{dataset}: pose length");
    for (i, (ours, theirs)) in pose.upright_pose.iter().zip(&fixture.pose).enumerate() {
        assert_close(&format!("{dataset}: pose[{i}]"), ours.iter().copied(), theirs);
    }

    let ours: BTreeMap<String, String> = pose.hflip.iter().map(|&(a, b)| (a.to_owned(), b.to_owned())).collect();
    assert_eq!(ours.len(), pose.hflip.len(), "{dataset}: a keypoint flips twice");
    let known = |name: &String| fixture.keypoints.contains(name);
    let theirs: BTreeMap<String, String> =
        fixture.hflip.iter().filter(|(a, b)| known(a) && known(b)).map(|(a, b)| (a.clone(), b.clone())).collect();
    assert_eq!(ours, theirs, "{dataset}: hflip pairs between its keypoints");
    assert_eq!(pose.hflip_indices(), fixture.hflip_indices, "{dataset}: hflip permutation");
}

#[test]
fn fixture_covers_every_dataset() {
    let in_fixture: Vec<String> = fixtures().into_keys().collect();
    let mut ours: Vec<String> = Dataset::ALL.iter().map(|d| d.name().to_owned()).collect();
    ours.sort();
    assert_eq!(ours, in_fixture);
}

#[test]
fn cocokp() {
    assert_parity(Dataset::COCOKP);
}

#[test]
fn crowdpose() {
    assert_parity(Dataset::CROWDPOSE);
}

#[test]
fn posetrack2018() {
    assert_parity(Dataset::POSETRACK);
}

#[test]
fn apollo_24() {
    assert_parity(Dataset::APOLLOCAR_24);
}

#[test]
fn apollo_66() {
    assert_parity(Dataset::APOLLOCAR_66);
}

#[test]
fn animal() {
    assert_parity(Dataset::ANIMALPOSE);
}

#[test]
fn wholebody() {
    assert_parity(Dataset::WHOLEBODY);
}

/// The wholebody data module's local-centrality weights and its training and evaluation
/// defaults (the fixture's `local_centrality_weights` and `eval`).
#[test]
fn wholebody_training_and_evaluation_defaults() {
    #[derive(Deserialize)]
    struct Defaults {
        local_centrality_weights: Vec<f64>,
        eval: serde_json::Value,
    }
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../reference/fixtures/metas.json");
    let all: BTreeMap<String, serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let fixture: Defaults = serde_json::from_value(all["wholebody"].clone()).unwrap();
    let training = Dataset::WHOLEBODY.training().unwrap();
    assert_close(
        "local centrality",
        training.local_centrality_weights.unwrap().iter().copied(),
        &fixture.local_centrality_weights,
    );
    let eval = &fixture.eval;
    assert_eq!(training.train_annotations, eval["train_annotations"]);
    assert_eq!(training.train_image_dir, eval["train_image_dir"]);
    assert_eq!(u64::from(training.square_edge), eval["square_edge"]);
    assert_eq!(training.bmin, eval["bmin"].as_f64().unwrap());
    assert_eq!(training.min_kp_anns as u64, eval["min_kp_anns"]);
    assert_eq!(training.upsample_stride as u64, eval["upsample_stride"]);
    let evaluation = Dataset::WHOLEBODY.evaluation().unwrap();
    assert_eq!(evaluation.annotations, eval["annotations"]);
    assert_eq!(evaluation.image_dir, eval["image_dir"]);
    assert_eq!(evaluation.long_edge.map(u64::from), eval["long_edge"].as_u64());
}
