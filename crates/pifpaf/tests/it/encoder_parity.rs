//! The CIF and CAF encoders against openpifpaf 0.13.11's on coco-mini val images
//! (`reference/fixtures/encoder`, made by `reference/encoder_fixture.py`): images with a crowd,
//! with self-hidden keypoints, and plain ones, with and without a rescale; the same targets
//! (CIF, CAF and the dense CAF), NaN where openpifpaf has NaN.

use crate::common::{assert_targets, ground_truth, json_cases};

use std::path::{Path, PathBuf};

use pifpaf::encoder::{CafEncoder, CifEncoder, GroundTruth};
use pifpaf::headmeta::{PoseHeads, Strides};
use pifpaf::metadata::Dataset;
use serde_json::Value;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/encoder")
}

fn annotations(json: &Value) -> Vec<GroundTruth> {
    json["annotations"].as_array().unwrap().iter().map(ground_truth).collect()
}

#[test]
fn cif_and_caf_targets_equal_openpifpafs() {
    let heads = PoseHeads::new(Dataset::COCOKP, Strides::new(16, 2).unwrap(), false).unwrap();
    let cif = CifEncoder::new(&heads.cif);
    let caf = CafEncoder::new(&heads.caf, &heads.cif.pose);
    let dense = PoseHeads::new(Dataset::COCOKP, Strides::new(16, 2).unwrap(), true).unwrap().dense.unwrap();
    let dense = CafEncoder::dense(&dense, &heads.caf, &heads.cif.pose);
    let cases = json_cases(&fixtures());
    let mut kinds = std::collections::BTreeSet::new();
    for case in &cases {
        let json: Value = serde_json::from_str(&std::fs::read_to_string(case).unwrap()).unwrap();
        kinds.insert(json["kind"].as_str().unwrap().to_owned());
        let size = json["size"].as_array().unwrap();
        let size = (size[0].as_u64().unwrap() as usize, size[1].as_u64().unwrap() as usize);
        let valid_area: Vec<f64> = json["valid_area"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let valid_area = Some(valid_area.try_into().unwrap());
        let annotations = annotations(&json);
        let expected = pifpaf::fields::read_npz(&case.with_extension("npz"), &["cif", "caf", "caf25"]).unwrap();
        let name = case.display();
        assert_targets(&cif.encode(&annotations, size, valid_area), &expected[0], &format!("{name} cif"));
        assert_targets(&caf.encode(&annotations, size, valid_area), &expected[1], &format!("{name} caf"));
        assert_targets(&dense.encode(&annotations, size, valid_area), &expected[2], &format!("{name} caf25"));
    }
    assert_eq!(kinds.into_iter().collect::<Vec<_>>(), ["crowd", "plain", "selfhidden"]);
}
