//! The network flags shared by `fields`, `predict`, `video`, `eval` and `bench forward`, and
//! loading the network they name on the device they name.

use anyhow::{Result, anyhow};
use indicatif::{ProgressBar, ProgressStyle};
use pifpaf_nn::{Device, DeviceName, Error, HeadKind, LoadOptions, Network, zoo};

/// Which checkpoint to run.
#[derive(Debug, Clone, clap::Args)]
pub struct NetworkArgs {
    /// A published checkpoint's name (fetched once into torch hub's cache), a URL, a local
    /// openpifpaf checkpoint file (.pkl), or a network converted by `pifpaf convert`
    /// (.safetensors).
    #[arg(long, default_value = "shufflenetv2k16")]
    pub checkpoint: String,
    /// The device to run the network on: `auto` (the first GPU of the backends built in, else
    /// the CPU), `cpu`, `cuda` / `cuda:N` (`--features cuda`), `vulkan` / `vulkan:N`
    /// (`--features vulkan`), `wgpu` / `wgpu:N` (`--features wgpu`), `tch` / `tch-cuda:N`
    /// (`--features tch`); `pifpaf devices` lists this machine's.
    #[arg(long, default_value = "auto")]
    pub device: String,
}

impl NetworkArgs {
    /// Resolves the checkpoint (downloading it with a progress bar if needed) and loads it for
    /// inference (BatchNorm folded) on `--device`.
    pub fn load(&self, quiet: bool) -> Result<Network> {
        let device = self.device()?;
        let path = self.resolve(quiet)?;
        let started = std::time::Instant::now();
        let network = Network::from_checkpoint(&path, &device, LoadOptions::default())?;
        tracing::info!("loaded {} in {:.2?}", path.display(), started.elapsed());
        Ok(network)
    }

    /// The device `--device` names.
    pub fn device(&self) -> Result<Device> {
        Ok(self.device.parse::<DeviceName>()?.device()?)
    }

    /// The local file of the checkpoint, downloaded with a progress bar if needed.
    pub fn resolve(&self, quiet: bool) -> Result<std::path::PathBuf> {
        resolve_checkpoint(&self.checkpoint, quiet)
    }
}

/// A library error with the flag behind it, where it has one: `--dense-connections` asking for
/// a head the checkpoint lacks, a `--batch-size` without the `--long-edge` it needs.
pub fn flagged(err: Error) -> anyhow::Error {
    let flag = match &err {
        Error::MissingHead { kind: HeadKind::DenseCaf } => "--dense-connections",
        Error::Core(pifpaf::Error::Invalid { what, .. }) if what == "batch size" => "--long-edge, --batch-size",
        _ => return err.into(),
    };
    anyhow::Error::new(err).context(flag)
}

/// The local file of `checkpoint` (a path, a published name or a URL), downloaded with a
/// progress bar if needed.
pub fn resolve_checkpoint(checkpoint: &str, quiet: bool) -> Result<std::path::PathBuf> {
    let bar = ProgressBar::hidden();
    let mut progress = |done: u64, total: Option<u64>| {
        if bar.is_hidden() && !quiet {
            bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            let style = ProgressStyle::with_template("downloading {msg} {bar:40} {bytes}/{total_bytes} {eta} left");
            bar.set_style(style.unwrap_or_else(|_| ProgressStyle::default_bar()));
            bar.set_message(checkpoint.to_owned());
        }
        if let Some(total) = total {
            bar.set_length(total);
        }
        bar.set_position(done);
    };
    let path = zoo::resolve(checkpoint, &mut progress).map_err(|err| match err {
        Error::Checkpoint { .. } => anyhow!("{err}; --checkpoint PATH takes a local file"),
        err => err.into(),
    })?;
    bar.finish_and_clear();
    Ok(path)
}
