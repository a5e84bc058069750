//! The TCAF encoder against openpifpaf 0.13.11's `encoder.Tcaf` on frame pairs made from
//! coco-mini val images (`reference/fixtures/tcaf-encoder`, made by
//! `reference/tcaf_encoder_fixture.py`): a frame and a shifted crop of the same image with
//! hidden keypoints, a rescaled pair, people missing from one frame, keypoint-less people, and a
//! crowd with a wide pad; the same targets, NaN where openpifpaf has NaN.

use crate::common::{assert_targets, ground_truth, json_cases};

use std::path::{Path, PathBuf};

use pifpaf::encoder::{TcafEncoder, TrackedGroundTruth};
use pifpaf::headmeta::{Strides, TrackingHeads};
use pifpaf::metadata::Dataset;
use serde_json::Value;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/tcaf-encoder")
}

fn frame(annotations: &Value) -> Vec<TrackedGroundTruth> {
    let annotations = annotations.as_array().unwrap().iter();
    annotations
        .map(|a| TrackedGroundTruth { track_id: a["track_id"].as_i64().unwrap(), truth: ground_truth(a) })
        .collect()
}

#[test]
fn tcaf_targets_equal_openpifpafs() {
    let heads = TrackingHeads::new(Dataset::POSETRACK, Strides::new(16, 2).unwrap());
    let encoder = TcafEncoder::new(&heads.tcaf, &heads.cif.pose);
    let cases = json_cases(&fixtures());
    let mut kinds = std::collections::BTreeSet::new();
    let mut masked_by_valid_area = false;
    for case in &cases {
        let json: Value = serde_json::from_str(&std::fs::read_to_string(case).unwrap()).unwrap();
        kinds.insert(json["kind"].as_str().unwrap().to_owned());
        masked_by_valid_area |= json["valid_area_would_mask"].as_bool().unwrap();
        assert_eq!(json["meta"]["stride"].as_u64(), Some(8));
        assert_eq!(json["meta"]["n_fields"].as_u64(), Some(heads.tcaf.keypoints.len() as u64));
        let size = json["size"].as_array().unwrap();
        let size = (size[0].as_u64().unwrap() as usize, size[1].as_u64().unwrap() as usize);
        let expected = pifpaf::fields::read_npz(&case.with_extension("npz"), &["tcaf"]).unwrap();
        let ours = encoder.encode(&frame(&json["current"]), &frame(&json["previous"]), size);
        let name = case.display().to_string();
        let encoded = assert_targets(&ours, &expected[0], &name);
        println!("{name}: {encoded} cells encoded, equal to openpifpaf's");
    }
    assert_eq!(kinds.into_iter().collect::<Vec<_>>(), ["crowd", "missing", "nokps", "rescaled", "shifted"]);
    assert!(masked_by_valid_area, "a case must tell valid-area masking apart");
}
