//! `pifpaf predict`: images to poses, as `python -m openpifpaf.predict`.
//!
//! The images run through the library's [`Predictor`], its stages overlapped; this module
//! writes what it gives.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use pifpaf::annotation::AnnotationJson;
use pifpaf::preprocess::Preprocess;

use pifpaf_nn::{Prediction, Predictor};

use crate::decoder_args::DecoderArgs;
use crate::network::{self, NetworkArgs};

/// Predict poses on images.
///
/// Writes openpifpaf's `.predictions.json` per image: with `--json-output DIR` to
/// `DIR/<image file name>.predictions.json`, with `--json-output` alone beside the image, with
/// `--json-output FILE` (one image) to FILE; without the flag one JSON line per image to
/// standard output.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Images (JPEG, PNG).
    #[arg(required = true)]
    images: Vec<PathBuf>,
    #[command(flatten)]
    network: NetworkArgs,
    /// Rescale every image's long edge to this many pixels.
    #[arg(long)]
    long_edge: Option<u32>,
    /// Images per network batch (above 1 needs --long-edge: images are padded to a square).
    #[arg(long, default_value_t = 1)]
    batch_size: usize,
    /// Write predictions as JSON (see above).
    #[arg(long, num_args = 0..=1, value_name = "DIR")]
    json_output: Option<Option<PathBuf>>,
    /// Also write each image with its poses drawn, as `<image file name>.predictions.jpeg`,
    /// placed as --json-output places the JSON.
    #[arg(long, num_args = 0..=1, value_name = "DIR")]
    image_output: Option<Option<PathBuf>>,
    /// Also read the dense-connection CAF head `caf25`.
    #[arg(long)]
    dense_connections: bool,
    #[command(flatten)]
    decoder: DecoderArgs,
}

/// Where the output of `image` with `extension` goes, as openpifpaf's `out_name`.
fn output_path(
    arg: &Option<Option<PathBuf>>,
    image: &Path,
    n_images: usize,
    extension: &str,
) -> Result<Option<PathBuf>> {
    let name = image.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(match arg {
        None => None,
        Some(None) => Some(image.with_file_name(format!("{name}{extension}"))),
        Some(Some(dir)) if dir.is_dir() => Some(dir.join(format!("{name}{extension}"))),
        Some(Some(file)) if n_images == 1 => Some(file.clone()),
        Some(Some(dir)) => {
            anyhow::bail!("--json-output {}: not a directory, and there are several images", dir.display())
        }
    })
}

const JSON: &str = ".predictions.json";
const JPEG: &str = ".predictions.jpeg";

pub fn run(args: &Args, quiet: bool) -> Result<()> {
    let preprocess = Preprocess::predictor(args.long_edge, args.batch_size).map_err(|e| network::flagged(e.into()))?;
    let network = args.network.load(quiet)?;
    let decoder = network.decoder(args.decoder.config(), args.dense_connections).map_err(network::flagged)?;
    let skeleton = network.draw_skeleton()?;
    let predictor = Predictor::from_parts(network, preprocess, decoder, args.batch_size)?;
    for image in &args.images {
        output_path(&args.json_output, image, args.images.len(), JSON)?;
        output_path(&args.image_output, image, args.images.len(), JPEG)?;
    }
    let progress = match quiet || args.images.len() < 2 {
        true => ProgressBar::hidden(),
        false => ProgressBar::new(args.images.len() as u64)
            .with_style(ProgressStyle::with_template("{bar:40} {pos}/{len} images, {per_sec}, {eta} left")?),
    };
    // Errors name their image, and the other images go on; a single image's error is the
    // command's.
    let mut failures = 0;
    for (index, prediction) in predictor.predict_paths(args.images.clone(), args.image_output.is_some()) {
        let path = &args.images[index];
        let written = prediction.map_err(anyhow::Error::from).and_then(|p| write_poses(args, &skeleton, &p, path));
        progress.inc(1);
        match written {
            Ok(()) => {}
            Err(error) if args.images.len() == 1 => return Err(error),
            Err(error) => {
                failures += 1;
                progress.suspend(|| eprintln!("pifpaf: error: {error:#}"));
            }
        }
    }
    progress.finish_and_clear();
    match failures {
        0 => Ok(()),
        n => anyhow::bail!("{n} of {} images failed", args.images.len()),
    }
}

/// Writes one image's poses, in its own pixels.
fn write_poses(
    args: &Args,
    skeleton: &[pifpaf::metadata::Connection],
    prediction: &Prediction,
    path: &Path,
) -> Result<()> {
    let poses = &prediction.poses;
    let json: Vec<AnnotationJson> = poses.iter().map(|pose| pose.to_json()).collect();
    let text = serde_json::to_string(&json)?;
    if let (Some(out), Some(image)) =
        (output_path(&args.image_output, path, args.images.len(), JPEG)?, &prediction.image)
    {
        let mut image = image.clone();
        pifpaf::draw::draw_poses(&mut image, poses, skeleton);
        pifpaf::draw::write_jpeg(&image, &out)?;
    }
    match output_path(&args.json_output, path, args.images.len(), JSON)? {
        Some(out) => std::fs::write(&out, text).with_context(|| format!("cannot write {}", out.display()))?,
        None => println!("{}", serde_json::json!({"image": path, "predictions": json})),
    }
    tracing::debug!("{}: {} poses", path.display(), poses.len());
    Ok(())
}
