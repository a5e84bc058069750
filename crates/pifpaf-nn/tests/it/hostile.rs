//! The network loader on tiny checkpoints made by `reference/tiny_checkpoints.py`: the valid one
//! at parity with openpifpaf, and broken ones (wrong shapes, missing tensors, NaN weights,
//! unsupported modules, a head over the wrong number of channels, truncated or foreign files)
//! refused with an error naming the file and the module, never a panic.

use std::path::{Path, PathBuf};

use ndarray::ArrayD;
use ndarray_npy::read_npy;
use pifpaf_nn::{LoadOptions, Network};

fn tiny() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/tiny")
}

fn load(path: &Path) -> pifpaf_nn::Result<Network> {
    Network::from_checkpoint(path, &crate::device(), LoadOptions::default())
}

#[test]
fn tiny_network_matches_openpifpaf() {
    let input: ArrayD<f32> = read_npy(tiny().join("input.npy")).unwrap();
    let shape: [usize; 4] = input.shape().try_into().unwrap();
    for fold_batchnorm in [false, true] {
        let network =
            Network::from_checkpoint(&tiny().join("tiny.pkl"), &crate::device(), LoadOptions { fold_batchnorm })
                .unwrap();
        let fields = network.fields_of(input.iter().copied().collect(), shape).unwrap();
        for (i, ours) in fields[0].iter().enumerate() {
            let expected: ArrayD<f32> = read_npy(tiny().join(format!("head{i}.npy"))).unwrap();
            assert_eq!(&expected.shape()[1..], ours.shape());
            let diff = ours.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(diff < 1e-4, "head {i}, folded {fold_batchnorm}: max |diff| {diff}");
        }
    }
}

#[test]
fn broken_checkpoints_are_refused_with_the_module_named() {
    for (file, needle) in [
        (
            "shape-mismatch.pkl",
            "base_net.stage3.0.branch2.0.weight: tensor has shape [8, 17, 1, 1], the network needs [8, 16, 1, 1]",
        ),
        ("missing-tensor.pkl", "base_net.conv5.1.running_var: missing tensor"),
        ("channel-mismatch.pkl", "base_net: the channels or sizes of its modules do not fit together"),
        ("nan-weight.pkl", "base_net.input_block.0.0.weight: non-finite value NaN"),
        ("process-input.pkl", "process_input: input and head post-processing modules are not supported"),
        ("extra-tensor.pkl", "model: tensors the network does not use: base_net.extra"),
        ("head-channels.pkl", "head_nets.1.conv: reads 17 channels in 1 group(s) where the head's input has 16"),
    ] {
        let error = load(&tiny().join(file)).unwrap_err().to_string();
        assert!(error.contains(file) && error.contains(needle), "{file}: {error}");
    }
}

#[test]
fn truncated_and_foreign_files_are_refused() {
    let tmp = tempfile::Builder::new().prefix("pifpaf-nn-hostile-").tempdir().unwrap();
    let dir = tmp.path();
    let bytes = std::fs::read(tiny().join("tiny.pkl")).unwrap();
    let cases: [(&str, &[u8]); 3] =
        [("truncated.pkl", &bytes[..bytes.len() / 2]), ("empty.pkl", b""), ("text.pkl", b"not a checkpoint\n")];
    for (name, content) in cases {
        let path = dir.join(name);
        std::fs::write(&path, content).unwrap();
        let error = load(&path).unwrap_err().to_string();
        assert!(error.contains(name) && error.contains("PyTorch zip checkpoint"), "{name}: {error}");
    }
    let error = load(&dir.join("absent.pkl")).unwrap_err().to_string();
    assert!(error.contains("absent.pkl"), "{error}");
}
