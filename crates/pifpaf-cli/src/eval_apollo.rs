//! `pifpaf eval-apollo`: ApolloCar3D's detection rate and mean pixel error (openpifpaf's
//! `MeanPixelError`, OpenPifPaf paper Table IV).

use std::path::PathBuf;

use anyhow::Result;
use pifpaf::eval::apollo::{PixelErrorParams, evaluate_pixel_error_file};
use pifpaf::metadata::Dataset;

/// Detection rate (ground-truth keypoints with a prediction within 10 px) and mean pixel
/// error of a results file, as openpifpaf's apollocar3d `MeanPixelError`, also at the scale
/// of a 368-pixel crop of each car. Keypoint AP: `pifpaf eval-coco --dataset apollo-66`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Ground truth in COCO keypoint format (openpifpaf's ApolloCar3D conversion).
    #[arg(long)]
    gt: PathBuf,
    /// Results in COCO results format (openpifpaf's `--write-predictions`).
    #[arg(long)]
    predictions: PathBuf,
    /// The car pose: 24 or 66 keypoints.
    #[arg(long, default_value = "apollo-66", value_parser = parse_car)]
    dataset: Dataset,
    /// Print one JSON object {"stats": [mean pixel error, scaled, detection rate %, scaled],
    /// "text_labels", "keypoints", "detected", "detected_scaled", "images",
    /// "images_without_predictions"}.
    #[arg(long)]
    json: bool,
}

fn parse_car(name: &str) -> Result<Dataset, String> {
    match name.parse::<Dataset>() {
        Ok(dataset) if [Dataset::APOLLOCAR_24, Dataset::APOLLOCAR_66].contains(&dataset) => Ok(dataset),
        _ => Err(format!("`{name}` is not apollo-24 or apollo-66")),
    }
}

pub fn run(args: &Args) -> Result<()> {
    let stats = evaluate_pixel_error_file(&args.gt, &args.predictions, &PixelErrorParams::for_dataset(args.dataset))?;
    if args.json {
        println!("{}", stats.to_json());
    } else {
        println!("{stats}");
        println!(
            "({} of {} ground-truth keypoints detected, on {} images; not counted: {} image(s) without predictions)",
            stats.detected, stats.keypoints, stats.images, stats.images_without_predictions
        );
    }
    Ok(())
}
