//! `pifpaf encode` against openpifpaf 0.13.11's encoders on coco-mini val images, with and
//! without `--long-edge` (`reference/fixtures/encoder`, made by `reference/encoder_fixture.py`),
//! and its errors on bad input.

use crate::common::{pifpaf, shared, temp_dir};

use std::path::{Path, PathBuf};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/encoder")
}

fn annotations() -> PathBuf {
    shared().join("data/coco-mini/annotations/person_keypoints_val2017.json")
}

fn encode(annotations: &Path, image_id: &str, long_edge: Option<u64>, out: &Path) -> std::process::Output {
    let images = shared().join("data/coco-mini/val2017");
    let mut args = vec![
        "encode".to_owned(),
        "--annotations".to_owned(),
        annotations.display().to_string(),
        "--image-dir".to_owned(),
        images.display().to_string(),
        "--image-id".to_owned(),
        image_id.to_owned(),
        "--output".to_owned(),
        out.display().to_string(),
    ];
    if let Some(edge) = long_edge {
        args.extend(["--long-edge".to_owned(), edge.to_string()]);
    }
    args.push("--dense-connections".to_owned());
    pifpaf(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

#[test]
fn encode_writes_openpifpafs_targets() {
    let out_dir = temp_dir("encode");
    let out = out_dir.path();
    let mut cases = 0;
    for entry in std::fs::read_dir(fixtures()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "json") {
            continue;
        }
        let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let target = out.join(path.with_extension("npz").file_name().unwrap());
        let output = encode(&annotations(), &meta["image_id"].to_string(), meta["long_edge"].as_u64(), &target);
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        let names = ["cif", "caf", "caf25"];
        let ours = pifpaf::fields::read_npz(&target, &names).unwrap();
        let expected = pifpaf::fields::read_npz(&path.with_extension("npz"), &names).unwrap();
        for (a, b) in ours.iter().zip(&expected) {
            assert_eq!(a.dim(), b.dim(), "{}", path.display());
            let same = a.iter().zip(b).all(|(x, y)| (x.is_nan() && y.is_nan()) || (x - y).abs() <= 1e-5);
            assert!(same, "{}", path.display());
        }
        cases += 1;
    }
    assert!(cases >= 10, "{cases} fixture cases");
}

#[test]
fn bad_annotations_are_one_line_errors() {
    let out_dir = temp_dir("encode-bad");
    let out = out_dir.path();
    let target = out.join("t.npz");
    let error = |output: std::process::Output| {
        assert!(!output.status.success());
        let text = String::from_utf8_lossy(&output.stderr).trim().to_owned();
        assert_eq!(text.lines().count(), 1, "{text}");
        text
    };
    let text = error(encode(&annotations(), "424242", None, &target));
    assert!(text.contains("no image 424242"), "{text}");
    let broken = out.join("broken.json");
    std::fs::write(&broken, "{\"images\": [").unwrap();
    let text = error(encode(&broken, "139", None, &target));
    assert!(text.contains("broken.json") && text.contains("malformed JSON"), "{text}");
    let short = out.join("short.json");
    let document = r#"{"images": [{"id": 139, "file_name": "000000000139.jpg"}],
        "annotations": [{"id": 7, "image_id": 139, "category_id": 1, "keypoints": [1, 2, 2], "bbox": [0, 0, 1, 1]}]}"#;
    std::fs::write(&short, document).unwrap();
    let text = error(encode(&short, "139", None, &target));
    assert!(text.contains("annotation 7") && text.contains("3 keypoint values"), "{text}");
    assert!(!target.exists());
}
