//! `pifpaf train`: trains a network (from scratch or from a checkpoint) on a keypoint dataset
//! with openpifpaf's recipe and flag names, writing a checkpoint after every epoch.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use pifpaf::augment::pair::PairConfig;
use pifpaf::dataset::coco::CocoKeypoints;
use pifpaf::dataset::posetrack::PoseTrackPairs;
use pifpaf::dataset::training::{Batch, TrainingData, Transforms};
use pifpaf::headmeta::{HeadMeta, PoseHeads, Strides, TrackingHeads};
use pifpaf::metadata::Dataset;
use pifpaf_nn::loss::{CompositeLoss, HeadTargets, LossConfig, MultiHeadLoss};
use pifpaf_nn::train::{LrSchedule, OptimizerConfig, TrainConfig, Trainer};
use pifpaf_nn::{Device, LoadOptions, Network, Tensor, TensorData, factory};
use serde_json::json;

use crate::train_data::{DataArgs, DataSettings};

/// Train a network on a keypoint dataset (openpifpaf's `python -m openpifpaf.train` flags).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dataset: `cocokp`, `crowdpose`, `apollo-24`, `apollo-66`, `animal`, `posetrack2018`
    /// (frame pairs 4, 8 and 12 frames apart, for tracking networks), or `cocokpst`
    /// (COCO's single images as frame pairs with synthetic camera shifts, for tracking
    /// networks: `--basenet tshufflenetv2k16`).
    #[arg(long, default_value = "cocokp")]
    dataset: String,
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
    /// Images per batch.
    #[arg(long, default_value_t = 8)]
    batch_size: usize,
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
    // cocokpst: openpifpaf's COCO keypoints as tracking pairs (plugins.posetrack.CocoKpSt)
    let tracking = args.dataset == "cocokpst";
    let dataset: Dataset = if tracking { Dataset::CocoKp } else { args.dataset.parse()? };
    let data = args.data.resolve(dataset)?;
    if args.batch_size == 0 || args.epochs == 0 || args.val_interval == 0 {
        bail!("--batch-size, --epochs and --val-interval must be at least 1");
    }
    let device = Device::default().autodiff();
    let resumed = args.resume.then(|| State::read(&args.out)).transpose()?;
    let unfolded = LoadOptions { fold_batchnorm: false };
    let posetrack = dataset == Dataset::PoseTrack;
    let network = match (&resumed, &args.checkpoint) {
        (Some(state), _) => Network::from_checkpoint(&state.params, &device, unfolded)?,
        (None, Some(path)) => Network::from_checkpoint(path, &device, unfolded)?,
        (None, None) => {
            let strides = Strides::new(16, data.upsample)?;
            let metas = match tracking || posetrack {
                true if data.dense => bail!("--with-dense: not with frame pairs yet"),
                true => {
                    let name = if tracking { args.dataset.as_str() } else { dataset.headmeta_dataset() };
                    let heads = TrackingHeads::for_pose(name, dataset.pose(), strides);
                    vec![HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf), HeadMeta::Tcaf(heads.tcaf)]
                }
                false => {
                    let heads = PoseHeads::new(dataset, strides, data.dense)?;
                    let mut metas = vec![HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf)];
                    metas.extend(heads.dense.map(HeadMeta::Caf));
                    metas
                }
            };
            let saved = factory::from_scratch(&args.basenet, &metas, args.seed, &args.out)?;
            Network::from_saved(saved, &device, unfolded)?
        }
    };
    let heads = network.heads.clone();
    let pose = dataset.pose();
    check_heads(&heads, dataset)?;
    let open = |(annotations, images): &(PathBuf, PathBuf), transforms: Transforms| -> Result<Arc<TrainingData>> {
        let training = match (posetrack, transforms) {
            // PoseTrack: the sequence files (a folder of them, or one) and the data root
            (true, Transforms::Pairs(config)) => {
                let files = sequence_files(annotations)?;
                let pairs = PoseTrackPairs::open(&files, images, pose.n_keypoints())?;
                TrainingData::posetrack(pairs, pose, &heads, config)?
            }
            (true, _) => bail!("--dataset posetrack2018 trains a tracking network on frame pairs"),
            (false, transforms) => {
                let coco = CocoKeypoints::open(annotations, data.defaults.category_id, pose.n_keypoints())?;
                TrainingData::new(coco, images, pose, &heads, transforms, data.min_kp_anns)?
            }
        };
        Ok(Arc::new(training.with_bmin(data.bmin)))
    };
    // a tracking network trains on pairs, and openpifpaf validates it on augmented pairs too
    let pairs = heads.iter().any(|h| matches!(h, HeadMeta::Tcaf(_)));
    let edge = data.square_edge;
    let (transforms, val_transforms) = match (pairs, data.augment.clone()) {
        (true, None) => bail!("--no-augmentation: not for frame pairs yet"),
        (true, Some(augment)) => {
            let pairs =
                Transforms::Pairs(PairConfig { augment, max_shift: args.cocokpst_max_shift, ..Default::default() });
            (pairs.clone(), pairs)
        }
        (false, None) => (Transforms::Eval(edge), Transforms::Eval(edge)),
        (false, Some(augment)) => (Transforms::Train(augment), Transforms::Eval(edge)),
    };
    let train_data = open(&data.train, transforms)?;
    let val_data = data.val.as_ref().map(|val| open(val, val_transforms)).transpose()?;
    let steps_per_epoch = (train_data.len() / args.batch_size).min(args.train_batches.unwrap_or(usize::MAX));
    if steps_per_epoch == 0 {
        bail!("{} training images make no batch of {}", train_data.len(), args.batch_size);
    }

    let losses = heads
        .iter()
        .map(|meta| {
            let weights = data.training_weights.as_ref().and_then(|(cif, caf)| match meta {
                HeadMeta::Cif(_) => Some(cif.clone()),
                HeadMeta::Caf(m) if m.name == "caf" => Some(caf.clone()),
                _ => None,
            });
            CompositeLoss::new(meta, weights)
        })
        .collect::<pifpaf_nn::Result<Vec<_>>>()?;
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
    };
    let mut trainer = Trainer::new(network, loss, config, steps_per_epoch)?;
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
        if state.epoch >= args.epochs {
            bail!("--resume: {} epochs are done already; ask for more with --epochs", state.epoch);
        }
        trainer.restore(&state.optimizer, state.step)?;
        first_epoch = state.epoch;
    }
    let mut log = Log::open(&args.out, resumed.is_some())?;
    log.write(&json!({"type": "config", "field_names": trainer.loss().names(), "resumed_at_epoch": first_epoch, "args": format!("{args:?}")}))?;

    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new((steps_per_epoch * args.epochs) as u64) };
    bar.set_position((steps_per_epoch * first_epoch) as u64);
    let style = ProgressStyle::with_template("{prefix} {bar:30} {pos}/{len} {msg} {elapsed} ({eta} left)");
    bar.set_style(style.unwrap_or_else(|_| ProgressStyle::default_bar()));
    let device = trainer.network().device().inner();
    for epoch in first_epoch..args.epochs {
        bar.set_prefix(format!("epoch {}/{}", epoch + 1, args.epochs));
        trainer.start_epoch();
        let started = Instant::now();
        let (mut epoch_loss, mut last) = (0.0, Instant::now());
        let batches = train_data.batches(args.batch_size, args.seed, epoch, true, Some(steps_per_epoch));
        for (i, batch) in batches.enumerate() {
            let batch = batch?;
            let data_time = last.elapsed().as_secs_f64();
            let (images, targets) = tensors(&batch, &heads, &device)?;
            let report = trainer.train_step(images, &targets)?;
            epoch_loss += report.loss;
            bar.set_message(format!("loss {:.3}", report.loss));
            bar.inc(1);
            log.write(&json!({
                "type": "train", "epoch": epoch, "batch": i, "n_batches": steps_per_epoch,
                "time": round(last.elapsed().as_secs_f64()), "data_time": round(data_time),
                "lr": report.lr, "loss": round(report.loss), "head_losses": report.head_losses.iter().map(|l| round(*l)).collect::<Vec<_>>(),
            }))?;
            last = Instant::now();
        }
        let checkpoint = epoch_path(&args.out, epoch + 1);
        trainer.save(&checkpoint)?;
        let state = State {
            epoch: epoch + 1,
            step: trainer.step(),
            steps_per_epoch,
            seed: args.seed,
            params: suffixed(&checkpoint, ".state"),
            optimizer: suffixed(&checkpoint, ".optim"),
        };
        trainer.save_state(&state.params, &state.optimizer)?;
        state.write(&args.out)?;
        if epoch > 0 {
            let previous = epoch_path(&args.out, epoch);
            let _ = std::fs::remove_file(suffixed(&previous, ".state"));
            let _ = std::fs::remove_file(suffixed(&previous, ".optim"));
        }
        log.write(&json!({
            "type": "train-epoch", "epoch": epoch + 1, "loss": round(epoch_loss / steps_per_epoch as f64),
            "time": round(started.elapsed().as_secs_f64()), "checkpoint": checkpoint.display().to_string(),
        }))?;
        if let Some(val) = val_data.as_ref().filter(|_| (epoch + 1) % args.val_interval == 0) {
            let started = Instant::now();
            let (mut total, mut sums, mut n) = (0.0, vec![0.0; trainer.loss().names().len()], 0usize);
            for batch in val.batches(args.batch_size, args.seed, epoch, false, args.val_batches) {
                let batch = batch?;
                let (images, targets) = tensors(&batch, &heads, &device)?;
                let report = trainer.val_step(images, &targets)?;
                total += report.loss;
                sums.iter_mut().zip(&report.head_losses).for_each(|(s, l)| *s += l);
                n += 1;
            }
            let n = n.max(1) as f64;
            let mut line = json!({
                "type": "val-epoch", "epoch": epoch + 1, "loss": round(total / n),
                "head_losses": sums.iter().map(|s| round(s / n)).collect::<Vec<_>>(), "time": round(started.elapsed().as_secs_f64()),
            });
            if args.val_coco_ap
                && let Some((annotations, image_dir)) = &data.val
            {
                let evaluated = val_coco_ap(&checkpoint, dataset, annotations, image_dir, &data)?;
                line["coco_stats"] = json!(evaluated.stats);
                line["coco_text_labels"] = json!(evaluated.names);
                bar.suspend(|| {
                    eprintln!("epoch {}: {}", epoch + 1, evaluated.table.lines().next().unwrap_or_default())
                });
            }
            log.write(&line)?;
        }
    }
    bar.finish_and_clear();
    std::fs::copy(epoch_path(&args.out, args.epochs), &args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if !quiet {
        eprintln!("wrote {} ({} steps)", args.out.display(), trainer.step());
    }
    Ok(())
}

/// Fails unless the network's CIF and CAF heads are the dataset's keypoints and skeleton (a
/// checkpoint of another dataset would need new heads, which fine-tuning does not make yet).
fn check_heads(heads: &[HeadMeta], dataset: Dataset) -> Result<()> {
    let pose = dataset.pose();
    for head in heads {
        let fits = match head {
            HeadMeta::Cif(m) => m.keypoints.iter().eq(pose.keypoints),
            HeadMeta::Caf(m) if m.name == "caf" => m.keypoints.iter().eq(pose.keypoints) && m.skeleton == pose.skeleton,
            _ => true,
        };
        if !fits {
            bail!(
                "the network's head {} is for {} ({} fields), not for --dataset {dataset}",
                head.name(),
                head.dataset(),
                head.layout().n_fields
            );
        }
    }
    Ok(())
}

/// The COCO AP (the dataset's metric) of the network saved at `checkpoint` on the validation
/// images, as `pifpaf eval` scores it.
fn val_coco_ap(
    checkpoint: &Path,
    dataset: Dataset,
    annotations: &Path,
    image_dir: &Path,
    data: &DataSettings,
) -> Result<crate::evaluate::Evaluated> {
    let network = Network::from_checkpoint(checkpoint, &Device::default(), LoadOptions::default())?;
    if network.shell.tcaf.is_some() {
        bail!("--val-coco-ap: for single-image networks (a tracking network is evaluated on sequences)");
    }
    let (_, _, long_edge) = crate::evaluate::defaults(dataset)?;
    let evaluation = crate::evaluate::Evaluation {
        dataset,
        annotations,
        image_dir,
        long_edge: (long_edge > 0).then_some(long_edge),
        batch_size: 1,
        n_images: None,
        min_kp_anns: data.min_kp_anns,
        decoder: pifpaf::decoder::CifCafConfig::default(),
        dense: data.dense,
    };
    crate::evaluate::evaluate(&network, &evaluation, &indicatif::ProgressBar::hidden())
}

/// The PoseTrack sequence files of `path`: its `*.json` files in name order when it is a
/// folder (openpifpaf's `annotations/train/*.json`), else the file itself.
fn sequence_files(path: &Path) -> Result<Vec<PathBuf>> {
    if !path.is_dir() {
        return Ok(vec![path.to_owned()]);
    }
    let entries = std::fs::read_dir(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("{}: no .json sequence files", path.display());
    }
    Ok(files)
}

/// openpifpaf's checkpoint name for an epoch: `OUT.epochNNN`.
fn epoch_path(out: &Path, epoch: usize) -> PathBuf {
    suffixed(out, &format!(".epoch{epoch:03}"))
}

fn round(v: f64) -> f64 {
    (v * 1e5).round() / 1e5
}

/// A batch as tensors: the images on the training device, the targets as the loss needs them.
fn tensors(batch: &Batch, heads: &[HeadMeta], device: &Device) -> Result<(Tensor<4>, Vec<HeadTargets>)> {
    let images = Tensor::<4>::from_data(TensorData::new(batch.images.clone(), batch.shape), device);
    let targets = heads
        .iter()
        .zip(&batch.targets)
        .map(|(meta, t)| HeadTargets::new(meta.layout(), t.view(), device))
        .collect::<pifpaf_nn::Result<Vec<_>>>()?;
    Ok((images, targets))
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
