//! Round trip: the coco-mini val ground truth encoded by our encoders, turned into the decoder's
//! input as `../shared/reference/decoder_fixture.py` does ("oracle" fields), decoded by our
//! decoder and scored: the AP of openpifpaf's own round trip (`fixtures/decoder/val-clean`'s
//! summary) within 0.005.

use std::path::{Path, PathBuf};

use ndarray::{Array4, s};
use pifpaf::dataset::coco::CocoKeypoints;
use pifpaf::decoder::{CifCaf, CifCafConfig};
use pifpaf::encoder::{CafEncoder, CifEncoder, GroundTruth};
use pifpaf::eval::{KeypointEvalParams, evaluate_keypoints};
use pifpaf::headmeta::{PoseHeads, Strides};
use pifpaf::metadata::Dataset;
use pifpaf::preprocess::{InverseTransform, Preprocess};

fn shared() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
}

/// Targets `(n, components, h, w)` in the encoder layout to the decoder's: `[b, c, x, y, s]`
/// for the CIF, `[b, c, x1, y1, x2, y2, s1, s2]` for the CAF, regressions made absolute, NaN as
/// zero, cells of zero confidence zero.
fn oracle(targets: &Array4<f32>, n_vectors: usize) -> Array4<f32> {
    let (n, _, h, w) = targets.dim();
    let n_components = 2 + 3 * n_vectors;
    let mut fields = Array4::zeros((n, n_components, h, w));
    let (bmin, scale) = (1 + 2 * n_vectors, 1 + 3 * n_vectors);
    for ((f, k, j, i), out) in fields.indexed_iter_mut() {
        let source = match k {
            0 => bmin,
            1 => 0,
            k if k < 2 + 2 * n_vectors => k - 1,
            k => scale + (k - 2 - 2 * n_vectors),
        };
        let value = targets[[f, source, j, i]];
        let value = if value.is_nan() { 0.0 } else { value };
        let index = match k {
            k if (2..2 + 2 * n_vectors).contains(&k) && k % 2 == 0 => i as f32,
            k if (2..2 + 2 * n_vectors).contains(&k) => j as f32,
            _ => 0.0,
        };
        *out = value + index;
    }
    for f in 0..n {
        for j in 0..h {
            for i in 0..w {
                if fields[[f, 1, j, i]] <= 0.0 {
                    fields.slice_mut(s![f, .., j, i]).fill(0.0);
                }
            }
        }
    }
    fields
}

#[test]
fn encoded_ground_truth_decodes_to_openpifpafs_ap() {
    let gt = shared().join("data/coco-mini/annotations/person_keypoints_val2017.json");
    let heads = PoseHeads::new(Dataset::COCOKP, Strides::new(16, 2).unwrap(), false).unwrap();
    let coco = CocoKeypoints::open(&gt, 1, heads.cif.keypoints.len()).unwrap();
    let (cif, caf) = (CifEncoder::new(&heads.cif), CafEncoder::new(&heads.caf, &heads.cif.pose));
    let decoder = CifCaf::new(&heads.cif, &[&heads.caf], CifCafConfig::default()).unwrap();
    let preprocess = Preprocess::predictor(None, 1).unwrap();
    let mut image_ids: Vec<u64> =
        coco.images().iter().map(|i| i.id).filter(|&id| !coco.ground_truth(id).is_empty()).collect();
    image_ids.sort();
    let mut results = Vec::new();
    for &id in &image_ids {
        let entry = coco.image(id).unwrap();
        let size = (entry.width, entry.height);
        let geometry = preprocess.geometry(size).unwrap();
        let annotations: Vec<GroundTruth> = coco.ground_truth(id).iter().map(|a| a.transformed(&geometry)).collect();
        let padded = (geometry.padded.0 as usize, geometry.padded.1 as usize);
        let valid_area = Some(geometry.valid_area(size));
        let cif_fields = oracle(&cif.encode(&annotations, padded, valid_area), 1);
        let caf_fields = oracle(&caf.encode(&annotations, padded, valid_area), 2);
        let poses = decoder.decode(cif_fields.view(), &[caf_fields.view()]).unwrap();
        let inverse = InverseTransform { offset: geometry.shift.map(|s| -(s as f32)), scale: [1.0; 2] };
        results.extend(poses.iter().map(|p| inverse.apply(p).to_coco_result(id)));
    }
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(shared().join("reference/fixtures/decoder/val-clean/summary.json")).unwrap(),
    )
    .unwrap();
    let reference = summary["coco_stats"][0].as_f64().unwrap();
    let params = KeypointEvalParams { image_ids: Some(image_ids.clone()), ..KeypointEvalParams::default() };
    let ap = evaluate_keypoints(&gt, &results, &params).unwrap().stats[0];
    eprintln!(
        "round trip over {} images: {} poses, AP {ap:.4}, openpifpaf {reference:.4}",
        image_ids.len(),
        results.len()
    );
    assert!((ap - reference).abs() <= 0.005, "AP {ap} vs openpifpaf's {reference}");
}
