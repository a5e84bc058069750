//! The networks against openpifpaf 0.13.11 on the fixture checkpoints of
//! `../shared/reference/fixtures/network/` (made by `network_fixture.py`): the eval-mode head
//! outputs for the same preprocessed input.

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use ndarray::{ArrayD, IxDyn};
use ndarray_npy::read_npy;
use pifpaf_nn::{LoadOptions, Network};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference/fixtures/network")
}

fn read(path: &Path) -> ArrayD<f32> {
    read_npy(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Per head: our max abs difference to the reference, the reference output's range, and, where
/// the fixture has the float64 outputs (`head<i>_f64.npy`), our and the reference's max abs
/// difference to them.
struct HeadDiff {
    diff: f32,
    range: f32,
    exact: Option<(f64, f64)>,
}

fn max_diff(a: impl Iterator<Item = f64>, b: impl Iterator<Item = f64>) -> f64 {
    a.zip(b).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
}

/// Runs the checkpoint in `dir` on its `input.npy` and compares every head.
fn compare(dir: &Path, checkpoint: &str, options: LoadOptions) -> Vec<HeadDiff> {
    let device = Device::default();
    let network = Network::from_checkpoint(&dir.join(checkpoint), &device, options).unwrap();
    let input = read(&dir.join("input.npy"));
    let shape: [usize; 4] = input.shape().try_into().unwrap();
    let x = Tensor::<4>::from_data(TensorData::new(input.iter().copied().collect(), shape), &device);
    let outputs = network.shell.forward(x);
    outputs
        .into_iter()
        .enumerate()
        .map(|(i, out)| {
            let expected = read(&dir.join(format!("head{i}.npy")));
            assert_eq!(out.dims().as_slice(), expected.shape(), "head {i} shape");
            let ours = ArrayD::from_shape_vec(IxDyn(&out.dims()), out.into_data().try_into_vec::<f32>().unwrap()).unwrap();
            let diff = max_diff(ours.iter().map(|&v| f64::from(v)), expected.iter().map(|&v| f64::from(v))) as f32;
            let range = expected.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v))
                - expected.iter().fold(f32::INFINITY, |m, &v| m.min(v));
            let f64_path = dir.join(format!("head{i}_f64.npy"));
            let exact = f64_path.is_file().then(|| {
                let exact: ArrayD<f64> = read_npy(&f64_path).unwrap();
                let ours = max_diff(ours.iter().map(|&v| f64::from(v)), exact.iter().copied());
                let reference = max_diff(expected.iter().map(|&v| f64::from(v)), exact.iter().copied());
                (ours, reference)
            });
            println!("{checkpoint} head {i}: max |diff| {diff:.3e}, range {range:.3}, vs float64 (ours, torch) {exact:?}, {options:?}");
            HeadDiff { diff, range, exact }
        })
        .collect()
}

/// Within 1e-3 absolute and 1e-4 of the output's range of openpifpaf's output; where the float32
/// reference itself is further than that from the exact float64 result, no further from it than
/// the reference is.
fn assert_parity(dir: &Path, checkpoint: &str) {
    for fold_batchnorm in [false, true] {
        for HeadDiff { diff, range, exact } in compare(dir, checkpoint, LoadOptions { fold_batchnorm }) {
            if diff <= 1e-3 && diff <= 1e-4 * range {
                continue;
            }
            let Some((ours, reference)) = exact else { panic!("max |diff| {diff} for output range {range}") };
            assert!(
                ours <= reference && diff <= 1e-4 * range,
                "max |diff| {diff}; from float64: ours {ours}, openpifpaf's {reference}"
            );
        }
    }
}

#[test]
fn shufflenetv2k16_matches_openpifpaf() {
    assert_parity(&fixtures().join("shufflenetv2k16"), "shufflenetv2k16.pkl");
}

/// The fixtures too large for git, made by `reference/network_fixtures.sh` into `.fixtures/`.
fn generated(basenet: &str) -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.fixtures/network").join(basenet);
    if dir.join(format!("{basenet}.pkl")).is_file() {
        return Some(dir);
    }
    eprintln!("skipped: {} is absent; make it with reference/network_fixtures.sh {basenet}", dir.display());
    None
}

#[test]
fn resnet50_matches_openpifpaf() {
    if let Some(dir) = generated("resnet50") {
        assert_parity(&dir, "resnet50.pkl");
    }
}

#[test]
fn shufflenetv2k30_matches_openpifpaf() {
    if let Some(dir) = generated("shufflenetv2k30") {
        assert_parity(&dir, "shufflenetv2k30.pkl");
    }
}

/// The tracking network: two frames through one feature cache, every head of each frame
/// within 1e-3 absolute and 1e-4 of its range of openpifpaf's `TrackingBase` output; frame 2's
/// TCAF head without the cache (paired with itself) is not.
#[test]
fn tshufflenetv2k16_tracks_two_frames_as_openpifpaf() {
    assert_tracking_parity(&fixtures().join("tshufflenetv2k16"), "tshufflenetv2k16");
}

#[test]
fn tresnet50_tracks_two_frames_as_openpifpaf() {
    if let Some(dir) = generated("tresnet50") {
        assert_tracking_parity(&dir, "tresnet50");
    }
}

#[test]
fn tshufflenetv2k30_tracks_two_frames_as_openpifpaf() {
    if let Some(dir) = generated("tshufflenetv2k30") {
        assert_tracking_parity(&dir, "tshufflenetv2k30");
    }
}

/// The two-frame check of the tracking network `basenet`'s fixture in `dir`.
fn assert_tracking_parity(dir: &Path, basenet: &str) {
    use pifpaf_nn::tracking::FeatureCache;
    let device = Device::default();
    let input = |k: usize| {
        let input = read(&dir.join(format!("input_frame{k}.npy")));
        let shape: [usize; 4] = input.shape().try_into().unwrap();
        Tensor::<4>::from_data(TensorData::new(input.iter().copied().collect(), shape), &device)
    };
    let within = |out: Tensor<5>, expected: &ArrayD<f32>| -> (bool, f32) {
        assert_eq!(out.dims().as_slice(), expected.shape());
        let ours = out.into_data().try_into_vec::<f32>().unwrap();
        let diff = max_diff(ours.iter().map(|&v| f64::from(v)), expected.iter().map(|&v| f64::from(v))) as f32;
        let range = expected.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v))
            - expected.iter().fold(f32::INFINITY, |m, &v| m.min(v));
        (diff <= 1e-3 && diff <= 1e-4 * range, diff)
    };
    for fold_batchnorm in [false, true] {
        let options = LoadOptions { fold_batchnorm };
        let network = Network::from_checkpoint(&dir.join(format!("{basenet}.pkl")), &device, options).unwrap();
        assert_eq!(network.heads.iter().map(|h| h.name()).collect::<Vec<_>>(), ["cif", "caf", "tcaf"]);
        let mut cache = FeatureCache::new();
        for k in [1, 2] {
            let outputs = network.shell.forward_frame(input(k), &mut cache);
            assert_eq!(outputs.len(), 3);
            for (i, out) in outputs.into_iter().enumerate() {
                let (ok, diff) = within(out, &read(&dir.join(format!("head{i}_frame{k}.npy"))));
                println!("{basenet} frame {k} head {i}: max |diff| {diff:.3e} ({options:?})");
                assert!(ok, "frame {k} head {i}: max |diff| {diff}");
            }
        }
        let alone = network.shell.forward(input(2)).pop().unwrap();
        let (ok, diff) = within(alone, &read(&dir.join("head2_frame2.npy")));
        assert!(!ok, "frame 2's TCAF without the previous frame is as close ({diff})");
    }
}
