//! `pifpaf eval-coco`: COCO keypoint AP/AR, CrowdPose's with `--dataset crowdpose`,
//! COCO-WholeBody's with `--dataset wholebody`.

use std::path::PathBuf;

use anyhow::Result;
use pifpaf::eval::{KeypointEvalParams, MetricEvaluator, read_results};
use pifpaf::metadata::{Dataset, KeypointMetric};

/// COCO keypoint AP/AR (pycocotools' 10 numbers, maxDets 20) of a results file; with
/// `--dataset crowdpose`, CrowdPose's 9 (xtcocotools' `keypoints_crowd`, as the released
/// crowdposetools: AP, AP50, AP75, AR, AR50, AR75, AP easy / medium / hard); with
/// `--dataset wholebody`, COCO-WholeBody's 10 over 133 keypoints (openpifpaf's
/// `WholebodyMetric`: the ground truth's parts joined, every image scored).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Ground truth in COCO keypoint format (CrowdPose's, with `crowdIndex`, for crowdpose).
    #[arg(long)]
    gt: PathBuf,
    /// Results in COCO results format.
    #[arg(long)]
    predictions: PathBuf,
    /// Dataset whose OKS sigmas are used; `crowdpose` and `wholebody` also select their
    /// evaluations.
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
    let metric = args.dataset.evaluation().map_or(KeypointMetric::Coco, |e| e.metric);
    let scores = MetricEvaluator::new(metric, &args.gt, &params)?.evaluate(&read_results(&args.predictions)?)?;
    let (stats, table) = (scores.stats, scores.table);
    if args.json {
        println!("{}", serde_json::json!({ "stats": stats }));
    } else {
        println!("{table}");
    }
    Ok(())
}
