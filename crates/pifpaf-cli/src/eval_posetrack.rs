//! `pifpaf eval-posetrack`: PoseTrack pose estimation AP and tracking metrics (poseval's
//! `evaluate -e -t`).

use std::path::PathBuf;

use anyhow::Result;
use pifpaf::eval::posetrack::{evaluate_ap, evaluate_tracking, load_sequences};

/// PoseTrack per-joint AP (`poseval.evaluate -e`) and tracking MOTA, MOTP, precision and
/// recall (`poseval.evaluate -t`), as poseval computes them.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder of ground-truth annolist files, one `*.json` per sequence.
    #[arg(long)]
    gt: PathBuf,
    /// Folder of prediction annolist files, named as the ground-truth ones.
    #[arg(long)]
    predictions: PathBuf,
    /// Print poseval's total_MOT_metrics.json instead, with its AP: {"mota", "motp", "pre",
    /// "rec", "ap": 15 joints and the total; "names"}, NaN as null.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &Args) -> Result<()> {
    let sequences = load_sequences(&args.gt, &args.predictions)?;
    let ap = evaluate_ap(&sequences);
    let tracking = evaluate_tracking(&sequences)?;
    if ap.missing_scores > 0 {
        eprintln!(
            "warning: {} predicted joints without score, ranked at poseval's fallback score {}",
            ap.missing_scores,
            pifpaf::eval::posetrack::MIN_SCORE
        );
    }
    if args.json {
        let mut json = tracking.to_json();
        json["ap"] = ap.to_json()["ap"].clone();
        println!("{json}");
    } else {
        println!("Average Precision (AP) metric:\n{ap}");
        println!("Multiple Object Tracking (MOT) metrics:\n{tracking}");
    }
    Ok(())
}
