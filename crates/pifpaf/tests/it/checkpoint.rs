//! Reading openpifpaf checkpoints without running pickle code, against what torch.load and
//! openpifpaf see in the same files (`reference/fixtures/checkpoints/*.json`, made by
//! `reference/checkpoint_fixture.py`); and hostile files.

use std::io::Write;
use std::path::{Path, PathBuf};

use pifpaf::checkpoint::pickle::{Pickle, Value};
use pifpaf::checkpoint::{Checkpoint, DType};

fn shared() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
}

fn reference(name: &str) -> serde_json::Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/checkpoints").join(name);
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn check(checkpoint_path: &Path, reference: &serde_json::Value) {
    let mut checkpoint = Checkpoint::open(checkpoint_path).unwrap();
    let expected = reference["tensors"].as_array().unwrap();
    let names: Vec<&str> = checkpoint.tensors().iter().map(|(n, _)| n.as_str()).collect();
    let expected_names: Vec<&str> = expected.iter().map(|t| t["name"].as_str().unwrap()).collect();
    assert_eq!(names, expected_names, "state_dict order");
    for t in expected {
        let name = t["name"].as_str().unwrap();
        let info = &checkpoint.tensors().iter().find(|(n, _)| n == name).unwrap().1;
        let shape: Vec<usize> = t["shape"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect();
        assert_eq!(info.shape, shape, "{name}");
        match t["dtype"].as_str().unwrap() {
            "float32" => {
                assert_eq!(info.dtype, DType::F32, "{name}");
                let values = checkpoint.read_f32(name).unwrap();
                let sum: f64 = values.iter().map(|&v| f64::from(v)).sum();
                let expected_sum = t["sum"].as_f64().unwrap();
                assert!(
                    (sum - expected_sum).abs() <= 1e-6 * (1.0 + expected_sum.abs()),
                    "{name}: {sum} vs {expected_sum}"
                );
                for (v, e) in values.iter().zip(t["first"].as_array().unwrap()) {
                    assert_eq!(f64::from(*v), e.as_f64().unwrap(), "{name}");
                }
            }
            "int64" => assert_eq!(info.dtype, DType::I64, "{name}"),
            other => panic!("{name}: dtype {other}"),
        }
    }
    let metas = checkpoint.head_metas().unwrap();
    let expected = reference["head_metas"].as_array().unwrap();
    assert_eq!(metas.len(), expected.len());
    for (ours, theirs) in metas.iter().zip(expected) {
        for (key, value) in theirs.as_object().unwrap() {
            if key == "derived" {
                continue; // properties, not pickled
            }
            assert_eq!(&ours[key], value, "{} {key}", theirs["name"]);
        }
    }
    // BatchNorm epsilon as stored (openpifpaf uses 1e-3, not torch's default)
    let (first_bn, _) = checkpoint.tensors().iter().find(|(n, _)| n.ends_with(".running_var")).unwrap();
    let bn = checkpoint.module(first_bn.trim_end_matches(".running_var")).unwrap();
    assert_eq!(checkpoint.class_of(bn), Some(("torch.nn.modules.batchnorm", "BatchNorm2d")));
    let eps = checkpoint.attribute(bn, "eps").unwrap();
    assert_eq!(Value::Float(reference["batchnorm_eps"][0].as_f64().unwrap()), eps);
}

#[test]
fn reads_the_published_format() {
    let dir = shared().join("reference/fixtures/network");
    check(&dir.join("shufflenetv2k16/shufflenetv2k16.pkl"), &reference("shufflenetv2k16.json"));
    check(&dir.join("tshufflenetv2k16/tshufflenetv2k16.pkl"), &reference("tshufflenetv2k16.json"));
}

/// A fresh temporary directory for one test, removed when the guard drops.
fn temp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("pifpaf-checkpoint-{name}-")).tempdir().unwrap()
}

fn zip_with(dir: &Path, name: &str, entries: &[(&str, &[u8])]) -> PathBuf {
    let path = dir.join(name);
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    for (entry, bytes) in entries {
        zip.start_file(*entry, zip::write::SimpleFileOptions::default()).unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap();
    path
}

#[test]
fn reduce_payloads_are_data_not_calls() {
    let tmp = temp_dir("reduce");
    // pickle.dumps of an object whose __reduce__ is (os.system, ('touch PWNED',)), protocol 2
    let marker = tmp.path().join("PWNED");
    let command = format!("touch {}", marker.display());
    let mut payload = b"\x80\x02cposix\nsystem\nq\x00X".to_vec();
    payload.extend_from_slice(&(command.len() as u32).to_le_bytes());
    payload.extend_from_slice(command.as_bytes());
    payload.extend_from_slice(b"q\x01\x85q\x02Rq\x03.");
    let pickle = Pickle::parse(&payload).unwrap();
    assert!(matches!(pickle.node(pickle.root()), Some(pifpaf::checkpoint::pickle::Node::Object { .. })));
    assert!(!marker.exists(), "nothing ran");
    // inside a checkpoint it is not a model
    let path = zip_with(tmp.path(), "reduce.pkl", &[("reduce/data.pkl", &payload)]);
    let err = Checkpoint::open(&path).err().unwrap().to_string();
    assert!(err.contains("reduce.pkl") && err.contains("no 'model'"), "{err}");
    assert!(!marker.exists());
}

#[test]
fn hostile_checkpoints_are_clear_errors() {
    let tmp = temp_dir("hostile");
    let good = std::fs::read(shared().join("reference/fixtures/network/shufflenetv2k16/shufflenetv2k16.pkl")).unwrap();
    let truncated = tmp.path().join("truncated.pkl");
    std::fs::write(&truncated, &good[..good.len() / 2]).unwrap();
    let text = tmp.path().join("text.pkl");
    std::fs::write(&text, b"not a checkpoint").unwrap();
    let no_pickle = zip_with(tmp.path(), "no-pickle.pkl", &[("x/version", b"3")]);
    let bad_opcode = zip_with(tmp.path(), "bad-opcode.pkl", &[("x/data.pkl", b"\x80\x02\xff.")]);
    let short = zip_with(tmp.path(), "short.pkl", &[("x/data.pkl", b"\x80\x02X\xff\xff\xff\x7fabc")]);
    let marks = zip_with(tmp.path(), "marks.pkl", &[("x/data.pkl", &[b'('; 20_000])]);
    let dangling = zip_with(tmp.path(), "dangling.pkl", &[("x/data.pkl", b"\x80\x02j\xff\xff\xff\xff.")]);
    for (path, needle) in [
        (&truncated, "zip"),
        (&text, "zip"),
        (&no_pickle, "no data.pkl"),
        (&bad_opcode, "unsupported opcode 0xff"),
        (&short, "truncated"),
        (&marks, "nested too deep"),
        (&dangling, "memo 4294967295 is empty"),
    ] {
        let err = Checkpoint::open(path).err().unwrap().to_string();
        let name = path.file_name().unwrap().to_string_lossy();
        assert!(err.contains(&*name) && err.contains(needle), "{name}: {err}");
    }
    assert!(Checkpoint::open(&tmp.path().join("missing.pkl")).is_err());
}

#[test]
fn a_short_storage_is_an_error_naming_it() {
    let tmp = temp_dir("short-storage");
    let good = std::fs::read(shared().join("reference/fixtures/network/shufflenetv2k16/shufflenetv2k16.pkl")).unwrap();
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(good)).unwrap();
    let path = tmp.path().join("short-storage.pkl");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    for i in 0..archive.len() {
        let mut entry = archive.by_index(i).unwrap();
        let name = entry.name().unwrap().into_owned();
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(&mut entry, &mut bytes).unwrap();
        if name.ends_with("/data/0") {
            bytes.truncate(bytes.len() / 2);
        }
        zip.start_file(name, zip::write::SimpleFileOptions::default()).unwrap();
        zip.write_all(&bytes).unwrap();
    }
    zip.finish().unwrap();
    let mut checkpoint = Checkpoint::open(&path).unwrap();
    let name = checkpoint.tensors().iter().find(|(_, t)| t.storage == "0").unwrap().0.clone();
    let err = checkpoint.read_f32(&name).unwrap_err().to_string();
    assert!(err.contains("short-storage.pkl") && err.contains("data/0 holds"), "{err}");
    assert!(checkpoint.read_f32("no.such.tensor").unwrap_err().to_string().contains("no tensor no.such.tensor"));
}

#[test]
fn a_pickle_bomb_is_not_inflated() {
    let tmp = temp_dir("bomb");
    // 65 MiB of zeros deflate to some 64 KiB
    let path = tmp.path().join("bomb.pkl");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    zip.start_file("bomb/data.pkl", options).unwrap();
    let zeros = vec![0u8; 1 << 20];
    for _ in 0..65 {
        zip.write_all(&zeros).unwrap();
    }
    zip.finish().unwrap();
    assert!(std::fs::metadata(&path).unwrap().len() < 1 << 20);
    let err = Checkpoint::open(&path).err().unwrap().to_string();
    assert!(err.contains("bomb.pkl") && err.contains("larger than"), "{err}");
}

#[test]
fn corrupted_pickles_never_panic() {
    let good = std::fs::read(shared().join("reference/fixtures/network/shufflenetv2k16/shufflenetv2k16.pkl")).unwrap();
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(good)).unwrap();
    let mut pickle = Vec::new();
    std::io::Read::read_to_end(&mut archive.by_name("shufflenetv2k16/data.pkl").unwrap(), &mut pickle).unwrap();
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    for _ in 0..300 {
        let mut corrupted = pickle.clone();
        for _ in 0..3 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let at = (state % corrupted.len() as u64) as usize;
            corrupted[at] = (state >> 40) as u8;
        }
        let _ = Pickle::parse(&corrupted); // an error or a graph, never a panic
    }
}
