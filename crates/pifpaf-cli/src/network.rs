//! The network flags shared by `fields`, `predict` and `bench forward`, and loading the
//! network they name.

use std::path::PathBuf;

use anyhow::Result;
use pifpaf_nn::{Device, LoadOptions, Network};

/// Which checkpoint to run.
#[derive(Debug, Clone, clap::Args)]
pub struct NetworkArgs {
    /// An openpifpaf checkpoint file (.pkl).
    #[arg(long)]
    pub checkpoint: PathBuf,
}

impl NetworkArgs {
    /// Loads the checkpoint for inference (BatchNorm folded) on the default device.
    pub fn load(&self) -> Result<Network> {
        let started = std::time::Instant::now();
        let network = Network::from_checkpoint(&self.checkpoint, &Device::default(), LoadOptions::default())?;
        tracing::info!("loaded {} in {:.2?}", self.checkpoint.display(), started.elapsed());
        Ok(network)
    }
}
