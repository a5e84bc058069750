//! Networks from scratch and training steps: a new network saves and loads as it was, a few
//! optimizer steps on one batch of real targets lower the loss, the parameter average follows
//! its formula, and the saved (averaged) network loads for inference.

use std::path::Path;

use burn::tensor::{Device, Tensor, TensorData};
use ndarray::{Array4, Axis};
use ndarray_npy::NpzReader;
use pifpaf::decoder::CifCafConfig;
use pifpaf::headmeta::{HeadMeta, PoseHeads, Strides, TrackingHeads};
use pifpaf::metadata::Dataset;
use pifpaf::tracking::TrackingConfig;
use pifpaf_nn::loss::{CompositeLoss, HeadTargets, LossConfig, MultiHeadLoss};
use pifpaf_nn::tracking::FeatureCache;
use pifpaf_nn::train::{Ema, LrSchedule, TrainConfig, Trainer};
use pifpaf_nn::{Error, Head, HeadKind, LoadOptions, Network, factory};

fn heads() -> Vec<HeadMeta> {
    let heads = PoseHeads::new(Dataset::COCOKP, Strides::new(16, 2).unwrap(), false).unwrap();
    vec![HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf)]
}

/// A fresh temporary directory for one test, removed when the guard drops.
fn temp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("pifpaf-nn-{name}-")).tempdir().unwrap()
}

/// A deterministic input image, `[1, 3, h, w]`.
fn input(h: usize, w: usize, device: &Device) -> Tensor<4> {
    let values: Vec<f32> = (0..3 * h * w).map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0).collect();
    Tensor::from_data(TensorData::new(values, [1, 3, h, w]), device)
}

fn max_diff(a: Tensor<5>, b: Tensor<5>) -> f32 {
    (a - b).abs().max().into_scalar()
}

#[test]
fn a_network_from_scratch_saves_and_loads_as_it_was() {
    let tmp = temp("scratch");
    let dir = tmp.path();
    let path = dir.join("new.safetensors");
    let device = crate::device();
    let saved = factory::from_scratch("shufflenetv2k-mini", &heads(), 7, &path).unwrap();
    let network = Network::from_saved(saved, &device, LoadOptions { fold_batchnorm: false }).unwrap();
    network.to_saved(&network.shell, &path).unwrap().save_safetensors(&path).unwrap();
    let loaded = Network::from_checkpoint(&path, &device, LoadOptions::default()).unwrap();
    assert_eq!(loaded.heads, heads());
    let x = input(65, 97, &device);
    for (a, b) in network.shell.forward(x.clone()).into_iter().zip(loaded.shell.forward(x)) {
        assert_eq!(a.dims(), b.dims());
        assert!(max_diff(a, b) < 1e-4);
    }
    assert!(factory::from_scratch("vgg16", &heads(), 0, &path).is_err());
}

/// Each decoder finds its heads in the network, or names the one it lacks as a matchable error.
#[test]
fn a_decoder_names_the_head_the_network_lacks() {
    let tmp = temp("missing-head");
    let dir = tmp.path();
    let path = dir.join("new.safetensors");
    let device = crate::device();
    let load = |heads: &[HeadMeta]| {
        let saved = factory::from_scratch("shufflenetv2k-mini", heads, 0, &path).unwrap();
        Network::from_saved(saved, &device, LoadOptions::default()).unwrap()
    };
    let missing = |result: Result<_, Error>| match result {
        Err(Error::MissingHead { kind }) => Some(kind),
        Err(other) => panic!("{other}"),
        Ok(_) => None,
    };
    let pose = load(&heads());
    assert_eq!(missing(pose.decoder(CifCafConfig::default(), false).map(drop)), None);
    assert_eq!(missing(pose.decoder(CifCafConfig::default(), true).map(drop)), Some(HeadKind::DenseCaf));
    assert_eq!(missing(pose.tracker(TrackingConfig::default()).map(drop)), Some(HeadKind::Tcaf));
    let error = pose.tracker(TrackingConfig::default()).map(drop).unwrap_err().to_string();
    assert_eq!(error, "checkpoint heads: no TCAF head after the CAF head: this is not a tracking network");
    let cif_only = load(&heads()[..1]);
    assert_eq!(missing(cif_only.decoder(CifCafConfig::default(), false).map(drop)), Some(HeadKind::Caf));
}

/// The targets of the encoder fixture `139-321` (`[1, fields, components, 29, 41]`).
fn fixture_targets(device: &Device) -> Vec<Option<HeadTargets>> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/encoder/139-321.npz");
    let mut npz = NpzReader::new(std::fs::File::open(path).unwrap()).unwrap();
    heads()
        .iter()
        .zip(["cif", "caf"])
        .map(|(meta, name)| {
            let t: Array4<f32> = npz.by_name(name).unwrap();
            Some(HeadTargets::new(meta.layout(), t.insert_axis(Axis(0)).view(), device).unwrap())
        })
        .collect()
}

/// Head outputs far out in their tails — background logits whose sigmoid underflows, raw scales
/// whose softplus underflows (the imputed target scales of cells without one), saturated spreads
/// — have finite losses and finite gradients, on every device: a GPU's `pow(0, 0)` and
/// `ln(1 + e^x)` would put a NaN in a masked-out branch, and `0 · NaN` in the gradient.
#[test]
fn outputs_in_their_tails_have_finite_losses_and_gradients() {
    let device = crate::device().autodiff();
    let targets = fixture_targets(&device);
    let losses = heads().iter().map(|m| CompositeLoss::new(m, None).unwrap()).collect();
    let loss = MultiHeadLoss::new(LossConfig::default(), losses, None).unwrap();
    let outputs: Vec<Tensor<5>> = heads()
        .iter()
        .zip(&targets)
        .map(|(meta, t)| {
            let layout = meta.layout();
            let [b, f, h, w] = t.as_ref().unwrap().field_shape();
            let c = layout.n_components();
            let values: Vec<f32> = (0..b * f * c * h * w)
                .map(|i| {
                    let component = i / (h * w) % c;
                    match component {
                        _ if component == layout.confidence(0) => -200.0,
                        _ if component == layout.spread() => 40.0,
                        _ if component >= layout.scale(0) => -30.0,
                        _ => 0.5,
                    }
                })
                .collect();
            Tensor::<5>::from_data(TensorData::new(values, [b, f, c, h, w]), &device).require_grad()
        })
        .collect();
    let l = loss.forward(outputs.iter().cloned().map(Some).collect(), &targets).unwrap();
    assert!(l.total_value.is_finite(), "{}", l.total_value);
    let grads = l.total.backward();
    for (i, output) in outputs.iter().enumerate() {
        let grad = output.grad(&grads).unwrap().into_data().try_into_vec::<f32>().unwrap();
        let bad = grad.iter().filter(|g| !g.is_finite()).count();
        assert_eq!(bad, 0, "head {i}: {bad} of {} gradients are not finite", grad.len());
    }
}

#[test]
fn training_steps_lower_the_loss_and_the_average_saves() {
    let tmp = temp("steps");
    let dir = tmp.path();
    let path = dir.join("trained.safetensors");
    let device = crate::device().autodiff();
    let saved = factory::from_scratch("shufflenetv2k-mini", &heads(), 1, &path).unwrap();
    let network = Network::from_saved(saved, &device, LoadOptions { fold_batchnorm: false }).unwrap();
    let losses = heads().iter().map(|m| CompositeLoss::new(m, None).unwrap()).collect();
    let loss = MultiHeadLoss::new(LossConfig::default(), losses, None).unwrap();
    let schedule = LrSchedule { lr: 0.02, warm_up_epochs: 0.0, warm_up_start_epoch: -1.0, ..Default::default() };
    let config = TrainConfig { schedule, ..Default::default() };
    let mut trainer = Trainer::new(network, loss, config, 10).unwrap();
    let targets = fixture_targets(&crate::device());
    let x = input(225, 321, &crate::device());
    let reports: Vec<_> = (0..6).map(|_| trainer.train_step(x.clone(), &targets).unwrap()).collect();
    let first = reports[0].loss;
    let last = reports[5].loss;
    assert!(reports.iter().all(|r| r.loss.is_finite() && (r.lr - 0.02).abs() < 1e-12));
    assert!(last < first, "{:?}", reports.iter().map(|r| r.loss).collect::<Vec<_>>());

    let averaged = trainer.val_step(x.clone(), &targets).unwrap().loss;
    assert!(averaged.is_finite());
    trainer.save(&path).unwrap();
    let loaded = Network::from_checkpoint(&path, &crate::device(), LoadOptions::default()).unwrap();
    assert_eq!(loaded.shell.forward(x).len(), 2);
}

#[test]
fn trainers_refuse_networks_without_autodiff() {
    let tmp = temp("refuse");
    let path = tmp.path().join("x.safetensors");
    let saved = factory::from_scratch("shufflenetv2k-mini", &heads(), 0, &path).unwrap();
    let network = Network::from_saved(saved, &crate::device(), LoadOptions { fold_batchnorm: false }).unwrap();
    let losses = heads().iter().map(|m| CompositeLoss::new(m, None).unwrap()).collect();
    let loss = MultiHeadLoss::new(LossConfig::default(), losses, None).unwrap();
    assert!(Trainer::new(network, loss, TrainConfig::default(), 1).is_err());
}

/// The first bias of the CIF head's convolution.
fn head_bias(network: &pifpaf_nn::Shell) -> f32 {
    let bias = network.head_nets()[0].field().conv.conv.as_ref().unwrap().bias.as_ref().unwrap().val();
    bias.narrow(0, 0, 1).into_scalar()
}

#[test]
fn the_average_moves_by_its_decay() {
    let tmp = temp("ema");
    let path = tmp.path().join("x.safetensors");
    let device = crate::device().autodiff();
    let build = |seed| {
        let saved = factory::from_scratch("shufflenetv2k-mini", &heads(), seed, &path).unwrap();
        Network::from_saved(saved, &device, LoadOptions { fold_batchnorm: false }).unwrap()
    };
    // the same architecture loads with the same parameter ids, whatever the weights
    let (a, b) = (build(1), build(2));
    let mut ema = Ema::new(&a.shell, 0.25);
    ema.update(&b.shell);
    let averaged = ema.apply(a.shell.clone());
    let expected = 0.75 * head_bias(&a.shell) + 0.25 * head_bias(&b.shell);
    assert!((head_bias(&averaged) - expected).abs() < 1e-6);
    assert!((head_bias(&a.shell) - head_bias(&b.shell)).abs() > 1e-4);
}

/// The CIF head's first bias and the sum of its convolution's weights, of head `i`.
fn head_params(network: &pifpaf_nn::Shell, i: usize) -> (f32, f32) {
    let conv = network.head_nets()[i].field().conv.conv.as_ref().unwrap();
    let bias = conv.bias.as_ref().unwrap().val().narrow(0, 0, 1).into_scalar();
    // (as a reduction along one axis: burn's whole-tensor sum crashes lavapipe's compiler)
    (bias, conv.weight.val().flatten::<1>(0, 3).sum_dim(0).into_scalar())
}

fn close(a: (f32, f32), b: (f32, f32)) -> bool {
    (a.0 - b.0).abs() <= 1e-5 * a.0.abs().max(1.0) && (a.1 - b.1).abs() <= 1e-4 * a.1.abs().max(1.0)
}

/// A trainer of plain SGD (no momentum, no average) over `heads` with `schedule`.
fn sgd(heads: &[HeadMeta], schedule: LrSchedule, stride_apply: usize, steps_per_epoch: usize) -> Trainer {
    let tmp = temp("sgd");
    let path = tmp.path().join("x.safetensors");
    let saved = factory::from_scratch("shufflenetv2k-mini", heads, 3, &path).unwrap();
    let network = Network::from_saved(saved, &crate::device().autodiff(), LoadOptions { fold_batchnorm: false });
    let losses = heads.iter().map(|m| CompositeLoss::new(m, None).unwrap()).collect();
    let loss = MultiHeadLoss::new(LossConfig::default(), losses, None).unwrap();
    let optimizer = pifpaf_nn::train::OptimizerConfig { momentum: 0.0, ..Default::default() };
    let config = TrainConfig { optimizer, schedule, ema_decay: 0.0, stride_apply };
    Trainer::new(network.unwrap(), loss, config, steps_per_epoch).unwrap()
}

#[test]
fn stride_apply_steps_once_every_n_batches_on_the_summed_gradients() {
    // openpifpaf `Trainer.train`: `apply_gradients = batch_idx % stride_apply == 0`, the
    // gradients of the batches between summed by `backward`
    let targets = fixture_targets(&crate::device());
    let x = input(225, 321, &crate::device());
    let constant = LrSchedule { lr: 0.01, warm_up_epochs: 0.0, warm_up_start_epoch: -1.0, ..Default::default() };
    let mut strided = sgd(&heads(), constant, 2, 10);
    let start = head_params(&strided.network().shell, 0);
    let mut after = Vec::new();
    let mut applied = Vec::new();
    for _ in 0..5 {
        let report = strided.train_step(x.clone(), &targets).unwrap();
        assert!((report.lr - 0.01).abs() < 1e-12);
        applied.push(report.applied);
        after.push(head_params(&strided.network().shell, 0));
    }
    assert_eq!(applied, [true, false, true, false, true]);
    assert_eq!(strided.step(), 5, "the schedule counts batches");
    assert!(!close(start, after[0]));
    assert_eq!(after[0], after[1], "no step after the second batch");
    // two equal batches summed at 0.01 are one batch at 0.02 (the second step's scheduled rate)
    let doubling = LrSchedule {
        lr: 0.02,
        warm_up_start_epoch: 0.5,
        warm_up_epochs: 0.0,
        warm_up_factor: 0.5,
        ..Default::default()
    };
    let mut plain = sgd(&heads(), doubling, 1, 1);
    assert_eq!(head_params(&plain.network().shell, 0), start);
    let rates: Vec<f64> = (0..2).map(|_| plain.train_step(x.clone(), &targets).unwrap().lr).collect();
    assert!((rates[0] - 0.01).abs() < 1e-12 && (rates[1] - 0.02).abs() < 1e-12, "{rates:?}");
    assert!(
        close(head_params(&plain.network().shell, 0), after[2]),
        "{:?} {:?}",
        plain.network().shell.head_nets().len(),
        after
    );
    // a new epoch drops what was not applied and steps at its first batch
    strided.start_epoch();
    assert!(strided.train_step(x.clone(), &targets).unwrap().applied);
}

#[test]
fn a_batch_of_one_dataset_trains_its_heads_only() {
    let strides = Strides::new(16, 2).unwrap();
    let animal = PoseHeads::new(Dataset::ANIMALPOSE, strides, false).unwrap();
    let all: Vec<HeadMeta> =
        heads().into_iter().chain([HeadMeta::Cif(animal.cif), HeadMeta::Caf(animal.caf)]).collect();
    let schedule = LrSchedule { lr: 0.01, warm_up_epochs: 0.0, warm_up_start_epoch: -1.0, ..Default::default() };
    let mut trainer = sgd(&all, schedule, 1, 10);
    let device = crate::device();
    let x = input(225, 321, &device);
    // people: the fixture's targets; animals: all background
    let people: Vec<Option<HeadTargets>> = fixture_targets(&device).into_iter().chain([None, None]).collect();
    let background = |meta: &HeadMeta| {
        let layout = meta.layout();
        let mut t =
            ndarray::Array5::<f32>::from_elem((1, layout.n_fields, layout.target_components(), 29, 41), f32::NAN);
        t.index_axis_mut(Axis(2), layout.target_intensity()).fill(0.0);
        Some(HeadTargets::new(layout, t.view(), &device).unwrap())
    };
    let animals: Vec<Option<HeadTargets>> = vec![None, None, background(&all[2]), background(&all[3])];
    let params = |t: &Trainer| [0, 2].map(|i| head_params(&t.network().shell, i));
    let start = params(&trainer);
    let report = trainer.train_step(x.clone(), &people).unwrap();
    assert!(report.head_losses[..6].iter().all(|l| l.is_some_and(f64::is_finite)), "{report:?}");
    assert!(report.head_losses[6..].iter().all(Option::is_none), "{report:?}");
    let after_people = params(&trainer);
    assert!(!close(start[0], after_people[0]) && after_people[1] == start[1], "{start:?} {after_people:?}");
    let report = trainer.train_step(x.clone(), &animals).unwrap();
    assert!(report.head_losses[..6].iter().all(Option::is_none) && report.loss.is_finite(), "{report:?}");
    let after_animals = params(&trainer);
    assert!(after_animals[0] == after_people[0] && !close(after_animals[1], after_people[1]));

    // the saved network has both datasets' heads, and loads for inference
    let tmp = temp("two-datasets");
    let path = tmp.path().join("both.safetensors");
    trainer.save(&path).unwrap();
    let loaded = Network::from_checkpoint(&path, &crate::device(), LoadOptions::default()).unwrap();
    assert_eq!(loaded.heads, all);
    assert_eq!(loaded.shell.forward(x).len(), 4);
}

/// The heads of `--dataset posetrack2018-cocokpst` (openpifpaf `MultiDataModule.head_metas`):
/// each dataset's CIF, CAF and TCAF.
fn two_tracking_datasets() -> Vec<HeadMeta> {
    let strides = Strides::new(16, 1).unwrap();
    let coco = Dataset::COCOKP.pose();
    [TrackingHeads::new(Dataset::POSETRACK, strides), TrackingHeads::for_pose("cocokpst", coco, strides)]
        .into_iter()
        .flat_map(|h| [HeadMeta::Cif(h.cif), HeadMeta::Caf(h.caf), HeadMeta::Tcaf(h.tcaf)])
        .collect()
}

/// A tracking network with two TCAF heads: each evaluates where its head meta is, both on the
/// shared features of the current and the previous frame; saved and loaded, it computes the same.
#[test]
fn a_shell_with_two_tcaf_heads_runs_each_where_its_meta_is() {
    let tmp = temp("two-tcaf");
    let path = tmp.path().join("two.safetensors");
    let device = crate::device();
    let metas = two_tracking_datasets();
    let saved = factory::from_scratch("tshufflenetv2k-mini", &metas, 3, &path).unwrap();
    let network = Network::from_saved(saved, &device, LoadOptions { fold_batchnorm: false }).unwrap();
    let kinds: Vec<bool> = network.shell.head_nets().iter().map(|h| matches!(h, Head::Tcaf(_))).collect();
    assert_eq!(kinds, [false, false, true, false, false, true]);
    assert!(network.shell.tcaf().is_some());

    let (a, b) = (input(65, 97, &device), input(65, 97, &device).neg());
    let mut cache = FeatureCache::new();
    let first = network.shell.forward_frame(a.clone(), &mut cache);
    let second = network.shell.forward_frame(b.clone(), &mut cache);
    let shapes: Vec<[usize; 5]> = second.iter().map(Tensor::dims).collect();
    assert_eq!(
        shapes,
        [[1, 17, 5, 5, 7], [1, 18, 8, 5, 7], [1, 17, 8, 5, 7], [1, 17, 5, 5, 7], [1, 19, 8, 5, 7], [1, 17, 8, 5, 7]]
    );
    // the single-image heads read the current frame only; the TCAF heads the previous one too
    let alone = network.shell.forward(b.clone());
    for i in [0, 1, 3, 4] {
        assert!(max_diff(second[i].clone(), alone[i].clone()) < 1e-6, "head {i}");
    }
    for i in [2, 5] {
        // (an untrained network's fields hardly move: 8e-5 here, where the single-image heads
        // agree to 1e-6)
        assert!(max_diff(second[i].clone(), alone[i].clone()) > 1e-5, "head {i} ignores the previous frame");
    }
    assert_eq!(first.len(), 6);

    // training: frame pairs in a row, only the heads of the mask
    let pair = Tensor::cat(vec![b, a], 0);
    let mask = [false, false, false, true, true, true];
    let raw = network.shell.forward_raw(pair.clone(), Some(&mask));
    let present: Vec<bool> = raw.iter().map(Option::is_some).collect();
    assert_eq!(present, mask);
    let all = network.shell.forward_raw(pair, None);
    assert!(all.iter().all(Option::is_some));
    for i in 3..6 {
        let (masked, all) = (raw[i].clone().unwrap(), all[i].clone().unwrap());
        assert_eq!(masked.dims()[0], 1);
        assert!(max_diff(masked, all) < 1e-6);
    }

    // the shared features are saved under both TCAF heads and load again
    network.to_saved(&network.shell, &path).unwrap().save_safetensors(&path).unwrap();
    let mut saved = pifpaf::checkpoint::saved::SavedModel::open(&path).unwrap();
    let shared = |saved: &mut pifpaf::checkpoint::saved::SavedModel, head: usize| {
        saved.read_f32(&format!("head_nets.{head}.feature_reduction.0.weight")).unwrap()
    };
    assert!(shared(&mut saved, 2) == shared(&mut saved, 5));
    let loaded = Network::from_checkpoint(&path, &device, LoadOptions::default()).unwrap();
    assert_eq!(loaded.heads, metas);
    let again = loaded.shell.forward(input(65, 97, &device));
    for (x, y) in again.into_iter().zip(network.shell.forward(input(65, 97, &device))) {
        assert!(max_diff(x, y) < 1e-4);
    }
    // a non-tracking network has no TCAF head
    assert!(factory::from_scratch("shufflenetv2k-mini", &metas, 3, &path).is_err());

    // TCAF heads whose features differ are not openpifpaf's shared modules
    let names: Vec<(String, Vec<usize>)> = saved.tensors().iter().map(|(n, s)| (n.to_string(), s.to_vec())).collect();
    let mut tensors = Vec::new();
    for (name, shape) in names {
        let mut values = saved.read_f32(&name).unwrap();
        if name == "head_nets.5.feature_compute.0.bias" {
            values[0] += 1.0;
        }
        tensors.push((name, shape, values));
    }
    let (tree, heads, source) = (saved.tree().clone(), saved.head_metas().to_vec(), saved.source().to_owned());
    let differing = pifpaf::checkpoint::saved::SavedModel::from_parts(&path, source, tree, heads, tensors).unwrap();
    let error = Network::from_saved(differing, &device, LoadOptions::default()).unwrap_err().to_string();
    assert!(error.contains("head_nets.5.feature_compute.0.bias: differs from head_nets.2"), "{error}");
}
