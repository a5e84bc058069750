//! The training loss against openpifpaf 0.13.11's `MultiHeadLoss` on the fixtures of
//! `reference/fixtures/loss/` (made by `reference/loss_fixture.py`): the six head losses, their
//! total and the gradients with respect to the predictions, for fixed predictions and the
//! encoder fixtures' targets.

use std::path::{Path, PathBuf};

use burn::tensor::{Tensor, TensorData};
use ndarray::{Array5, Axis, s};
use ndarray_npy::NpzReader;
use pifpaf::headmeta::{FieldLayout, HeadMeta, PoseHeads, Strides};
use pifpaf::metadata::Dataset;
use pifpaf_nn::loss::{CompositeLoss, HeadTargets, LossConfig, MultiHeadLoss};
use serde_json::Value;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures")
}

/// The fixture's predictions: for flat index i, `u = ((i * 1103515245 + 12345) mod 2^31) / 2^31`
/// mapped into the component's range.
fn predictions(shape: [usize; 5], ranges: &[(f64, f64)]) -> Vec<f32> {
    let plane = shape[3] * shape[4];
    (0..shape.iter().product::<usize>() as u64)
        .map(|i| {
            let u = ((i * 1_103_515_245 + 12_345) % (1 << 31)) as f64 / (1u64 << 31) as f64;
            let (lo, hi) = ranges[(i as usize / plane) % shape[2]];
            (lo + u * (hi - lo)) as f32
        })
        .collect()
}

const CIF_RANGES: [(f64, f64); 5] = [(-4.0, 4.0), (-20.0, 6.0), (-3.0, 3.0), (-3.0, 3.0), (-2.0, 4.0)];
const CAF_RANGES: [(f64, f64); 8] =
    [(-4.0, 4.0), (-20.0, 6.0), (-3.0, 3.0), (-3.0, 3.0), (-3.0, 3.0), (-3.0, 3.0), (-2.0, 4.0), (-2.0, 4.0)];

fn targets(sources: &[Value], head: &str, crop: [usize; 2]) -> Array5<f32> {
    let views: Vec<_> = sources
        .iter()
        .map(|name| {
            let path = fixtures().join("encoder").join(format!("{}.npz", name.as_str().unwrap()));
            let mut npz = NpzReader::new(std::fs::File::open(&path).unwrap()).unwrap();
            let t: ndarray::Array4<f32> = npz.by_name(head).unwrap();
            t.slice(s![.., .., ..crop[0], ..crop[1]]).to_owned()
        })
        .collect();
    ndarray::stack(Axis(0), &views.iter().map(|v| v.view()).collect::<Vec<_>>()).unwrap()
}

fn weights(value: &Value) -> Option<Vec<f32>> {
    value.as_array().map(|w| w.iter().map(|v| v.as_f64().unwrap() as f32).collect())
}

fn close(ours: f64, theirs: f64, scale: f64, rel: f64) -> bool {
    (ours - theirs).abs() <= rel * scale.abs().max(1e-6)
}

#[test]
fn losses_and_gradients_equal_openpifpafs() {
    let dir = fixtures().join("loss");
    let mut cases: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    cases.sort();
    assert_eq!(cases.len(), 3, "{}", dir.display());
    let heads = PoseHeads::new(Dataset::COCOKP, Strides::new(16, 2).unwrap(), false).unwrap();
    let metas = [HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf)];
    let device = crate::device();
    for case in cases {
        let fixture: Value = serde_json::from_slice(&std::fs::read(&case).unwrap()).unwrap();
        let crop = [fixture["crop"][0].as_u64().unwrap() as usize, fixture["crop"][1].as_u64().unwrap() as usize];
        let sources = fixture["sources"].as_array().unwrap();
        let losses = vec![
            CompositeLoss::new(&metas[0], weights(&fixture["cif_weights"])).unwrap(),
            CompositeLoss::new(&metas[1], weights(&fixture["caf_weights"])).unwrap(),
        ];
        let loss = MultiHeadLoss::new(LossConfig::default(), losses, None).unwrap();

        let mut inputs = Vec::new();
        let mut head_targets = Vec::new();
        for (name, meta, ranges) in [("cif", &metas[0], &CIF_RANGES[..]), ("caf", &metas[1], &CAF_RANGES[..])] {
            let layout: FieldLayout = meta.layout();
            let shape = [sources.len(), layout.n_fields, layout.n_components(), crop[0], crop[1]];
            let x = Tensor::<5>::from_data(TensorData::new(predictions(shape, ranges), shape), &device)
                .autodiff()
                .require_grad();
            inputs.push(x);
            head_targets.push(Some(HeadTargets::new(layout, targets(sources, name, crop).view(), &device).unwrap()));
        }
        let out = loss.forward(inputs.iter().cloned().map(Some).collect(), &head_targets).unwrap();

        for (name, ours) in loss.names().iter().zip(&out.values) {
            let ours = &ours.unwrap();
            let theirs = fixture["losses"][name].as_f64().unwrap();
            assert!(close(*ours, theirs, theirs, 1e-4), "{}: {name}: {ours} vs {theirs}", case.display());
        }
        let total = f64::from(out.total.clone().into_scalar::<f32>());
        let theirs = fixture["total"].as_f64().unwrap();
        assert!(close(total, theirs, theirs, 1e-4), "{}: total {total} vs {theirs}", case.display());
        assert!(close(out.total_value, theirs, theirs, 1e-4), "{}: {} vs {theirs}", case.display(), out.total_value);

        let grads = out.total.backward();
        for (x, name) in inputs.iter().zip(["cif", "caf"]) {
            let grad = x.grad(&grads).unwrap();
            let [b, f, c, h, w] = grad.dims();
            let values: Vec<f32> = grad.into_data().try_into_vec().unwrap();
            let g = Array5::from_shape_vec((b, f, c, h, w), values).unwrap();
            for fi in 0..f {
                for ci in 0..c {
                    let plane = g.slice(s![.., fi, ci, .., ..]);
                    let sum: f64 = plane.iter().map(|&v| f64::from(v)).sum();
                    let abs: f64 = plane.iter().map(|&v| f64::from(v).abs()).sum();
                    let ref_sum = fixture[format!("grad_{name}_sum")][fi][ci].as_f64().unwrap();
                    let ref_abs = fixture[format!("grad_{name}_abs")][fi][ci].as_f64().unwrap();
                    assert!(
                        close(abs, ref_abs, ref_abs, 1e-3) && close(sum, ref_sum, ref_abs, 1e-3),
                        "{}: d/d {name}[{fi}][{ci}]: sum {sum} vs {ref_sum}, abs {abs} vs {ref_abs}",
                        case.display()
                    );
                }
            }
        }
    }
}
