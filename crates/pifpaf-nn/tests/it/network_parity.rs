//! The networks against openpifpaf 0.13.11 on the fixture checkpoints of
//! `../shared/reference/fixtures/network/` (made by `network_fixture.py`): the eval-mode head
//! outputs for the same preprocessed input.

use std::path::{Path, PathBuf};

use burn::tensor::{Tensor, TensorData};
use ndarray::ArrayD;
use ndarray_npy::read_npy;
use pifpaf_nn::{DeviceName, LoadOptions, Network};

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

/// Our output `ours` of a head against the fixture's `<stem>.npy` (and `<stem>_f64.npy` where
/// the fixture has it); `stem` is `head<i>` or, for a tracking fixture, `head<i>_frame<k>`.
fn head_diff(ours: &[f32], shape: &[usize], dir: &Path, stem: &str) -> HeadDiff {
    let expected = read(&dir.join(format!("{stem}.npy")));
    assert_eq!(shape, expected.shape(), "{stem} shape");
    let diff = max_diff(ours.iter().map(|&v| f64::from(v)), expected.iter().map(|&v| f64::from(v))) as f32;
    let range = expected.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v))
        - expected.iter().fold(f32::INFINITY, |m, &v| m.min(v));
    let f64_path = dir.join(format!("{stem}_f64.npy"));
    let exact = f64_path.is_file().then(|| {
        let exact: ArrayD<f64> = read_npy(&f64_path).unwrap();
        let ours = max_diff(ours.iter().map(|&v| f64::from(v)), exact.iter().copied());
        let reference = max_diff(expected.iter().map(|&v| f64::from(v)), exact.iter().copied());
        (ours, reference)
    });
    HeadDiff { diff, range, exact }
}

impl HeadDiff {
    /// Within 1e-3 absolute and 1e-4 of the output's range of openpifpaf's output; where the
    /// float32 reference itself is further than that from the exact float64 result, about as
    /// far from it as the reference is (float32 rounding of a deep random network: at most 1.25
    /// times as far; and within 1e-4 of the range).
    fn holds(&self) -> bool {
        let close = self.diff <= 1e-3 && self.diff <= 1e-4 * self.range;
        let as_exact =
            self.exact.is_some_and(|(ours, reference)| ours <= 1.25 * reference && self.diff <= 1e-4 * self.range);
        close || as_exact
    }
}

/// Runs the checkpoint in `dir` on its `input.npy` and compares every head. On the CPU a pass
/// on a smaller crop comes first: the buffers it leaves for the next pass must change nothing
/// (elsewhere the pass would only add kernels to compile).
fn compare(dir: &Path, checkpoint: &str, options: LoadOptions) -> Vec<HeadDiff> {
    let device = crate::device();
    let network = Network::from_checkpoint(&dir.join(checkpoint), &device, options).unwrap();
    let input = read(&dir.join("input.npy"));
    let shape: [usize; 4] = input.shape().try_into().unwrap();
    let x = Tensor::<4>::from_data(TensorData::new(input.iter().copied().collect(), shape), &device);
    if device == DeviceName::Cpu.device().unwrap() {
        let crop = x.clone().narrow(2, 0, shape[2] / 2 + 3).narrow(3, 0, shape[3] / 2 + 5);
        drop(network.shell.forward(crop));
    }
    let outputs = network.shell.forward(x);
    outputs
        .into_iter()
        .enumerate()
        .map(|(i, out)| {
            let shape = out.dims().to_vec();
            let ours = out.into_data().try_into_vec::<f32>().unwrap();
            let d = head_diff(&ours, &shape, dir, &format!("head{i}"));
            println!(
                "{checkpoint} head {i}: max |diff| {:.3e}, range {:.3}, vs float64 (ours, torch) {:?}, {options:?}",
                d.diff, d.range, d.exact
            );
            d
        })
        .collect()
}

/// Every head of the checkpoint in `dir` passes [`HeadDiff::holds`], with BatchNorm folded
/// and not.
fn assert_parity(dir: &Path, checkpoint: &str) {
    for fold_batchnorm in [false, true] {
        for d in compare(dir, checkpoint, LoadOptions { fold_batchnorm }) {
            assert!(
                d.holds(),
                "max |diff| {} for output range {}; from float64 (ours, openpifpaf's) {:?}",
                d.diff,
                d.range,
                d.exact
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
/// as close to openpifpaf's `TrackingBase` output as [`HeadDiff::holds`] asks; frame 2's TCAF
/// head without the cache (paired with itself) is not.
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
    let device = crate::device();
    let input = |k: usize| {
        let input = read(&dir.join(format!("input_frame{k}.npy")));
        let shape: [usize; 4] = input.shape().try_into().unwrap();
        Tensor::<4>::from_data(TensorData::new(input.iter().copied().collect(), shape), &device)
    };
    let diff = |out: Tensor<5>, stem: &str| {
        let shape = out.dims().to_vec();
        head_diff(&out.into_data().try_into_vec::<f32>().unwrap(), &shape, dir, stem)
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
                let d = diff(out, &format!("head{i}_frame{k}"));
                println!(
                    "{basenet} frame {k} head {i}: max |diff| {:.3e}, vs float64 {:?} ({options:?})",
                    d.diff, d.exact
                );
                assert!(d.holds(), "frame {k} head {i}: max |diff| {}, from float64 {:?}", d.diff, d.exact);
            }
        }
        let alone = diff(network.shell.forward(input(2)).pop().unwrap(), "head2_frame2");
        assert!(!alone.holds(), "frame 2's TCAF without the previous frame is as close ({})", alone.diff);
    }
}

/// A network folded for inference on the CPU holds the weights of its base network's
/// convolutions once, in the CPU kernels that run them: burn keeps only the heads (issue 17's
/// "weights once").
#[test]
fn a_network_folded_for_the_cpu_keeps_its_weights_once() {
    use burn::module::Module;

    let checkpoint = fixtures().join("shufflenetv2k16/shufflenetv2k16.pkl");
    let device = DeviceName::Cpu.device().unwrap();
    let folded = Network::from_checkpoint(&checkpoint, &device, LoadOptions::default()).unwrap();
    let unfolded = Network::from_checkpoint(&checkpoint, &device, LoadOptions { fold_batchnorm: false }).unwrap();
    let (burn, all) = (folded.shell.num_params(), unfolded.shell.num_params());
    // the heads' 1x1 convolutions to 340 and 684 channels from 1392: 1.43 million
    assert!(all > 9_000_000 && burn < 1_500_000, "burn holds {burn} of {all} parameters");
}

/// On the CPU, a batch of two images gives each image's fields as it alone does: the blocks
/// that run in place between planes (ShuffleNetV2K's channel shuffle kept as an order) keep
/// each image's planes apart.
#[test]
fn a_batch_on_the_cpu_gives_each_images_fields() {
    let dir = fixtures().join("shufflenetv2k16");
    let device = DeviceName::Cpu.device().unwrap();
    let network = Network::from_checkpoint(&dir.join("shufflenetv2k16.pkl"), &device, LoadOptions::default()).unwrap();
    let input = read(&dir.join("input.npy"));
    let shape: [usize; 4] = input.shape().try_into().unwrap();
    let first = Tensor::<4>::from_data(TensorData::new(input.iter().copied().collect(), shape), &device);
    let second = first.clone().flip([3]).mul_scalar(0.5);
    let alone: Vec<Vec<Vec<f32>>> = [first.clone(), second.clone()]
        .into_iter()
        .map(|x| {
            network.shell.forward(x).into_iter().map(|out| out.into_data().try_into_vec::<f32>().unwrap()).collect()
        })
        .collect();
    let batch = network.shell.forward(Tensor::cat(vec![first, second], 0));
    for (head, out) in batch.into_iter().enumerate() {
        let values = out.into_data().try_into_vec::<f32>().unwrap();
        let (a, b) = values.split_at(values.len() / 2);
        for (image, (ours, alone)) in [a, b].into_iter().zip([&alone[0][head], &alone[1][head]]).enumerate() {
            let diff = max_diff(ours.iter().map(|&v| f64::from(v)), alone.iter().map(|&v| f64::from(v)));
            assert!(ours.len() == alone.len() && diff <= 1e-5, "head {head}, image {image}: max |diff| {diff}");
        }
    }
}
