//! `pifpaf convert`: a checkpoint in pifpaf's own safetensors format, which loads without the
//! zip and pickle machinery.

use std::path::PathBuf;

use anyhow::{Context, Result};
use pifpaf::checkpoint::saved::SavedModel;
use pifpaf_nn::{LoadOptions, Network};

use crate::network::NetworkArgs;

/// Convert a checkpoint to pifpaf's safetensors format (tensors by their PyTorch names, module
/// tree and head metas as JSON metadata); `--checkpoint` accepts the file it writes.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    network: NetworkArgs,
    /// The file to write (e.g. shufflenetv2k16.safetensors).
    #[arg(long, short)]
    output: PathBuf,
}

pub fn run(args: &Args, quiet: bool) -> Result<()> {
    let device = args.network.device()?;
    let path = args.network.resolve(quiet)?;
    // the network must build from the checkpoint before it is written out
    Network::from_checkpoint(&path, &device, LoadOptions { fold_batchnorm: false })?;
    let mut saved = SavedModel::open(&path)?;
    saved.save_safetensors(&args.output)?;
    Network::from_checkpoint(&args.output, &device, LoadOptions { fold_batchnorm: false })
        .with_context(|| format!("the written {} does not load back", args.output.display()))?;
    if !quiet {
        eprintln!("wrote {} ({} tensors of {})", args.output.display(), saved.tensors().len(), path.display());
    }
    Ok(())
}
