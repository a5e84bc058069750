//! Training (paper Sec. V-C; openpifpaf `network.Trainer`): per batch of images and targets
//! the raw outputs of the heads with targets, the multi-head loss and back-propagation; every
//! `stride_apply` batches (openpifpaf `--stride-apply`, 1 by default) an optimizer step —
//! SGD with Nesterov momentum (or Adam) at the scheduled learning rate — on the gradients
//! summed since the last one, and the parameter average that validation and the saved
//! checkpoints use.

pub mod data_parallel;
pub mod ema;
pub mod run;
pub mod schedule;
pub mod sets;

use std::path::Path;

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::decay::WeightDecayConfig;
use burn::optim::momentum::MomentumConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, SgdConfig};
use burn::tensor::Tensor;

use crate::loss::{HeadTargets, Losses, MultiHeadLoss};
use crate::{Error, Network, Result, Shell};
pub use data_parallel::DataParallel;
pub use ema::Ema;
pub use run::{NetworkSource, TrainingProgress, TrainingRun, TrainingRunConfig, TrainingSummary};
pub use schedule::LrSchedule;
pub use sets::{DataSettings, head_metas, head_ranges};

/// The optimizer's settings, with openpifpaf's CLI names and defaults (the paper's recipe is
/// `--momentum 0.95 --weight-decay 1e-5`).
#[derive(Debug, Clone, PartialEq)]
pub struct OptimizerConfig {
    /// `--momentum`: SGD momentum, Adam's beta1.
    pub momentum: f64,
    /// `--no-nesterov` unsets it.
    pub nesterov: bool,
    /// `--weight-decay`.
    pub weight_decay: f64,
    /// `--adam`: Adam instead of SGD.
    pub adam: bool,
    /// `--beta2`.
    pub beta2: f64,
    /// `--adam-eps`.
    pub adam_eps: f64,
    /// `--clip-grad-value`: clip every element of the (accumulated) gradient to `±value`
    /// after every batch.
    pub clip_grad_value: Option<f64>,
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self {
            momentum: 0.9,
            nesterov: true,
            weight_decay: 0.0,
            adam: false,
            beta2: 0.999,
            adam_eps: 1e-6,
            clip_grad_value: None,
        }
    }
}

impl OptimizerConfig {
    fn init(&self) -> Result<ModuleOptimizer> {
        let valid = (0.0..1.0).contains(&self.momentum)
            && (0.0..1.0).contains(&self.beta2)
            && self.weight_decay >= 0.0
            && self.adam_eps > 0.0
            && self.clip_grad_value.is_none_or(|v| v > 0.0);
        if !valid {
            return Err(Error::Training(format!("invalid optimizer settings {self:?}")));
        }
        // the gradients are clipped as they accumulate (`Accumulate`), not by the optimizer
        let decay = (self.weight_decay > 0.0).then(|| WeightDecayConfig::new(self.weight_decay as f32));
        Ok(if self.adam {
            AdamConfig::new()
                .with_beta_1(self.momentum as f32)
                .with_beta_2(self.beta2 as f32)
                .with_epsilon(self.adam_eps as f32)
                .with_weight_decay(decay)
                .init()
        } else {
            // PyTorch's SGD: no dampening
            let momentum = (self.momentum > 0.0).then_some(MomentumConfig {
                momentum: self.momentum,
                dampening: 0.0,
                nesterov: self.nesterov,
            });
            SgdConfig::new().with_momentum(momentum).with_weight_decay(decay).init()
        })
    }
}

/// Everything a training run is configured with besides data and network.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainConfig {
    /// The optimizer.
    pub optimizer: OptimizerConfig,
    /// The learning-rate schedule.
    pub schedule: LrSchedule,
    /// `--ema`: the decay of the parameter average (0: none).
    pub ema_decay: f64,
    /// `--stride-apply`: an optimizer step every this many batches (at least 1).
    pub stride_apply: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            optimizer: OptimizerConfig::default(),
            schedule: LrSchedule::default(),
            ema_decay: 0.01,
            stride_apply: 1,
        }
    }
}

/// What one step reports.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReport {
    /// The weighted total loss.
    pub loss: f64,
    /// Every head loss, in [`MultiHeadLoss::names`] order; `None` for heads without targets.
    pub head_losses: Vec<Option<f64>>,
    /// The scheduled learning rate of the batch (the step's, when it made one).
    pub lr: f64,
    /// Whether the batch ended with an optimizer step.
    pub applied: bool,
}

/// A network being trained.
pub struct Trainer {
    network: Network,
    optimizer: ModuleOptimizer,
    loss: MultiHeadLoss,
    config: TrainConfig,
    steps_per_epoch: usize,
    step: usize,
    /// Batches of this epoch so far.
    epoch_batch: usize,
    /// The gradients summed since the last optimizer step.
    pending: Option<GradientsParams>,
    ema: Option<Ema>,
}

impl Trainer {
    /// Trains `network`, which must be on an autodiff device and loaded unfolded, with
    /// `loss`; the schedule's epochs last `steps_per_epoch` batches.
    pub fn new(network: Network, loss: MultiHeadLoss, config: TrainConfig, steps_per_epoch: usize) -> Result<Self> {
        if !network.device().is_autodiff() {
            return Err(Error::Training("the network is not on an autodiff device".into()));
        }
        if !(0.0..=1.0).contains(&config.ema_decay) || steps_per_epoch == 0 || config.stride_apply == 0 {
            return Err(Error::Training(format!(
                "EMA decay {}, {steps_per_epoch} batches an epoch or an optimizer step every {} batches",
                config.ema_decay, config.stride_apply
            )));
        }
        let optimizer = config.optimizer.init()?;
        Ok(Self {
            network,
            optimizer,
            loss,
            config,
            steps_per_epoch,
            step: 0,
            epoch_batch: 0,
            pending: None,
            ema: None,
        })
    }

    /// The batches trained so far, which the learning-rate schedule counts (openpifpaf's
    /// scheduler steps every batch, `--stride-apply` or not).
    pub fn step(&self) -> usize {
        self.step
    }

    /// The loss.
    pub fn loss(&self) -> &MultiHeadLoss {
        &self.loss
    }

    /// The network, with its current (not averaged) parameters.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Starts an epoch: the parameter average restarts (openpifpaf's `ema_restore`), gradients
    /// not yet applied are dropped (its `optimizer.zero_grad()`) and the batches count from 0.
    pub fn start_epoch(&mut self) {
        self.ema = None;
        self.pending = None;
        self.epoch_batch = 0;
    }

    /// Trains on `images` and their `targets`, one per head, `None` for the heads of other
    /// datasets (their outputs are not computed and they get no gradient). As openpifpaf's
    /// `Trainer.train`, the gradient of the batch is added to those since the last optimizer
    /// step (summed, not averaged), clipped by `--clip-grad-value`, and applied when the
    /// batch's index in the epoch is a multiple of `stride_apply` (the first batch of an epoch
    /// always): the optimizer step at the batch's scheduled learning rate, then the average.
    ///
    /// # Shapes
    /// - `images`: `[batch, 3, height, width]`, normalized; for a tracking network
    ///   `[2 batch, ...]`, frame pairs ([`Shell::forward_raw`])
    pub fn train_step(&mut self, images: Tensor<4>, targets: &[Option<HeadTargets>]) -> Result<StepReport> {
        let losses = self.losses(images, targets)?;
        Ok(self.apply(losses))
    }

    /// The first half of [`train_step`](Self::train_step): the forward pass and the losses,
    /// with the current parameters.
    fn losses(&self, images: Tensor<4>, targets: &[Option<HeadTargets>]) -> Result<Losses> {
        self.check_batch(&images, targets)?;
        let images = images.to_device(&self.network.device());
        let mask: Vec<bool> = targets.iter().map(Option::is_some).collect();
        let outputs = self.network.shell.forward_raw(images, Some(&mask));
        self.loss.forward(outputs, targets)
    }

    /// The second half of [`train_step`](Self::train_step): back-propagation, the gradients'
    /// accumulation and, when due, the optimizer step and the average.
    fn apply(&mut self, losses: Losses) -> StepReport {
        let lr = self.config.schedule.lr(self.step, self.steps_per_epoch);
        let grads = GradientsParams::from_grads(losses.total.backward(), &self.network.shell);
        let mut accumulate = Accumulate {
            sum: self.pending.take().unwrap_or_default(),
            new: grads,
            clip: self.config.optimizer.clip_grad_value,
        };
        self.network.shell.visit(&mut accumulate);
        let applied = self.epoch_batch.is_multiple_of(self.config.stride_apply);
        if applied {
            self.network.shell = self.optimizer.step(lr, self.network.shell.clone(), accumulate.sum);
            if self.config.ema_decay > 0.0 {
                match &mut self.ema {
                    Some(ema) => ema.update(&self.network.shell),
                    None => self.ema = Some(Ema::new(&self.network.shell, self.config.ema_decay)),
                }
            }
        } else {
            self.pending = Some(accumulate.sum);
        }
        self.step += 1;
        self.epoch_batch += 1;
        StepReport { loss: losses.total_value, head_losses: losses.values, lr, applied }
    }

    /// The losses of a batch without training (validation), with the averaged parameters;
    /// `None` targets as in [`train_step`](Self::train_step).
    pub fn val_step(&self, images: Tensor<4>, targets: &[Option<HeadTargets>]) -> Result<StepReport> {
        self.check_batch(&images, targets)?;
        let shell = self.averaged();
        let images = images.to_device(&self.network.device());
        let mask: Vec<bool> = targets.iter().map(Option::is_some).collect();
        let losses = self.loss.forward(shell.forward_raw(images, Some(&mask)), targets)?;
        Ok(StepReport { loss: losses.total_value, head_losses: losses.values, lr: 0.0, applied: false })
    }

    /// Images for the targets' batch: as many, or twice as many frames for a tracking network.
    fn check_batch(&self, images: &Tensor<4>, targets: &[Option<HeadTargets>]) -> Result<()> {
        let frames = if self.network.shell.tcaf().is_some() { 2 } else { 1 };
        let [n, ..] = images.dims();
        match targets.iter().flatten().next() {
            Some(t) if t.batch_size() * frames != n => Err(Error::Training(format!(
                "{n} images for a batch of {} targets{}",
                t.batch_size(),
                if frames == 2 { " (a tracking network takes frame pairs)" } else { "" }
            ))),
            _ => Ok(()),
        }
    }

    /// The modules with the averaged parameters (the current ones without an average).
    pub fn averaged(&self) -> Shell {
        match &self.ema {
            Some(ema) => ema.apply(self.network.shell.clone()),
            None => self.network.shell.clone(),
        }
    }

    /// Writes the averaged network to `path` in pifpaf's own format, atomically: what
    /// `pifpaf predict --checkpoint` loads.
    pub fn save(&self, path: &Path) -> Result<()> {
        Ok(self.network.to_saved(&self.averaged(), path)?.save_safetensors(path)?)
    }

    /// Writes what a resumed run needs, between epochs (when the average restarts anyway):
    /// the current parameters and BatchNorm statistics to `path` (pifpaf's format, from which
    /// [`Network::from_checkpoint`] rebuilds the network with the same parameter ids) and the
    /// optimizer state to `optimizer` (burn's burnpack record), each atomically.
    pub fn save_state(&self, path: &Path, optimizer: &Path) -> Result<()> {
        self.network.to_saved(&self.network.shell, path)?.save_safetensors(path)?;
        let bytes = self.optimizer.into_bytes().map_err(|e| {
            Error::Training(format!("{}: cannot encode the optimizer state: {e:?}", optimizer.display()))
        })?;
        Ok(pifpaf::atomic::write(optimizer, &bytes)?)
    }

    /// Continues from a state [`save_state`](Self::save_state) wrote after `step` steps; the
    /// trainer's network must have been loaded from its `path`.
    pub fn restore(&mut self, optimizer: &Path, step: usize) -> Result<()> {
        let fail = |reason: String| Error::Training(format!("{}: {reason}", optimizer.display()));
        let bytes = pifpaf::limits::read(optimizer, pifpaf::limits::MAX_NETWORK_BYTES)?;
        let state = self
            .optimizer
            .clone()
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
            .map_err(|e| fail(format!("{e:?}")))?;
        self.optimizer = state;
        self.step = step;
        self.start_epoch();
        Ok(())
    }
}

/// Adds the gradients `new` to `sum`, parameter by parameter, each then clipped to `±clip`
/// (openpifpaf's `clip_grad_value_` after every backward pass, on the gradients accumulated so
/// far).
struct Accumulate {
    sum: GradientsParams,
    new: GradientsParams,
    clip: Option<f64>,
}

impl ModuleVisitor for Accumulate {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let summed = match (self.sum.remove::<D>(param.id), self.new.remove::<D>(param.id)) {
            (Some(a), Some(b)) => a + b,
            (Some(g), None) | (None, Some(g)) => g,
            (None, None) => return,
        };
        let clipped = match self.clip {
            Some(v) => summed.clamp(-v, v),
            None => summed,
        };
        self.sum.register::<D>(param.id, clipped);
    }
}
