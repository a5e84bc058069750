//! `pifpaf train`: trains a network (from scratch or from a checkpoint) on a keypoint dataset,
//! or on several at once (openpifpaf's `--dataset a-b`), with openpifpaf's recipe and flag
//! names, writing a checkpoint after every epoch.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use pifpaf::dataset::multi::{DatasetWeights, TrainingSet, schedule};
use pifpaf::headmeta::HeadMeta;
use pifpaf::metadata::Dataset;
use pifpaf_nn::loss::{LossConfig, MultiHeadLoss};
use pifpaf_nn::train::{DataParallel, LrSchedule, OptimizerConfig, StepReport, TrainConfig, Trainer};
use pifpaf_nn::{Device, DeviceName, Evaluated, Evaluator, EvaluatorConfig, LoadOptions, Network, factory};
use serde_json::json;

use crate::train_data::{DataArgs, DataSettings};
use crate::train_sets::{Part, head_metas, head_ranges, loaders, next_batch};

/// Train a network on a keypoint dataset (openpifpaf's `python -m openpifpaf.train` flags).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dataset: `cocokp`, `crowdpose`, `apollo-24`, `apollo-66`, `animal`, `posetrack2018`
    /// (frame pairs 4, 8 and 12 frames apart, for tracking networks), or `cocokpst`
    /// (COCO's single images as frame pairs with synthetic camera shifts, for tracking
    /// networks: `--basenet tshufflenetv2k16`). Several joined by `-` (`cocokp-animal`) train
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
    /// Fine-tune this checkpoint (openpifpaf .pkl or pifpaf .safetensors) instead.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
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
    data: DataArgs,
}

/// What `--resume` reads: the last finished epoch and where its state is.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct State {
    epoch: usize,
    step: usize,
    steps_per_epoch: usize,
    seed: u64,
    /// `--dataset` of the run (absent from the states of older runs).
    #[serde(default)]
    dataset: Option<String>,
    /// `--stride-apply` of the run (absent from the states of older runs).
    #[serde(default)]
    stride_apply: Option<usize>,
    params: PathBuf,
    optimizer: PathBuf,
}

impl State {
    fn path(out: &Path) -> PathBuf {
        suffixed(out, ".state.json")
    }

    fn read(out: &Path) -> Result<Self> {
        let path = Self::path(out);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("--resume: cannot read {} (no finished epoch to resume from?)", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("--resume: {} is malformed", path.display()))
    }

    /// Writes the state file atomically, after the files it names.
    fn write(&self, out: &Path) -> Result<()> {
        Ok(pifpaf::atomic::write(&Self::path(out), serde_json::to_string(self)?.as_bytes())?)
    }
}

/// `path` with `suffix` appended to its file name.
fn suffixed(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(suffix);
    PathBuf::from(name)
}

pub fn run(args: &Args, quiet: bool) -> Result<()> {
    let sets = TrainingSet::parse_combination(&args.dataset).context("--dataset")?;
    if args.batch_size == 0 || args.epochs == 0 || args.val_interval == 0 || args.stride_apply == 0 {
        bail!("--batch-size, --epochs, --val-interval and --stride-apply must be at least 1");
    }
    let names = match &args.devices {
        Some(list) => DeviceName::parse_list(list)?,
        None => vec![args.device.parse()?],
    };
    DataParallel::check_devices(&names)?;
    let weights = DatasetWeights::new(&args.dataset_weights, sets.len()).context("--dataset-weights")?;
    args.data.check(&sets)?;
    let settings = sets.iter().map(|&set| args.data.resolve(set)).collect::<Result<Vec<_>>>()?;
    let device = names[0].device()?.autodiff();
    // the batch of a step, split among the devices
    let step_batch = args.batch_size * names.len();
    let resumed = args.resume.then(|| State::read(&args.out)).transpose()?;
    let unfolded = LoadOptions { fold_batchnorm: false };
    let network = match (&resumed, &args.checkpoint) {
        (Some(state), _) => Network::from_checkpoint(&state.params, &device, unfolded)?,
        (None, Some(path)) => Network::from_checkpoint(path, &device, unfolded)?,
        (None, None) => {
            // openpifpaf's `MultiDataModule.head_metas`: every dataset's heads, in order
            let mut metas = Vec::new();
            for (&set, data) in sets.iter().zip(&settings) {
                metas.extend(head_metas(set, data)?);
            }
            let saved = factory::from_scratch(&args.basenet, &metas, args.seed, &args.out)?;
            Network::from_saved(saved, &device, unfolded)?
        }
    };
    let heads = network.heads.clone();
    let ranges = head_ranges(&heads, &sets)?;
    let parts = sets
        .iter()
        .zip(settings)
        .zip(ranges)
        .map(|((&set, data), range)| Part::open(set, data, &heads, range, args.cocokpst_max_shift))
        .collect::<Result<Vec<_>>>()?;
    let mut batches = Vec::with_capacity(parts.len());
    for part in &parts {
        let n = part.train.len() / step_batch;
        if n == 0 {
            bail!("{}: {} training images make no batch of {step_batch}", part.set, part.train.len());
        }
        batches.push(n);
    }
    let mut order = schedule(&batches, &weights);
    order.truncate(args.train_batches.unwrap_or(usize::MAX));
    let steps_per_epoch = order.len();
    if steps_per_epoch == 0 {
        bail!("--train-batches 0: no batch to train");
    }

    let mut losses = Vec::new();
    for part in &parts {
        losses.extend(part.losses(&heads)?);
    }
    let lambdas = (!args.lambdas.is_empty()).then(|| args.lambdas.clone());
    let loss = MultiHeadLoss::new(LossConfig::default(), losses, lambdas)?;
    let config = TrainConfig {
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
    };
    let mut trainer = DataParallel::new(network, loss, config, steps_per_epoch, &names)?;
    let mut first_epoch = 0;
    if let Some(state) = &resumed {
        if state.steps_per_epoch != steps_per_epoch || state.seed != args.seed {
            bail!(
                "--resume: the run had {} steps an epoch and seed {}, these flags give {steps_per_epoch} and {}",
                state.steps_per_epoch,
                state.seed,
                args.seed
            );
        }
        let run = (state.dataset.as_deref().unwrap_or(&args.dataset), state.stride_apply.unwrap_or(args.stride_apply));
        if run != (args.dataset.as_str(), args.stride_apply) {
            bail!("--resume: the run had --dataset {} --stride-apply {}, give the same", run.0, run.1);
        }
        if state.epoch >= args.epochs {
            bail!("--resume: {} epochs are done already; ask for more with --epochs", state.epoch);
        }
        trainer.restore(&state.optimizer, state.step)?;
        first_epoch = state.epoch;
    }
    let mut log = Log::open(&args.out, resumed.is_some())?;
    log.write(&json!({"type": "config", "field_names": trainer.main().loss().names(), "resumed_at_epoch": first_epoch, "args": format!("{args:?}")}))?;

    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new((steps_per_epoch * args.epochs) as u64) };
    bar.set_position((steps_per_epoch * first_epoch) as u64);
    let style = ProgressStyle::with_template("{prefix} {bar:30} {pos}/{len} {msg} {elapsed} ({eta} left)");
    bar.set_style(style.unwrap_or_else(|_| ProgressStyle::default_bar()));
    let devices = trainer.devices();
    let n_losses = trainer.main().loss().names().len();
    for epoch in first_epoch..args.epochs {
        bar.set_prefix(format!("epoch {}/{}", epoch + 1, args.epochs));
        trainer.start_epoch();
        let started = Instant::now();
        let mut means = Means::new(n_losses);
        let mut last = Instant::now();
        let mut loaders = loaders(&parts, &order, |part| Some(&part.train), (step_batch, args.seed), epoch, true);
        for (i, &d) in order.iter().enumerate() {
            let batch = next_batch(&mut loaders[d], &parts[d])?;
            let data_time = last.elapsed().as_secs_f64();
            let shards = batch.split(devices.len())?;
            let shards = shards
                .iter()
                .zip(&devices)
                .map(|(shard, device)| parts[d].tensors(shard, &heads, device))
                .collect::<Result<Vec<_>>>()?;
            let report = trainer.train_step(shards)?;
            means.add(&report);
            bar.set_message(format!("loss {:.3}", report.loss));
            bar.inc(1);
            log.write(&json!({
                "type": "train", "epoch": epoch, "batch": i, "n_batches": steps_per_epoch,
                "time": round(last.elapsed().as_secs_f64()), "data_time": round(data_time),
                "lr": report.lr, "loss": round(report.loss), "head_losses": rounded(&report.head_losses),
                "dataset": parts[d].set.name(), "optimizer_step": report.applied,
            }))?;
            last = Instant::now();
        }
        let checkpoint = epoch_path(&args.out, epoch + 1);
        trainer.main().save(&checkpoint)?;
        log.write(&json!({
            "type": "train-epoch", "epoch": epoch + 1, "loss": round(means.total / steps_per_epoch as f64),
            "head_losses": means.heads(), "time": round(started.elapsed().as_secs_f64()),
            "checkpoint": checkpoint.display().to_string(),
        }))?;
        if (epoch + 1) % args.val_interval == 0 && parts.iter().any(|p| p.val.is_some()) {
            let mut line = validate(trainer.main(), &parts, &weights, &heads, (step_batch, args), epoch, &devices[0])?;
            line["epoch"] = json!(epoch + 1);
            let first = &parts[0];
            if args.val_coco_ap
                && let Some((annotations, image_dir)) = &first.data.val
            {
                let evaluated =
                    val_coco_ap(&checkpoint, first.set.dataset(), annotations, image_dir, &first.data, &devices[0])?;
                line["coco_stats"] = json!(evaluated.stats);
                line["coco_text_labels"] = json!(evaluated.names);
                bar.suspend(|| {
                    eprintln!("epoch {}: {}", epoch + 1, evaluated.table.lines().next().unwrap_or_default())
                });
            }
            log.write(&line)?;
        }
        // after the validation, which updates the BatchNorm statistics (as openpifpaf's, in
        // training mode): a resumed run goes on from where this one would
        let state = State {
            epoch: epoch + 1,
            step: trainer.main().step(),
            steps_per_epoch,
            seed: args.seed,
            dataset: Some(args.dataset.clone()),
            stride_apply: Some(args.stride_apply),
            params: suffixed(&checkpoint, ".state"),
            optimizer: suffixed(&checkpoint, ".optim"),
        };
        trainer.main().save_state(&state.params, &state.optimizer)?;
        state.write(&args.out)?;
        if epoch > 0 {
            let previous = epoch_path(&args.out, epoch);
            let _ = std::fs::remove_file(suffixed(&previous, ".state"));
            let _ = std::fs::remove_file(suffixed(&previous, ".optim"));
        }
    }
    bar.finish_and_clear();
    std::fs::copy(epoch_path(&args.out, args.epochs), &args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if !quiet {
        eprintln!("wrote {} ({} batches)", args.out.display(), trainer.main().step());
    }
    Ok(())
}

/// The validation losses of the averaged network on the datasets with validation data, their
/// batches alternating as in training (openpifpaf's `MultiDataModule.val_loader`), at most
/// `--val-batches` of them: a `val-epoch` log line.
fn validate(
    trainer: &Trainer,
    parts: &[Part],
    weights: &DatasetWeights,
    heads: &[HeadMeta],
    (batch_size, args): (usize, &Args),
    epoch: usize,
    device: &Device,
) -> Result<serde_json::Value> {
    let started = Instant::now();
    let validated: Vec<usize> = (0..parts.len()).filter(|&i| parts[i].val.is_some()).collect();
    let shares: Vec<f64> = validated.iter().map(|&i| weights.values()[i]).collect();
    let batches: Vec<usize> =
        validated.iter().map(|&i| parts[i].val.as_ref().map_or(0, |v| v.len() / batch_size)).collect();
    let mut order: Vec<usize> =
        schedule(&batches, &DatasetWeights::new(&shares, shares.len())?).into_iter().map(|k| validated[k]).collect();
    order.truncate(args.val_batches.unwrap_or(usize::MAX));
    let mut loaders = loaders(parts, &order, |part| part.val.as_ref(), (batch_size, args.seed), epoch, false);
    let mut means = Means::new(trainer.loss().names().len());
    for &d in &order {
        let batch = next_batch(&mut loaders[d], &parts[d])?;
        let (images, targets) = parts[d].tensors(&batch, heads, device)?;
        means.add(&trainer.val_step(images, &targets)?);
    }
    let n = order.len().max(1) as f64;
    Ok(json!({
        "type": "val-epoch", "loss": round(means.total / n), "head_losses": means.heads(),
        "time": round(started.elapsed().as_secs_f64()),
    }))
}

/// The mean losses of an epoch: the total over its batches, each head loss over the batches it
/// was computed in (openpifpaf's `head_epoch_counts`).
struct Means {
    total: f64,
    sums: Vec<f64>,
    counts: Vec<usize>,
}

impl Means {
    fn new(n: usize) -> Self {
        Self { total: 0.0, sums: vec![0.0; n], counts: vec![0; n] }
    }

    fn add(&mut self, report: &StepReport) {
        self.total += report.loss;
        for ((sum, count), loss) in self.sums.iter_mut().zip(&mut self.counts).zip(&report.head_losses) {
            if let Some(loss) = loss {
                *sum += loss;
                *count += 1;
            }
        }
    }

    fn heads(&self) -> Vec<f64> {
        self.sums.iter().zip(&self.counts).map(|(s, &c)| round(s / c.max(1) as f64)).collect()
    }
}

/// The COCO AP (the dataset's metric) of the network saved at `checkpoint` on the validation
/// images, as `pifpaf eval` scores it.
fn val_coco_ap(
    checkpoint: &Path,
    dataset: Dataset,
    annotations: &Path,
    image_dir: &Path,
    data: &DataSettings,
    device: &Device,
) -> Result<Evaluated> {
    let network = Network::from_checkpoint(checkpoint, device, LoadOptions::default())?;
    if network.shell.tcaf().is_some() {
        bail!("--val-coco-ap: for single-image networks (a tracking network is evaluated on sequences)");
    }
    let config = EvaluatorConfig {
        annotations: annotations.to_owned(),
        image_dir: image_dir.to_owned(),
        min_kp_anns: data.min_kp_anns,
        dense_connections: data.dense,
        ..EvaluatorConfig::new(dataset)?
    };
    Ok(Evaluator::new(network, &config)?.evaluate(&mut |_, _| {})?)
}

/// openpifpaf's checkpoint name for an epoch: `OUT.epochNNN`.
fn epoch_path(out: &Path, epoch: usize) -> PathBuf {
    suffixed(out, &format!(".epoch{epoch:03}"))
}

fn round(v: f64) -> f64 {
    (v * 1e5).round() / 1e5
}

/// Head losses rounded for the log, `None` (JSON `null`) where a head had no targets.
fn rounded(losses: &[Option<f64>]) -> Vec<Option<f64>> {
    losses.iter().map(|l| l.map(round)).collect()
}

/// The JSON-lines training log (openpifpaf's `OUT.log`), flushed after every line.
struct Log {
    file: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
}

impl Log {
    /// `OUT.log`, continued when `append`.
    fn open(out: &Path, append: bool) -> Result<Self> {
        let path = suffixed(out, ".log");
        let file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(append)
            .truncate(!append)
            .open(&path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        Ok(Self { file: std::io::BufWriter::new(file), path })
    }

    fn write(&mut self, value: &serde_json::Value) -> Result<()> {
        writeln!(self.file, "{value}")
            .and_then(|()| self.file.flush())
            .with_context(|| format!("cannot write {}", self.path.display()))
    }
}
