//! `pifpaf eval-posetrack`: PoseTrack multi-person pose tracking metrics (poseval's MOTA).

use std::path::PathBuf;

use anyhow::Result;
use pifpaf::eval::posetrack::evaluate_tracking_dirs;

/// PoseTrack tracking MOTA, MOTP, precision and recall, as `poseval.evaluate -t` computes them.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder of ground-truth annolist files, one `*.json` per sequence.
    #[arg(long)]
    gt: PathBuf,
    /// Folder of prediction annolist files, named as the ground-truth ones.
    #[arg(long)]
    predictions: PathBuf,
    /// Print poseval's total_MOT_metrics.json instead: {"mota", "motp", "pre", "rec": 15 joints
    /// and the total; "names"}, NaN as null.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &Args) -> Result<()> {
    let metrics = evaluate_tracking_dirs(&args.gt, &args.predictions)?;
    if args.json {
        println!("{}", metrics.to_json());
    } else {
        println!("Multiple Object Tracking (MOT) metrics:\n{metrics}");
    }
    Ok(())
}
