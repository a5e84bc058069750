//! Data-parallel training (openpifpaf's `--ddp`, PyTorch's `DistributedDataParallel`; the
//! paper trains on two GPUs): one replica of the network per device, each on its own share of
//! every batch. burn averages the replicas' gradients with a collective all-reduce while they
//! back-propagate (`burn::tensor::distributed`: parameters marked distributed, a
//! `DistributedContext` over the devices — what burn-train's DDP strategy does), so every
//! replica takes the same optimizer step from the same parameters and they stay equal.
//!
//! As with openpifpaf's `--ddp --no-sync-batchnorm`, each replica keeps its own BatchNorm
//! statistics; the first replica's parameters, statistics and average are what validation and
//! the checkpoints use. On one device this is the plain [`Trainer`].

use std::panic::AssertUnwindSafe;
use std::sync::Barrier;
use std::sync::atomic::{AtomicBool, Ordering};

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::distributed::{DistributedConfig, DistributedContext, ReduceOperation};
use burn::tensor::{Device, Tensor};

use super::{StepReport, TrainConfig, Trainer};
use crate::loss::{HeadTargets, MultiHeadLoss};
use crate::{DeviceName, Error, Network, Result};

/// One share of a batch: the images and, per head, the targets (see [`Trainer::train_step`]).
pub type Shard = (Tensor<4>, Vec<Option<HeadTargets>>);

/// The replicas of a network being trained on several devices.
pub struct DataParallel {
    /// The first is the main replica.
    replicas: Vec<Trainer>,
    /// Keeps burn's gradient-synchronization server alive while the replicas train.
    _context: Option<DistributedContext>,
}

impl DataParallel {
    /// Trains `network` (loaded unfolded, on any device) on `devices`, one replica each, with
    /// `loss` and `config` as [`Trainer::new`]. Several devices need burn's collective
    /// operations ([`DeviceName::has_collectives`]): CUDA devices.
    pub fn new(
        network: Network,
        loss: MultiHeadLoss,
        config: TrainConfig,
        steps_per_epoch: usize,
        devices: &[DeviceName],
    ) -> Result<Self> {
        Self::check_devices(devices)?;
        let several = devices.len() > 1;
        let devices = devices.iter().map(|d| d.device().map(Device::autodiff)).collect::<Result<Vec<_>>>()?;
        let context = several.then(|| {
            DistributedContext::init(devices.clone(), DistributedConfig { all_reduce_op: ReduceOperation::Mean })
        });
        let mut replicas = Vec::with_capacity(devices.len());
        for (i, device) in devices.iter().enumerate() {
            let mut replica = network.clone();
            replica.shell = replica.shell.fork(device);
            if several {
                replica.shell = replica.shell.map(&mut Distributed);
            }
            replica.device = device.clone();
            // one parameter average, the main replica's
            let config = TrainConfig { ema_decay: if i == 0 { config.ema_decay } else { 0.0 }, ..config.clone() };
            replicas.push(Trainer::new(replica, loss.clone(), config, steps_per_epoch)?);
        }
        Ok(Self { replicas, _context: context })
    }

    /// Whether [`new`](Self::new) can train on `devices`, without building anything (to fail
    /// before the data loads).
    pub fn check_devices(devices: &[DeviceName]) -> Result<()> {
        if devices.is_empty() {
            return Err(Error::Device("no device to train on".into()));
        }
        if devices.len() > 1
            && let Some(name) = devices.iter().find(|d| !d.has_collectives())
        {
            let list = devices.iter().map(ToString::to_string).collect::<Vec<_>>().join(",");
            return Err(Error::Device(format!(
                "devices {list}: data-parallel training all-reduces the gradients with burn's collective \
                 operations, which burn 0.22 has only between CUDA devices ({name} has none); train on one \
                 device, or on CUDA devices with a pifpaf built with `--features cuda`"
            )));
        }
        devices.iter().try_for_each(|d| d.device().map(drop))
    }

    /// The main replica: its network, its average, validation and saving.
    pub fn main(&self) -> &Trainer {
        &self.replicas[0]
    }

    /// The devices of the replicas, where each one's shard of a batch goes (without autodiff:
    /// data).
    pub fn devices(&self) -> Vec<Device> {
        self.replicas.iter().map(|r| r.network.device().inner()).collect()
    }

    /// Starts an epoch on every replica ([`Trainer::start_epoch`]).
    pub fn start_epoch(&mut self) {
        self.replicas.iter_mut().for_each(Trainer::start_epoch);
    }

    /// Continues every replica from the optimizer state a run saved ([`Trainer::restore`]).
    pub fn restore(&mut self, optimizer: &std::path::Path, step: usize) -> Result<()> {
        self.replicas.iter_mut().try_for_each(|r| r.restore(optimizer, step))
    }

    /// Trains every replica on its shard, one shard per device in [`devices`](Self::devices)
    /// order, all of the same heads. The shards' losses come first, on every replica at once;
    /// only when all are finite do the replicas back-propagate (the all-reduce waits for every
    /// one of them). The report's losses are the replicas' mean (openpifpaf's `reduce_loss`).
    pub fn train_step(&mut self, shards: Vec<Shard>) -> Result<StepReport> {
        if shards.len() != self.replicas.len() {
            return Err(Error::Training(format!("{} shards for {} devices", shards.len(), self.replicas.len())));
        }
        let heads = |targets: &[Option<HeadTargets>]| targets.iter().map(Option::is_some).collect::<Vec<_>>();
        if shards.iter().any(|(_, t)| heads(t) != heads(&shards[0].1)) {
            return Err(Error::Training("the shards of a batch have targets for different heads".into()));
        }
        if let [replica] = self.replicas.as_mut_slice() {
            let (images, targets) = shards.into_iter().next().ok_or_else(|| Error::Training("no shard".into()))?;
            return replica.train_step(images, &targets);
        }
        let barrier = Barrier::new(self.replicas.len());
        let failed = AtomicBool::new(false);
        let reports = std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .replicas
                .iter_mut()
                .zip(shards)
                .map(|(replica, (images, targets))| {
                    let (barrier, failed) = (&barrier, &failed);
                    scope.spawn(move || {
                        // a panic (out of device memory, say) must still reach the barrier
                        let losses = std::panic::catch_unwind(AssertUnwindSafe(|| replica.losses(images, &targets)))
                            .unwrap_or_else(|_| Err(Error::Training("the forward pass panicked".into())));
                        failed.fetch_or(losses.is_err(), Ordering::SeqCst);
                        barrier.wait();
                        match losses {
                            Err(e) => Err(e),
                            Ok(_) if failed.load(Ordering::SeqCst) => {
                                Err(Error::Training("another device's shard failed".into()))
                            }
                            Ok(losses) => Ok(replica.apply(losses)),
                        }
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|_| Err(Error::Training("a replica's thread panicked".into()))))
                .collect::<Vec<_>>()
        });
        // the shard's own error before "another device's shard failed"
        let mut reports = reports.into_iter().collect::<Vec<_>>();
        reports.sort_by_key(|r| matches!(r, Err(Error::Training(m)) if m.starts_with("another")));
        let reports = reports.into_iter().collect::<Result<Vec<_>>>()?;
        Ok(mean(&reports))
    }
}

/// The replicas' losses averaged, each head's over the replicas that computed it; the
/// schedule's rate and step as the main replica's (all take the same).
fn mean(reports: &[StepReport]) -> StepReport {
    let n = reports.len() as f64;
    let head_losses = (0..reports[0].head_losses.len())
        .map(|i| {
            let values: Vec<f64> = reports.iter().filter_map(|r| r.head_losses[i]).collect();
            (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
        })
        .collect();
    StepReport {
        loss: reports.iter().map(|r| r.loss).sum::<f64>() / n,
        head_losses,
        lr: reports[0].lr,
        applied: reports[0].applied,
    }
}

/// Marks every parameter for gradient synchronization under its own id (burn-train's
/// `ModuleSharder`): the replicas' copies of a parameter share the id, so burn all-reduces them
/// together.
struct Distributed;

impl ModuleMapper for Distributed {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, tensor, mapper) = param.consume();
        Param::from_mapped_value(id, tensor.set_distributed(id), mapper)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(loss: f64, heads: [Option<f64>; 2]) -> StepReport {
        StepReport { loss, head_losses: heads.to_vec(), lr: 0.1, applied: true }
    }

    #[test]
    fn reports_average_over_the_replicas_that_computed_each_loss() {
        let mean = mean(&[report(1.0, [Some(2.0), None]), report(3.0, [Some(4.0), None])]);
        assert_eq!(mean.loss, 2.0);
        assert_eq!(mean.head_losses, [Some(3.0), None]);
        assert_eq!((mean.lr, mean.applied), (0.1, true));
    }
}
