//! `pifpaf train`: trains a network (from scratch or from a checkpoint) on a keypoint dataset,
//! or on several at once (openpifpaf's `--dataset a-b`), with openpifpaf's recipe and flag
//! names, writing a checkpoint after every epoch.

use std::path::PathBuf;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use pifpaf::dataset::multi::{DatasetWeights, TrainingSet};

use crate::dataset_spec::DatasetSpecArgs;
use pifpaf_nn::factory::HeadConsolidation;
use pifpaf_nn::train::{LrSchedule, OptimizerConfig, TrainConfig};
use pifpaf_nn::{DeviceName, Error, NetworkSource, RunSetting, TrainingProgress, TrainingRun, TrainingRunConfig};

use crate::train_data::DataArgs;

/// Train a network on a keypoint dataset (openpifpaf's `python -m openpifpaf.train` flags).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dataset: `cocokp`, `crowdpose`, `apollo-24`, `apollo-66`, `animal`, `wholebody`
    /// (COCO-WholeBody's 133 keypoints), `posetrack2018` (frame pairs 4, 8 and 12 frames apart,
    /// for tracking networks), `cocokpst` (COCO's single images as frame pairs with synthetic
    /// camera shifts, for tracking networks: `--basenet tshufflenetv2k16`), or the `name` of a
    /// --dataset-spec file (`custom` by default). Several joined by `-` (`cocokp-animal`) train
    /// one network with every dataset's heads, each batch from one dataset.
    #[arg(long, default_value = "cocokp")]
    dataset: String,
    /// With several datasets, the share of the batches of each (or of all but the last, which
    /// gets the rest) [default: equal].
    #[arg(long, num_args = 1..)]
    dataset_weights: Vec<f64>,
    /// An optimizer step every this many batches, on their summed gradients.
    #[arg(long, default_value_t = 1)]
    stride_apply: usize,
    /// The largest synthetic camera shift between the frames of a `cocokpst` pair, in pixels.
    #[arg(long, default_value_t = 30.0)]
    cocokpst_max_shift: f64,
    /// The base network of a new network (from scratch): shufflenetv2k16, ..., or
    /// shufflenetv2k-mini (small, for quick CPU runs).
    #[arg(long, default_value = "shufflenetv2k16", conflicts_with = "checkpoint")]
    basenet: String,
    /// Fine-tune this checkpoint instead: openpifpaf .pkl or pifpaf .safetensors, a published
    /// name (shufflenetv2k16, ...) or a URL, fetched on first use.
    #[arg(long)]
    checkpoint: Option<String>,
    /// What the checkpoint's heads become: `keep` them, `create` fresh ones for the datasets,
    /// or `filter_and_extend` (keep the heads of the datasets' heads, fresh ones for the others).
    #[arg(long, value_enum, default_value = "filter_and_extend")]
    head_consolidation: Consolidation,
    /// Epochs.
    #[arg(long, default_value_t = 1)]
    epochs: usize,
    /// Batches per epoch at most (all by default).
    #[arg(long)]
    train_batches: Option<usize>,
    /// Validation batches at most.
    #[arg(long)]
    val_batches: Option<usize>,
    /// Validate every this many epochs.
    #[arg(long, default_value_t = 1)]
    val_interval: usize,
    /// Also score the averaged network's COCO AP on the validation images at each validation
    /// (openpifpaf's eval preprocessing and decoder; single-image networks).
    #[arg(long)]
    val_coco_ap: bool,
    /// Images per batch (per device with `--devices`, as openpifpaf's `--ddp`).
    #[arg(long, default_value_t = 8)]
    batch_size: usize,
    /// The device to train on, as `pifpaf predict --device` names it (`auto`: the first GPU
    /// of the backends built in, else the CPU).
    #[arg(long, default_value = "auto")]
    device: String,
    /// Data-parallel training on these devices (`cuda:0,cuda:1`): a replica of the network
    /// each, `--batch-size` images each per step, the gradients averaged by burn's all-reduce.
    #[arg(long, conflicts_with = "device")]
    devices: Option<String>,
    /// Learning rate.
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// SGD momentum (Adam's beta1).
    #[arg(long, default_value_t = 0.9)]
    momentum: f64,
    /// Plain momentum instead of Nesterov's.
    #[arg(long)]
    no_nesterov: bool,
    /// Weight decay.
    #[arg(long, default_value_t = 0.0)]
    weight_decay: f64,
    /// Adam instead of SGD.
    #[arg(long)]
    adam: bool,
    /// Adam's beta2.
    #[arg(long, default_value_t = 0.999)]
    beta2: f64,
    /// Adam's epsilon.
    #[arg(long, default_value_t = 1e-6)]
    adam_eps: f64,
    /// Clip every gradient element to this magnitude.
    #[arg(long)]
    clip_grad_value: Option<f64>,
    /// Epochs at which to decay the learning rate.
    #[arg(long, num_args = 1..)]
    lr_decay: Vec<f64>,
    /// Learning-rate decay factor.
    #[arg(long, default_value_t = 0.1)]
    lr_decay_factor: f64,
    /// Epochs a decay takes.
    #[arg(long, default_value_t = 1.0)]
    lr_decay_epochs: f64,
    /// Epoch the warm-up starts.
    #[arg(long, default_value_t = 0.0)]
    lr_warm_up_start_epoch: f64,
    /// Warm-up epochs.
    #[arg(long, default_value_t = 1.0)]
    lr_warm_up_epochs: f64,
    /// Learning-rate factor at the start of the warm-up.
    #[arg(long, default_value_t = 0.001)]
    lr_warm_up_factor: f64,
    /// Decay of the parameter average (0: none).
    #[arg(long, default_value_t = 0.01)]
    ema: f64,
    /// Loss weight of every head component (three per head: confidence, vectors, scales).
    #[arg(long, num_args = 1..)]
    lambdas: Vec<f64>,
    /// Seed of the initialization, the data order and the augmentations.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where to write the network: `OUT.epochNNN` after every epoch, `OUT` at the end, and the
    /// JSON-lines log `OUT.log`; what `--resume` needs goes to `OUT.state.json` and the files
    /// it names.
    #[arg(long)]
    out: PathBuf,
    /// Continue the run that writes to --out from its last finished epoch (parameters,
    /// optimizer state, step and data order as they were; give the other flags as before).
    #[arg(long, conflicts_with = "checkpoint")]
    resume: bool,
    #[command(flatten)]
    dataset_spec: DatasetSpecArgs,
    #[command(flatten)]
    data: DataArgs,
}

pub fn run(args: &Args, quiet: bool) -> Result<()> {
    let sets = TrainingSet::parse_combination(&args.dataset, args.dataset_spec.read()?).context("--dataset")?;
    let devices = match &args.devices {
        Some(list) => DeviceName::parse_list(list)?,
        None => vec![args.device.parse()?],
    };
    let weights = DatasetWeights::new(&args.dataset_weights, sets.len()).context("--dataset-weights")?;
    args.data.check(&sets)?;
    let sets = sets.iter().map(|&set| Ok((set, args.data.resolve(set)?))).collect::<Result<Vec<_>>>()?;
    let config = TrainingRunConfig {
        sets,
        weights,
        network: match &args.checkpoint {
            // fetched here, with a progress bar
            Some(checkpoint) => {
                let path = crate::network::resolve_checkpoint(checkpoint, quiet)?;
                NetworkSource::Checkpoint(path.display().to_string())
            }
            None => NetworkSource::Scratch(args.basenet.clone()),
        },
        head_consolidation: match args.head_consolidation {
            Consolidation::Keep => HeadConsolidation::Keep,
            Consolidation::Create => HeadConsolidation::Create,
            Consolidation::FilterAndExtend => HeadConsolidation::FilterAndExtend,
        },
        max_shift: args.cocokpst_max_shift,
        epochs: args.epochs,
        train_batches: args.train_batches,
        val_batches: args.val_batches,
        val_interval: args.val_interval,
        val_coco_ap: args.val_coco_ap,
        batch_size: args.batch_size,
        devices,
        train: TrainConfig {
            optimizer: OptimizerConfig {
                momentum: args.momentum,
                nesterov: !args.no_nesterov,
                weight_decay: args.weight_decay,
                adam: args.adam,
                beta2: args.beta2,
                adam_eps: args.adam_eps,
                clip_grad_value: args.clip_grad_value,
            },
            schedule: LrSchedule {
                lr: args.lr,
                decay: args.lr_decay.clone(),
                decay_factor: args.lr_decay_factor,
                decay_epochs: args.lr_decay_epochs,
                warm_up_start_epoch: args.lr_warm_up_start_epoch,
                warm_up_epochs: args.lr_warm_up_epochs,
                warm_up_factor: args.lr_warm_up_factor,
                ..Default::default()
            },
            ema_decay: args.ema,
            stride_apply: args.stride_apply,
        },
        lambdas: (!args.lambdas.is_empty()).then(|| args.lambdas.clone()),
        seed: args.seed,
        out: args.out.clone(),
        resume: args.resume,
        log_args: format!("{args:?}"),
    };
    let mut run = TrainingRun::new(config).map_err(flagged)?;

    let steps = run.steps_per_epoch();
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new((steps * args.epochs) as u64) };
    bar.set_position((steps * run.first_epoch()) as u64);
    let style = ProgressStyle::with_template("{prefix} {bar:30} {pos}/{len} {msg} {elapsed} ({eta} left)");
    bar.set_style(style.unwrap_or_else(|_| ProgressStyle::default_bar()));
    let summary = run
        .run(&mut |progress| match progress {
            TrainingProgress::Epoch { epoch, epochs } => bar.set_prefix(format!("epoch {}/{epochs}", epoch + 1)),
            TrainingProgress::Step { report } => {
                bar.set_message(format!("loss {:.3}", report.loss));
                bar.inc(1);
            }
            TrainingProgress::CocoAp { epoch, evaluated } => {
                bar.suspend(|| eprintln!("epoch {epoch}: {}", evaluated.table.lines().next().unwrap_or_default()))
            }
        })
        .map_err(flagged)?;
    bar.finish_and_clear();
    if !quiet {
        eprintln!("wrote {} ({} batches)", summary.checkpoint.display(), summary.steps);
    }
    Ok(())
}

/// openpifpaf's `--head-consolidation` values.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
#[value(rename_all = "snake_case")]
enum Consolidation {
    Keep,
    Create,
    FilterAndExtend,
}

/// A library error with the flag behind it, where it has one: a run setting's error says the
/// flag in place of the setting.
fn flagged(err: Error) -> anyhow::Error {
    let Error::Run { setting, reason } = &err else {
        return crate::network::flagged(err);
    };
    let flag = match setting {
        RunSetting::Dataset => "--dataset",
        RunSetting::Dense => "--with-dense",
        RunSetting::Augmentation => "--no-augmentation",
        RunSetting::Counts => "--batch-size, --epochs, --val-interval, --stride-apply",
        RunSetting::BatchSize => "--batch-size",
        RunSetting::TrainBatches => "--train-batches",
        RunSetting::Resume => "--resume",
        RunSetting::ValCocoAp => "--val-coco-ap",
    };
    anyhow::anyhow!("{flag}: {reason}")
}
