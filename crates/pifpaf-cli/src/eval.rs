//! `pifpaf eval-coco`: COCO keypoint AP/AR, or CrowdPose's with `--dataset crowdpose`.

use std::path::PathBuf;

use anyhow::Result;
use pifpaf::eval::crowdpose::evaluate_crowdpose_file;
use pifpaf::eval::{KeypointEvalParams, evaluate_keypoints_file};
use pifpaf::metadata::Dataset;

/// COCO keypoint AP/AR (pycocotools' 10 numbers, maxDets 20) of a results file; with
/// `--dataset crowdpose`, CrowdPose's 9 (xtcocotools' `keypoints_crowd`, as the released
/// crowdposetools: AP, AP50, AP75, AR, AR50, AR75, AP easy / medium / hard).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Ground truth in COCO keypoint format (CrowdPose's, with `crowdIndex`, for crowdpose).
    #[arg(long)]
    gt: PathBuf,
    /// Results in COCO results format.
    #[arg(long)]
    predictions: PathBuf,
    /// Dataset whose OKS sigmas are used; `crowdpose` also selects CrowdPose's evaluation.
    #[arg(long, default_value = "cocokp")]
    dataset: Dataset,
    /// OKS sigmas, one per keypoint, in place of the dataset's.
    #[arg(long, num_args = 1.., value_delimiter = ',')]
    sigmas: Option<Vec<f64>>,
    /// Print one JSON object {"stats": [AP, AP50, AP75, APm, APl, AR, AR50, AR75, ARm, ARl]}
    /// (for crowdpose {"stats": [AP, AP50, AP75, AR, AR50, AR75, APeasy, APmedium, APhard]}).
    #[arg(long)]
    json: bool,
}

pub fn run(args: &Args) -> Result<()> {
    let mut params = KeypointEvalParams::default().with_f32_sigmas(args.dataset.pose().sigmas);
    if let Some(sigmas) = &args.sigmas {
        params.sigmas = Some(sigmas.clone());
    }
    let (stats, table): (Vec<f64>, String) = if args.dataset == Dataset::CrowdPose {
        let stats = evaluate_crowdpose_file(&args.gt, &args.predictions, &params)?;
        (stats.stats.to_vec(), stats.to_string())
    } else {
        let stats = evaluate_keypoints_file(&args.gt, &args.predictions, &params)?;
        (stats.stats.to_vec(), stats.to_string())
    };
    if args.json {
        println!("{}", serde_json::json!({ "stats": stats }));
    } else {
        println!("{table}");
    }
    Ok(())
}
