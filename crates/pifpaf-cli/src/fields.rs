//! `pifpaf fields`: the network's eval-mode head outputs for one input, or for the last of a
//! sequence of frames.

use std::path::PathBuf;

use anyhow::{Context, Result};
use pifpaf::preprocess::{Preprocess, read_image};
use pifpaf_nn::tracking::FeatureCache;

use crate::network::NetworkArgs;

/// Run the network in eval mode and write each head's output as `head0`, `head1`, ... of shape
/// `(1, fields, components, h, w)` (openpifpaf's eval layout) to an .npz file.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    network: NetworkArgs,
    /// A preprocessed input `(N, 3, H, W)` as .npy. Given more than once, the inputs are frames
    /// `(1, 3, H, W)` of a sequence, run in order through the network (a tracking network pairs
    /// each with the previous one's features, as openpifpaf's feature cache does), and the last
    /// frame's heads are written.
    #[arg(long, conflicts_with = "image", required_unless_present = "image")]
    input: Vec<PathBuf>,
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
    let read = |input: &PathBuf| -> Result<(Vec<f32>, [usize; 4])> {
        let array = pifpaf::fields::read_npy(input)?;
        let shape: [usize; 4] = array
            .shape()
            .try_into()
            .map_err(|_| anyhow::anyhow!("{}: shape {:?}, expected (N, 3, H, W)", input.display(), array.shape()))?;
        Ok((array.as_standard_layout().iter().copied().collect(), shape))
    };
    let per_image = match (args.input.as_slice(), &args.image) {
        ([input], _) => {
            let (values, shape) = read(input)?;
            network.fields_of(values, shape).with_context(|| format!("{}", input.display()))?
        }
        ([], Some(image)) => {
            let prepared = Preprocess::predictor(args.long_edge, 1)?.apply(&read_image(image)?)?;
            network.fields(&[&prepared])?
        }
        ([], None) => anyhow::bail!("give --input or --image"),
        (frames, _) => {
            let mut cache = FeatureCache::new();
            let mut last = Vec::new();
            for frame in frames {
                let (values, shape) = read(frame)?;
                last = network
                    .frame_fields_of(values, shape, &mut cache)
                    .with_context(|| format!("{}", frame.display()))?;
            }
            vec![last]
        }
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
