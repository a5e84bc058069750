//! A whole training run (openpifpaf `python -m openpifpaf.train`): the network from scratch, from
//! a checkpoint or from the run it resumes; the datasets' batches alternating as openpifpaf's
//! `MultiLoader` draws them; the epoch loop with the JSON-lines log `OUT.log` (`config`,
//! `train`, `train-epoch` and `val-epoch` lines as openpifpaf's); `OUT.epochNNN` after every
//! epoch (the averaged network) and `OUT` at the end; validation every `val_interval` epochs,
//! with the COCO AP of the averaged network when asked; and what resuming needs after every
//! epoch (`OUT.state.json` and the files it names), the previous epoch's removed.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use pifpaf::dataset::multi::{DatasetWeights, TrainingSet, schedule};
use pifpaf::headmeta::HeadMeta;
use serde_json::json;

use super::sets::{DataSettings, Part, head_metas, head_ranges, loaders, next_batch};
use super::{DataParallel, StepReport, TrainConfig};
use crate::factory::HeadConsolidation;
use crate::loss::{LossConfig, MultiHeadLoss};
use crate::{
    Device, DeviceName, Error, Evaluated, Evaluator, EvaluatorConfig, LoadOptions, Network, Result, RunSetting,
    factory, zoo,
};
use pifpaf::checkpoint::saved::SavedModel;

/// Where a run's network comes from (a resumed run's comes from its state instead).
#[derive(Debug, Clone, PartialEq)]
pub enum NetworkSource {
    /// A new network of this base network (`shufflenetv2k16`, ..., `shufflenetv2k-mini`) with
    /// every dataset's heads, in order (openpifpaf's `MultiDataModule.head_metas`).
    Scratch(String),
    /// A checkpoint to fine-tune (openpifpaf `.pkl` or pifpaf `.safetensors`, a published
    /// name or a URL, fetched on first use), its heads consolidated with the datasets' as
    /// [`TrainingRunConfig::head_consolidation`] says.
    Checkpoint(String),
}

/// A training run's settings, with openpifpaf's defaults where it has them.
#[derive(Debug, Clone)]
pub struct TrainingRunConfig {
    /// The datasets, each with its data settings: one network with every dataset's heads, each
    /// batch from one dataset.
    pub sets: Vec<(TrainingSet, DataSettings)>,
    /// The share of the batches of each dataset.
    pub weights: DatasetWeights,
    /// The network.
    pub network: NetworkSource,
    /// What a checkpoint's heads become for the datasets' heads (openpifpaf's
    /// `--head-consolidation`, `filter_and_extend` by default: the heads of the same dataset
    /// and name kept, fresh ones for the others).
    pub head_consolidation: HeadConsolidation,
    /// The largest synthetic camera shift between the frames of a `cocokpst` pair, in pixels.
    pub max_shift: f64,
    /// Epochs.
    pub epochs: usize,
    /// Batches per epoch at most (all by default).
    pub train_batches: Option<usize>,
    /// Validation batches at most.
    pub val_batches: Option<usize>,
    /// Validate every this many epochs.
    pub val_interval: usize,
    /// Also score the averaged network's COCO AP on the first dataset's validation images at
    /// each validation, as the [`Evaluator`] does (single-image networks).
    pub val_coco_ap: bool,
    /// Images per batch and device.
    pub batch_size: usize,
    /// The devices: one, or several CUDA devices for data-parallel training.
    pub devices: Vec<DeviceName>,
    /// The optimizer, the schedule, the average and the stride.
    pub train: TrainConfig,
    /// The loss weight of every head component, when not the defaults.
    pub lambdas: Option<Vec<f64>>,
    /// Seed of the initialization, the data order and the augmentations.
    pub seed: u64,
    /// Where the run writes: `OUT.epochNNN`, `OUT`, `OUT.log`, `OUT.state.json`.
    pub out: PathBuf,
    /// Continue the run that writes to `out` from its last finished epoch (parameters,
    /// optimizer state, step and data order as they were), given the same settings.
    pub resume: bool,
    /// What the log's `config` line records as `args` (openpifpaf writes its command line).
    pub log_args: String,
}

impl TrainingRunConfig {
    /// A run of `sets` from scratch on a `shufflenetv2k16`, on `device`, writing to `out`, with
    /// openpifpaf's defaults: one epoch, batches of 8, validation every epoch, seed 0.
    pub fn new(sets: Vec<(TrainingSet, DataSettings)>, device: DeviceName, out: PathBuf) -> Result<Self> {
        let weights = DatasetWeights::new(&[], sets.len())?;
        Ok(Self {
            sets,
            weights,
            network: NetworkSource::Scratch("shufflenetv2k16".into()),
            head_consolidation: HeadConsolidation::default(),
            max_shift: 30.0,
            epochs: 1,
            train_batches: None,
            val_batches: None,
            val_interval: 1,
            val_coco_ap: false,
            batch_size: 8,
            devices: vec![device],
            train: TrainConfig::default(),
            lambdas: None,
            seed: 0,
            out,
            resume: false,
            log_args: String::new(),
        })
    }

    /// The datasets' names joined by `-` (openpifpaf's `--dataset a-b`).
    fn dataset_name(&self) -> String {
        self.sets.iter().map(|(set, _)| set.name()).collect::<Vec<_>>().join("-")
    }
}

/// What a run reports as it goes, for a progress display.
#[derive(Debug)]
pub enum TrainingProgress<'a> {
    /// An epoch (0-based) of `epochs` begins.
    Epoch {
        /// The epoch.
        epoch: usize,
        /// The run's epochs.
        epochs: usize,
    },
    /// A training step is done.
    Step {
        /// The step's report (loss, learning rate, head losses).
        report: &'a StepReport,
    },
    /// The averaged network was scored at the end of an epoch (1-based) with the COCO AP
    /// (`val_coco_ap`).
    CocoAp {
        /// The epoch.
        epoch: usize,
        /// The scores.
        evaluated: &'a Evaluated,
    },
}

/// A run's result.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingSummary {
    /// The network of the last epoch: `out`.
    pub checkpoint: PathBuf,
    /// The training steps (batches) since the start of the run, resumed ones included.
    pub steps: usize,
}

/// A training run ready to go: the data opened, the network built or restored.
pub struct TrainingRun {
    config: TrainingRunConfig,
    parts: Vec<Part>,
    heads: Vec<HeadMeta>,
    /// The dataset of each batch of an epoch.
    order: Vec<usize>,
    trainer: DataParallel,
    first_epoch: usize,
}

impl TrainingRun {
    /// Opens the datasets, builds (or restores) the network, the loss and the trainer.
    pub fn new(config: TrainingRunConfig) -> Result<Self> {
        if config.batch_size == 0 || config.epochs == 0 || config.val_interval == 0 || config.train.stride_apply == 0 {
            return Err(Error::unfit(RunSetting::Counts, "must be at least 1"));
        }
        if config.sets.is_empty() || config.weights.values().len() != config.sets.len() {
            return Err(Error::unfit(RunSetting::Dataset, "no datasets, or not one weight each"));
        }
        DataParallel::check_devices(&config.devices)?;
        let device = config.devices[0].device()?.autodiff();
        // the batch of a step, split among the devices
        let step_batch = config.batch_size * config.devices.len();
        let resumed = config.resume.then(|| State::read(&config.out)).transpose()?;
        let unfolded = LoadOptions { fold_batchnorm: false };
        // openpifpaf's `MultiDataModule.head_metas`: every dataset's heads, in order
        let mut metas = Vec::new();
        for (set, data) in &config.sets {
            metas.extend(head_metas(*set, data)?);
        }
        let network = match (&resumed, &config.network) {
            (Some(state), _) => Network::from_checkpoint(&state.params, &device, unfolded)?,
            (None, NetworkSource::Checkpoint(checkpoint)) => {
                let saved = SavedModel::open(&zoo::resolve(checkpoint, &mut |_, _| {})?)?;
                let (strategy, seed) = (config.head_consolidation, config.seed);
                Network::from_saved(
                    factory::consolidate_heads(saved, &metas, strategy, seed, &config.out)?,
                    &device,
                    unfolded,
                )?
            }
            (None, NetworkSource::Scratch(basenet)) => {
                let saved = factory::from_scratch(basenet, &metas, config.seed, &config.out)?;
                Network::from_saved(saved, &device, unfolded)?
            }
        };
        let heads = network.heads.clone();
        let sets: Vec<TrainingSet> = config.sets.iter().map(|(set, _)| *set).collect();
        let ranges = head_ranges(&heads, &sets)?;
        let parts = config
            .sets
            .iter()
            .zip(ranges)
            .map(|((set, data), range)| Part::open(*set, data.clone(), &heads, range, config.max_shift))
            .collect::<Result<Vec<_>>>()?;
        let mut batches = Vec::with_capacity(parts.len());
        for part in &parts {
            let n = part.train.len() / step_batch;
            if n == 0 {
                let reason =
                    format!("{}: {} training images make no batch of {step_batch}", part.set, part.train.len());
                return Err(Error::unfit(RunSetting::BatchSize, reason));
            }
            batches.push(n);
        }
        let mut order = schedule(&batches, &config.weights);
        order.truncate(config.train_batches.unwrap_or(usize::MAX));
        let steps_per_epoch = order.len();
        if steps_per_epoch == 0 {
            return Err(Error::unfit(RunSetting::TrainBatches, "0: no batch to train"));
        }

        let mut losses = Vec::new();
        for part in &parts {
            losses.extend(part.losses(&heads)?);
        }
        let loss = MultiHeadLoss::new(LossConfig::default(), losses, config.lambdas.clone())?;
        let mut trainer = DataParallel::new(network, loss, config.train.clone(), steps_per_epoch, &config.devices)?;
        let mut first_epoch = 0;
        if let Some(state) = &resumed {
            state.check(&config, steps_per_epoch)?;
            trainer.restore(&state.optimizer, state.step)?;
            first_epoch = state.epoch;
        }
        Ok(Self { config, parts, heads, order, trainer, first_epoch })
    }

    /// The training steps of an epoch.
    pub fn steps_per_epoch(&self) -> usize {
        self.order.len()
    }

    /// The epoch the run starts at: 0, or the epochs a resumed run had finished.
    pub fn first_epoch(&self) -> usize {
        self.first_epoch
    }

    /// The settings.
    pub fn config(&self) -> &TrainingRunConfig {
        &self.config
    }

    /// Trains the remaining epochs, reporting to `progress`, and writes `out`.
    pub fn run(&mut self, progress: &mut dyn FnMut(TrainingProgress<'_>)) -> Result<TrainingSummary> {
        let config = &self.config;
        let steps_per_epoch = self.order.len();
        let step_batch = config.batch_size * config.devices.len();
        let mut log = Log::open(&config.out, config.resume)?;
        let names = self.trainer.main().loss().names();
        log.write(&json!({"type": "config", "field_names": names, "resumed_at_epoch": self.first_epoch, "args": config.log_args}))?;
        let devices = self.trainer.devices();
        let n_losses = self.trainer.main().loss().names().len();
        for epoch in self.first_epoch..config.epochs {
            progress(TrainingProgress::Epoch { epoch, epochs: config.epochs });
            self.trainer.start_epoch();
            let started = Instant::now();
            let mut means = Means::new(n_losses);
            let mut last = Instant::now();
            let (parts, order) = (&self.parts, &self.order);
            let mut loaders = loaders(parts, order, |part| Some(&part.train), (step_batch, config.seed), epoch, true);
            for (i, &d) in order.iter().enumerate() {
                let batch = next_batch(&mut loaders[d], &parts[d])?;
                let data_time = last.elapsed().as_secs_f64();
                let shards = batch.split(devices.len())?;
                let shards = shards
                    .iter()
                    .zip(&devices)
                    .map(|(shard, device)| parts[d].tensors(shard, &self.heads, device))
                    .collect::<Result<Vec<_>>>()?;
                let report = self.trainer.train_step(shards)?;
                means.add(&report);
                log.write(&json!({
                    "type": "train", "epoch": epoch, "batch": i, "n_batches": steps_per_epoch,
                    "time": round(last.elapsed().as_secs_f64()), "data_time": round(data_time),
                    "lr": report.lr, "loss": round(report.loss), "head_losses": rounded(&report.head_losses),
                    "dataset": parts[d].set.name(), "optimizer_step": report.applied,
                }))?;
                progress(TrainingProgress::Step { report: &report });
                last = Instant::now();
            }
            let checkpoint = epoch_path(&config.out, epoch + 1);
            self.trainer.main().save(&checkpoint)?;
            log.write(&json!({
                "type": "train-epoch", "epoch": epoch + 1, "loss": round(means.total / steps_per_epoch as f64),
                "head_losses": means.heads(), "time": round(started.elapsed().as_secs_f64()),
                "checkpoint": checkpoint.display().to_string(),
            }))?;
            if (epoch + 1) % config.val_interval == 0 && parts.iter().any(|p| p.val.is_some()) {
                let mut line = self.validate(step_batch, epoch, &devices[0])?;
                line["epoch"] = json!(epoch + 1);
                let first = &self.parts[0];
                if config.val_coco_ap
                    && let Some((annotations, image_dir)) = &first.data.val
                {
                    let network = Network::from_checkpoint(&checkpoint, &devices[0], LoadOptions::default())?;
                    if network.shell.tcaf().is_some() {
                        let reason = "for single-image networks (a tracking network is evaluated on sequences)";
                        return Err(Error::unfit(RunSetting::ValCocoAp, reason));
                    }
                    let eval_config = EvaluatorConfig {
                        annotations: annotations.to_owned(),
                        image_dir: image_dir.to_owned(),
                        min_kp_anns: first.data.min_kp_anns,
                        dense_connections: first.data.dense,
                        ..EvaluatorConfig::new(first.set.dataset())?
                    };
                    let evaluated = Evaluator::new(network, &eval_config)?.evaluate(&mut |_, _| {})?;
                    line["coco_stats"] = json!(evaluated.stats);
                    line["coco_text_labels"] = json!(evaluated.names);
                    progress(TrainingProgress::CocoAp { epoch: epoch + 1, evaluated: &evaluated });
                }
                log.write(&line)?;
            }
            // after the validation, which updates the BatchNorm statistics (as openpifpaf's, in
            // training mode): a resumed run goes on from where this one would
            let state = State {
                epoch: epoch + 1,
                step: self.trainer.main().step(),
                steps_per_epoch,
                seed: config.seed,
                dataset: Some(config.dataset_name()),
                stride_apply: Some(config.train.stride_apply),
                params: suffixed(&checkpoint, ".state"),
                optimizer: suffixed(&checkpoint, ".optim"),
            };
            self.trainer.main().save_state(&state.params, &state.optimizer)?;
            state.write(&config.out)?;
            if epoch > 0 {
                let previous = epoch_path(&config.out, epoch);
                let _ = std::fs::remove_file(suffixed(&previous, ".state"));
                let _ = std::fs::remove_file(suffixed(&previous, ".optim"));
            }
        }
        std::fs::copy(epoch_path(&config.out, config.epochs), &config.out)
            .map_err(|e| pifpaf::Error::io(&config.out, e))?;
        Ok(TrainingSummary { checkpoint: config.out.clone(), steps: self.trainer.main().step() })
    }

    /// The validation losses of the averaged network on the datasets with validation data,
    /// their batches alternating as in training (openpifpaf's `MultiDataModule.val_loader`), at
    /// most `val_batches` of them: a `val-epoch` log line.
    fn validate(&self, batch_size: usize, epoch: usize, device: &Device) -> Result<serde_json::Value> {
        let (parts, trainer) = (&self.parts, self.trainer.main());
        let started = Instant::now();
        let validated: Vec<usize> = (0..parts.len()).filter(|&i| parts[i].val.is_some()).collect();
        let shares: Vec<f64> = validated.iter().map(|&i| self.config.weights.values()[i]).collect();
        let batches: Vec<usize> =
            validated.iter().map(|&i| parts[i].val.as_ref().map_or(0, |v| v.len() / batch_size)).collect();
        let weights = DatasetWeights::new(&shares, shares.len())?;
        let mut order: Vec<usize> = schedule(&batches, &weights).into_iter().map(|k| validated[k]).collect();
        order.truncate(self.config.val_batches.unwrap_or(usize::MAX));
        let seed = self.config.seed;
        let mut loaders = loaders(parts, &order, |part| part.val.as_ref(), (batch_size, seed), epoch, false);
        let mut means = Means::new(trainer.loss().names().len());
        for &d in &order {
            let batch = next_batch(&mut loaders[d], &parts[d])?;
            let (images, targets) = parts[d].tensors(&batch, &self.heads, device)?;
            means.add(&trainer.val_step(images, &targets)?);
        }
        let n = order.len().max(1) as f64;
        Ok(json!({
            "type": "val-epoch", "loss": round(means.total / n), "head_losses": means.heads(),
            "time": round(started.elapsed().as_secs_f64()),
        }))
    }
}

/// What resuming reads: the last finished epoch and where its state is.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct State {
    epoch: usize,
    step: usize,
    steps_per_epoch: usize,
    seed: u64,
    /// The datasets of the run (absent from the states of older runs).
    #[serde(default)]
    dataset: Option<String>,
    /// The stride of the run (absent from the states of older runs).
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
        let text = pifpaf::limits::read_to_string(&path, pifpaf::limits::MAX_SMALL_JSON_BYTES).map_err(|e| {
            Error::unfit(
                RunSetting::Resume,
                format!("cannot read {} (no finished epoch to resume from?): {e}", path.display()),
            )
        })?;
        serde_json::from_str(&text)
            .map_err(|e| Error::unfit(RunSetting::Resume, format!("{} is malformed: {e}", path.display())))
    }

    /// Fails unless `config` continues this run.
    fn check(&self, config: &TrainingRunConfig, steps_per_epoch: usize) -> Result<()> {
        if self.steps_per_epoch != steps_per_epoch || self.seed != config.seed {
            return Err(Error::unfit(
                RunSetting::Resume,
                format!(
                    "the run had {} steps an epoch and seed {}, these settings give {steps_per_epoch} and {}",
                    self.steps_per_epoch, self.seed, config.seed
                ),
            ));
        }
        let name = config.dataset_name();
        let run = (self.dataset.as_deref().unwrap_or(&name), self.stride_apply.unwrap_or(config.train.stride_apply));
        if run != (name.as_str(), config.train.stride_apply) {
            let reason = format!("the run had dataset {} and stride {}, give the same", run.0, run.1);
            return Err(Error::unfit(RunSetting::Resume, reason));
        }
        if self.epoch >= config.epochs {
            let reason = format!("{} epochs are done already; ask for more epochs", self.epoch);
            return Err(Error::unfit(RunSetting::Resume, reason));
        }
        Ok(())
    }

    /// Writes the state file atomically, after the files it names.
    fn write(&self, out: &Path) -> Result<()> {
        let path = Self::path(out);
        let text = serde_json::to_string(self).map_err(|e| pifpaf::Error::json(&path, e))?;
        Ok(pifpaf::atomic::write(&path, text.as_bytes())?)
    }
}

/// `path` with `suffix` appended to its file name.
fn suffixed(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(suffix);
    PathBuf::from(name)
}

/// openpifpaf's checkpoint name for an epoch: `OUT.epochNNN`.
pub fn epoch_path(out: &Path, epoch: usize) -> PathBuf {
    suffixed(out, &format!(".epoch{epoch:03}"))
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
            .map_err(|e| pifpaf::Error::io(&path, e))?;
        Ok(Self { file: std::io::BufWriter::new(file), path })
    }

    fn write(&mut self, value: &serde_json::Value) -> Result<()> {
        writeln!(self.file, "{value}")
            .and_then(|()| self.file.flush())
            .map_err(|e| pifpaf::Error::io(&self.path, e))?;
        Ok(())
    }
}
