//! `pifpaf eval-coco`: COCO keypoint AP/AR.

use std::path::PathBuf;

use anyhow::Result;
use pifpaf::eval::{KeypointEvalParams, evaluate_keypoints_file};
use pifpaf::metadata::Dataset;

/// COCO keypoint AP/AR (pycocotools' 10 numbers, maxDets 20) of a results file.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Ground truth in COCO keypoint format.
    #[arg(long)]
    gt: PathBuf,
    /// Results in COCO results format.
    #[arg(long)]
    predictions: PathBuf,
    /// Dataset whose OKS sigmas are used.
    #[arg(long, default_value = "cocokp")]
    dataset: Dataset,
    /// Print one JSON object {"stats": [AP, AP50, AP75, APm, APl, AR, AR50, AR75, ARm, ARl]}.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &Args) -> Result<()> {
    let params = KeypointEvalParams::default().with_f32_sigmas(args.dataset.pose().sigmas);
    let stats = evaluate_keypoints_file(&args.gt, &args.predictions, &params)?;
    if args.json {
        println!("{}", serde_json::json!({ "stats": stats.stats }));
    } else {
        println!("{stats}");
    }
    Ok(())
}
