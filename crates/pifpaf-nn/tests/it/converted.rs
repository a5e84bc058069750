//! pifpaf's own safetensors format: a converted checkpoint builds the same network (bit for bit)
//! as the openpifpaf checkpoint it came from, and damaged or hostile files are refused with an
//! error naming the file.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use ndarray::ArrayD;
use ndarray_npy::read_npy;
use pifpaf::checkpoint::saved::SavedModel;
use pifpaf_nn::{DeviceName, LoadOptions, Network};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};

fn tiny() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/tiny")
}

/// A fresh temporary directory for one test, removed when the guard drops.
fn temp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("pifpaf-nn-{name}-")).tempdir().unwrap()
}

/// On the CPU whatever `PIFPAF_TEST_DEVICE` says: what is checked is the file format, and the
/// networks' outputs on other devices are `network_parity`'s.
fn load(path: &Path, fold_batchnorm: bool) -> pifpaf_nn::Result<Network> {
    Network::from_checkpoint(path, &DeviceName::Cpu.device().unwrap(), LoadOptions { fold_batchnorm })
}

fn convert(checkpoint: &Path, out: &Path) {
    SavedModel::open(checkpoint).unwrap().save_safetensors(out).unwrap();
}

/// Both files give bit-identical fields on `input`, folded and unfolded, and the same heads.
fn assert_same_network(checkpoint: &Path, converted: &Path, input: &Path) {
    let input: ArrayD<f32> = read_npy(input).unwrap();
    let shape: [usize; 4] = input.shape().try_into().unwrap();
    for fold_batchnorm in [false, true] {
        let (a, b) = (load(checkpoint, fold_batchnorm).unwrap(), load(converted, fold_batchnorm).unwrap());
        assert_eq!(a.heads, b.heads);
        let values: Vec<f32> = input.iter().copied().collect();
        let (fa, fb) = (a.fields_of(values.clone(), shape).unwrap(), b.fields_of(values, shape).unwrap());
        for (head, (x, y)) in fa[0].iter().zip(&fb[0]).enumerate() {
            assert_eq!(x.shape(), y.shape());
            let same = x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits());
            assert!(same, "{}: head {head} differs, folded {fold_batchnorm}", converted.display());
        }
    }
}

#[test]
fn converted_networks_equal_their_checkpoints() {
    let tmp = temp_dir("converted");
    let dir = tmp.path();
    convert(&tiny().join("tiny.pkl"), &dir.join("tiny.safetensors"));
    assert_same_network(&tiny().join("tiny.pkl"), &dir.join("tiny.safetensors"), &tiny().join("input.npy"));
    let k16 = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/reference/fixtures/network/shufflenetv2k16");
    convert(&k16.join("shufflenetv2k16.pkl"), &dir.join("k16.safetensors"));
    assert_same_network(&k16.join("shufflenetv2k16.pkl"), &dir.join("k16.safetensors"), &k16.join("input.npy"));
    // a converted file converts to the same tensors and metadata again (the header's key order
    // is a hash map's)
    convert(&dir.join("k16.safetensors"), &dir.join("again.safetensors"));
    let (once, twice) = (Parts::of(&dir.join("k16.safetensors")), Parts::of(&dir.join("again.safetensors")));
    assert!(once.tensors == twice.tensors && once.metadata == twice.metadata, "the second conversion differs");
    assert_eq!(SavedModel::open(&dir.join("again.safetensors")).unwrap().source(), "shufflenetv2k16.pkl");
    assert!(!dir.join("again.safetensors.partial").exists());
}

/// The converted tiny network's tensors and metadata, to be damaged one way at a time.
struct Parts {
    tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
    metadata: HashMap<String, String>,
}

impl Parts {
    fn of(path: &Path) -> Self {
        let bytes = std::fs::read(path).unwrap();
        let (_, metadata) = SafeTensors::read_metadata(&bytes).unwrap();
        let metadata = metadata.metadata().clone().unwrap();
        let file = SafeTensors::deserialize(&bytes).unwrap();
        let mut tensors: Vec<_> =
            file.iter().map(|(n, v)| (n.to_owned(), v.dtype(), v.shape().to_vec(), v.data().to_vec())).collect();
        tensors.sort_by(|a, b| a.0.cmp(&b.0));
        Self { tensors, metadata }
    }

    fn write(&self, path: &Path) {
        let views: Vec<_> = self
            .tensors
            .iter()
            .map(|(name, dtype, shape, data)| (name.as_str(), TensorView::new(*dtype, shape.clone(), data).unwrap()))
            .collect();
        safetensors::serialize_to_file(views, Some(self.metadata.clone()), path).unwrap();
    }

    fn tensor(&mut self, name: &str) -> &mut (String, Dtype, Vec<usize>, Vec<u8>) {
        self.tensors.iter_mut().find(|t| t.0 == name).unwrap()
    }
}

/// One way to damage a file.
type Damage<'a> = Box<dyn Fn(&mut Parts) + 'a>;

#[test]
fn damaged_converted_files_are_refused_with_the_file_named() {
    let tmp = temp_dir("converted-hostile");
    let dir = tmp.path();
    let good = dir.join("good.safetensors");
    convert(&tiny().join("tiny.pkl"), &good);
    let weight = "base_net.stage3.0.branch2.0.weight";
    let damages: Vec<(&str, Damage, &str)> = vec![
        ("no-format", Box::new(|p| drop(p.metadata.remove("format"))), "has no \"format\""),
        (
            "other-format",
            Box::new(|p| drop(p.metadata.insert("format".into(), "x/9".into()))),
            "is not \"pifpaf-network/1\"",
        ),
        (
            "bad-tree",
            Box::new(|p| drop(p.metadata.insert("modules".into(), "{\"\": 3".into()))),
            "malformed module tree",
        ),
        (
            "dangling-child",
            Box::new(|p| {
                let tree = p.metadata["modules"].replacen("\"children\":[", "\"children\":[\"ghost\",", 1);
                p.metadata.insert("modules".into(), tree);
            }),
            "lists a child \"ghost\"",
        ),
        ("bad-heads", Box::new(|p| drop(p.metadata.insert("heads".into(), "[{}]".into()))), "head 0: no class"),
        (
            "f16",
            Box::new(|p| {
                let t = p.tensor(weight);
                t.1 = Dtype::F16;
                t.3.truncate(t.3.len() / 2);
            }),
            "is F16, not F32",
        ),
        (
            "shape",
            Box::new(|p| p.tensor(weight).2.reverse()),
            "tensor has shape [1, 1, 16, 8], the network needs [8, 16, 1, 1]",
        ),
        ("nan", Box::new(|p| p.tensor(weight).3[..4].copy_from_slice(&f32::NAN.to_le_bytes())), "non-finite value NaN"),
        ("missing", Box::new(|p| p.tensors.retain(|t| t.0 != weight)), "missing tensor"),
    ];
    for (name, damage, needle) in damages {
        let mut parts = Parts::of(&good);
        damage(&mut parts);
        let path = dir.join(format!("{name}.safetensors"));
        parts.write(&path);
        let error = load(&path, true).unwrap_err().to_string();
        assert!(error.contains(&format!("{name}.safetensors")) && error.contains(needle), "{name}: {error}");
    }
    let bytes = std::fs::read(&good).unwrap();
    let mut huge_header = bytes.clone();
    huge_header[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    for (name, content) in
        [("truncated", &bytes[..bytes.len() - 100]), ("huge-header", &huge_header[..]), ("short", &bytes[..5])]
    {
        let path = dir.join(format!("{name}.safetensors"));
        std::fs::write(&path, content).unwrap();
        let error = load(&path, true).unwrap_err().to_string();
        assert!(error.contains(&path.display().to_string()) && error.contains("safetensors"), "{name}: {error}");
    }
}
