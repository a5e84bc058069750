//! `pifpaf decode-tracking`: a sequence of fields files to tracked poses, online, with
//! openpifpaf's `TrackingPose` decoder (paper Sec. IV-B).

use std::path::PathBuf;

use anyhow::{Context, Result};
use pifpaf::headmeta::{Strides, TrackingHeads};
use pifpaf::metadata::Dataset;
use pifpaf::tracking::{TrackedPose, TrackingConfig, TrackingPose};
use serde::Serialize;

use crate::decoder_args::DecoderArgs;

/// Decode a sequence of composite fields into tracked poses.
///
/// SEQUENCE_DIR holds `frame0/fields.npz`, `frame1/fields.npz`, ... with arrays `cif`
/// (n_keypoints, 5, H, W), `caf` (n_connections, 8, H, W) and `tcaf` (n_keypoints, 8, H, W; the
/// TCAF between the frame and the one before, its first joint in this frame) in openpifpaf's
/// eval layout. The frames are decoded in order, each seeing only the frames before it. Writes a
/// JSON array with one entry per frame: the array of that frame's poses, each
/// {"track_id", "keypoints": [x, y, c, ...], "score"}, in the fields' input pixels.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The folder of `frame<N>/fields.npz`.
    sequence_dir: PathBuf,
    /// Output JSON file (standard output if absent).
    #[arg(long)]
    json_output: Option<PathBuf>,
    /// The heads' output stride in input pixels.
    #[arg(long, default_value_t = 8)]
    stride: usize,
    /// Dataset of the pose (its keypoints and skeleton).
    #[arg(long, default_value = "posetrack2018")]
    dataset: Dataset,
    #[command(flatten)]
    decoder: DecoderArgs,
}

/// One tracked pose as `pifpaf decode-tracking` writes it (the tracking fixtures'
/// `tracked.json`).
#[derive(Serialize)]
struct Tracked {
    track_id: u64,
    keypoints: Vec<f32>,
    score: f32,
}

impl From<&TrackedPose> for Tracked {
    fn from(pose: &TrackedPose) -> Self {
        Self {
            track_id: pose.track_id,
            keypoints: pose.annotation.keypoints.iter().flat_map(|k| [k.x, k.y, k.confidence]).collect(),
            score: pose.annotation.score,
        }
    }
}

pub fn run(args: &Args) -> Result<()> {
    let heads = TrackingHeads::new(args.dataset, Strides::new(args.stride, 1)?);
    let config = TrackingConfig { decoder: args.decoder.config(), ..TrackingConfig::default() };
    let mut tracker = TrackingPose::new(&heads.cif, &heads.caf, &heads.tcaf, config)?;
    let mut frames: Vec<Vec<Tracked>> = Vec::new();
    for file in pifpaf::fields::sequence_frames(&args.sequence_dir)? {
        let fields = pifpaf::fields::read_npz(&file, &["cif", "caf", "tcaf"])?;
        let poses = tracker
            .decode_frame(fields[0].view(), fields[1].view(), fields[2].view())
            .with_context(|| file.display().to_string())?;
        frames.push(poses.iter().map(Tracked::from).collect());
    }
    crate::write_output(args.json_output.as_deref(), &serde_json::to_string(&frames)?)
}
