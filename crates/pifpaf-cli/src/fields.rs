//! `pifpaf fields`: the network's eval-mode head outputs for one input.

use std::path::PathBuf;

use anyhow::{Context, Result};
use pifpaf::preprocess::{Preprocess, read_image};

use crate::network::NetworkArgs;

/// Run the network in eval mode and write each head's output as `head0`, `head1`, ... of shape
/// `(1, fields, components, h, w)` (openpifpaf's eval layout) to an .npz file.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    network: NetworkArgs,
    /// A preprocessed input `(1, 3, H, W)` as .npy.
    #[arg(long, conflicts_with = "image", required_unless_present = "image")]
    input: Option<PathBuf>,
    /// An image, preprocessed as openpifpaf's predictor does.
    #[arg(long)]
    image: Option<PathBuf>,
    /// Rescale the image's long edge to this many pixels first.
    #[arg(long, requires = "image")]
    long_edge: Option<u32>,
    /// The .npz file to write.
    #[arg(long)]
    output: PathBuf,
}

pub fn run(args: &Args, quiet: bool) -> Result<()> {
    let network = args.network.load(quiet)?;
    let per_image = match (&args.input, &args.image) {
        (Some(input), _) => {
            let array = pifpaf::fields::read_npy(input)?;
            let shape: [usize; 4] = array.shape().try_into()?;
            let values = array.as_standard_layout().iter().copied().collect();
            network.fields_of(values, shape).with_context(|| format!("{}", input.display()))?
        }
        (None, Some(image)) => {
            let prepared = Preprocess::predictor(args.long_edge, 1)?.apply(&read_image(image)?)?;
            network.fields(&[&prepared])?
        }
        (None, None) => anyhow::bail!("give --input or --image"),
    };
    let n_heads = per_image.first().context("the input holds no image")?.len();
    let names: Vec<String> = (0..n_heads).map(|i| format!("head{i}")).collect();
    let arrays = (0..n_heads)
        .map(|head| {
            let views: Vec<_> = per_image.iter().map(|image| image[head].view()).collect();
            ndarray::stack(ndarray::Axis(0), &views).map(|a| a.into_dyn())
        })
        .collect::<Result<Vec<_>, _>>()?;
    let named: Vec<_> = names.iter().map(String::as_str).zip(arrays.iter().map(|a| a.view())).collect();
    pifpaf::fields::write_npz(&args.output, &named)?;
    Ok(())
}
