//! Networks from scratch and training steps: a new network saves and loads as it was, a few
//! optimizer steps on one batch of real targets lower the loss, the parameter average follows
//! its formula, and the saved (averaged) network loads for inference.

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use ndarray::{Array4, Axis};
use ndarray_npy::NpzReader;
use pifpaf::headmeta::{HeadMeta, PoseHeads, Strides};
use pifpaf::metadata::Dataset;
use pifpaf_nn::loss::{CompositeLoss, HeadTargets, LossConfig, MultiHeadLoss};
use pifpaf_nn::train::{Ema, LrSchedule, TrainConfig, Trainer};
use pifpaf_nn::{LoadOptions, Network, factory};

fn heads() -> Vec<HeadMeta> {
    let heads = PoseHeads::new(Dataset::CocoKp, Strides::new(16, 2).unwrap(), false).unwrap();
    vec![HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf)]
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pifpaf-nn-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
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
    let dir = temp("scratch");
    let path = dir.join("new.safetensors");
    let device = Device::default();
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

/// The targets of the encoder fixture `139-321` (`[1, fields, components, 29, 41]`).
fn fixture_targets(device: &Device) -> Vec<HeadTargets> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/encoder/139-321.npz");
    let mut npz = NpzReader::new(std::fs::File::open(path).unwrap()).unwrap();
    heads()
        .iter()
        .zip(["cif", "caf"])
        .map(|(meta, name)| {
            let t: Array4<f32> = npz.by_name(name).unwrap();
            HeadTargets::new(meta.layout(), t.insert_axis(Axis(0)).view(), device).unwrap()
        })
        .collect()
}

#[test]
fn training_steps_lower_the_loss_and_the_average_saves() {
    let dir = temp("steps");
    let path = dir.join("trained.safetensors");
    let device = Device::default().autodiff();
    let saved = factory::from_scratch("shufflenetv2k-mini", &heads(), 1, &path).unwrap();
    let network = Network::from_saved(saved, &device, LoadOptions { fold_batchnorm: false }).unwrap();
    let losses = heads().iter().map(|m| CompositeLoss::new(m, None).unwrap()).collect();
    let loss = MultiHeadLoss::new(LossConfig::default(), losses, None).unwrap();
    let schedule = LrSchedule { lr: 0.02, warm_up_epochs: 0.0, warm_up_start_epoch: -1.0, ..Default::default() };
    let config = TrainConfig { schedule, ..Default::default() };
    let mut trainer = Trainer::new(network, loss, config, 10).unwrap();
    let targets = fixture_targets(&Device::default());
    let x = input(225, 321, &Device::default());
    let reports: Vec<_> = (0..6).map(|_| trainer.train_step(x.clone(), &targets).unwrap()).collect();
    let first = reports[0].loss;
    let last = reports[5].loss;
    assert!(reports.iter().all(|r| r.loss.is_finite() && (r.lr - 0.02).abs() < 1e-12));
    assert!(last < first, "{:?}", reports.iter().map(|r| r.loss).collect::<Vec<_>>());

    let averaged = trainer.val_step(x.clone(), &targets).unwrap().loss;
    assert!(averaged.is_finite());
    trainer.save(&path).unwrap();
    let loaded = Network::from_checkpoint(&path, &Device::default(), LoadOptions::default()).unwrap();
    assert_eq!(loaded.shell.forward(x).len(), 2);
}

#[test]
fn trainers_refuse_networks_without_autodiff() {
    let path = temp("refuse").join("x.safetensors");
    let saved = factory::from_scratch("shufflenetv2k-mini", &heads(), 0, &path).unwrap();
    let network = Network::from_saved(saved, &Device::default(), LoadOptions { fold_batchnorm: false }).unwrap();
    let losses = heads().iter().map(|m| CompositeLoss::new(m, None).unwrap()).collect();
    let loss = MultiHeadLoss::new(LossConfig::default(), losses, None).unwrap();
    assert!(Trainer::new(network, loss, TrainConfig::default(), 1).is_err());
}

/// The first bias of the CIF head's convolution.
fn head_bias(network: &pifpaf_nn::Shell) -> f32 {
    let bias = network.head_nets[0].conv.bias.as_ref().unwrap().val();
    bias.narrow(0, 0, 1).into_scalar()
}

#[test]
fn the_average_moves_by_its_decay() {
    let path = temp("ema").join("x.safetensors");
    let device = Device::default().autodiff();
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
