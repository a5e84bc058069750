//! `pifpaf video`: tracked poses of a video, online, as `python -m openpifpaf.video` with a
//! tracking decoder (`--decoder trackingpose` or `posesimilarity`): the library's
//! [`Tracker`] over the frames of a [`FrameSource`], and the outputs it writes.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use indicatif::{ProgressBar, ProgressStyle};
use pifpaf::decoder::CifCafConfig;
use pifpaf::image::RgbImage;
use pifpaf::posetrack::{PoseTrackImage, PoseTrackWriter};
use pifpaf::preprocess::Preprocess;
use pifpaf::tracking::{PoseDistance, TrackConfig, TrackedPose};
use pifpaf::video::{Frame, FramePredictions, FrameSource, JsonLinesWriter, SourceOptions, VideoWriter};
use pifpaf_nn::Network;
use pifpaf_nn::tracker::{TrackedFrame, Tracker, TrackerConfig, TrackingDecoder};

use crate::decoder_args::DecoderArgs;
use crate::network::NetworkArgs;

/// The tracking decoders (`--decoder`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Decoder {
    /// The paper's: spatio-temporal poses through the TCAF (a tracking network, e.g.
    /// `--checkpoint tshufflenetv2k30`).
    Trackingpose,
    /// Single-image poses assigned to tracks by a pose distance (paper Table V's baselines).
    Posesimilarity,
}

/// `--posesimilarity-distance`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Distance {
    /// Mean keypoint distance to the track's last pose.
    Euclidean,
    /// ... to the best of its 1st, 4th, 8th and 12th last poses.
    Euclidean4,
    /// Object keypoint similarity.
    Oks,
}

/// The tracking decoder and its flags (`video` and `eval --dataset posetrack2018`).
#[derive(Debug, clap::Args)]
pub struct TrackerArgs {
    /// The tracking decoder; by default `trackingpose` for a tracking network and
    /// `posesimilarity` for others.
    #[arg(long = "decoder", value_enum)]
    kind: Option<Decoder>,
    /// The pose distance of `posesimilarity`.
    #[arg(long, value_enum, default_value_t = Distance::Euclidean)]
    posesimilarity_distance: Distance,
    /// Factor on the OKS sigmas of `--posesimilarity-distance oks`.
    #[arg(long, default_value_t = 1.0)]
    posesimilarity_oks_inflate: f64,
    /// New one-frame tracks take over the ids of the most recently lost ones (`trackingpose`).
    #[arg(long)]
    trackingpose_track_recovery: bool,
    /// Start each spatio-temporal pose from its best previous keypoint only (`trackingpose`).
    #[arg(long)]
    trackingpose_single_seed: bool,
    /// A track is shown when one of its last 6 poses scores at least this ...
    #[arg(long, default_value_t = 0.3)]
    tr_single_pose_threshold: f64,
    /// ... or enough of them score above this (a track without such a pose in 33 frames ends).
    #[arg(long, default_value_t = 0.2)]
    tr_multi_pose_threshold: f64,
    /// How many poses above --tr-multi-pose-threshold are enough.
    #[arg(long, default_value_t = 3)]
    tr_multi_pose_n: usize,
    /// A shown track's current pose scores above this.
    #[arg(long, default_value_t = 0.1)]
    tr_minimum_threshold: f64,
}

/// Track the poses in a video (or an image sequence), online.
///
/// Writes openpifpaf's JSON lines (`{"frame": N, "predictions": [...]}` with each pose's track
/// id as `id_`) to --json-output, or to standard output without it.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A video file or stream URL (decoded by the `ffmpeg` program), a directory of images
    /// (in file-name order), or `-` for a video on standard input.
    #[arg(long)]
    source: PathBuf,
    #[command(flatten)]
    network: NetworkArgs,
    #[command(flatten)]
    tracker: TrackerArgs,
    /// Rescale every frame's long edge to this many pixels.
    #[arg(long)]
    long_edge: Option<u32>,
    /// The first frame (0-based).
    #[arg(long, default_value_t = 0)]
    start_frame: u64,
    /// At most this many frames.
    #[arg(long)]
    max_frames: Option<u64>,
    /// Drop this many frames after each frame processed.
    #[arg(long, default_value_t = 0)]
    skip_frames: u64,
    /// Frame rate of an image directory (and of its --video-output).
    #[arg(long, default_value_t = pifpaf::video::DEFAULT_FPS)]
    fps: f64,
    /// Write openpifpaf's JSON lines here.
    #[arg(long)]
    json_output: Option<PathBuf>,
    /// Also write the tracks as a PoseTrack 2018 file (as openpifpaf's tracking evaluation;
    /// `eval-posetrack` reads poseval's annolist files, to which poseval converts these).
    #[arg(long)]
    posetrack_output: Option<PathBuf>,
    /// Also write the video with each track's skeleton in its colour and its id (needs ffmpeg).
    #[arg(long)]
    video_output: Option<PathBuf>,
    #[command(flatten)]
    decoder: DecoderArgs,
}

impl TrackerArgs {
    /// The tracker of these flags for `network`, with `preprocess` and the CIF/CAF decoder
    /// `decoder`.
    pub fn tracker(&self, network: Network, preprocess: Preprocess, decoder: CifCafConfig) -> Result<Tracker> {
        Tracker::new(network, preprocess, &self.config(decoder)).map_err(|err| self.flagged(err))
    }

    /// A library error building the tracker, with the flag behind it: `--decoder trackingpose`
    /// on a network that cannot track.
    pub fn flagged(&self, err: pifpaf_nn::Error) -> anyhow::Error {
        match self.kind {
            Some(Decoder::Trackingpose) => anyhow::Error::new(err)
                .context("--decoder trackingpose needs a tracking network, e.g. --checkpoint tshufflenetv2k30"),
            _ => err.into(),
        }
    }

    /// The library's tracker configuration of these flags, with the CIF/CAF decoder `decoder`.
    pub fn config(&self, decoder: CifCafConfig) -> TrackerConfig {
        let distance = match self.posesimilarity_distance {
            Distance::Euclidean => PoseDistance::euclidean(),
            Distance::Euclidean4 => PoseDistance::euclidean4(),
            Distance::Oks => PoseDistance::Oks { track_poses: vec![1], inflate: self.posesimilarity_oks_inflate },
        };
        TrackerConfig {
            decoder: self.kind.map(|kind| match kind {
                Decoder::Trackingpose => TrackingDecoder::TrackingPose,
                Decoder::Posesimilarity => TrackingDecoder::PoseSimilarity,
            }),
            distance,
            tracks: TrackConfig {
                single_pose_threshold: self.tr_single_pose_threshold,
                multi_pose_threshold: self.tr_multi_pose_threshold,
                multi_pose_n: self.tr_multi_pose_n,
                minimum_threshold: self.tr_minimum_threshold,
            },
            track_recovery: self.trackingpose_track_recovery,
            single_seed: self.trackingpose_single_seed,
            cif_caf: decoder,
        }
    }
}

/// The outputs, opened as the frames come.
struct Outputs {
    json: Option<JsonLinesWriter>,
    posetrack: Option<PoseTrackWriter>,
    video: Option<VideoWriter>,
}

pub fn run(args: &Args, quiet: bool) -> Result<()> {
    if !(args.fps.is_finite() && args.fps > 0.0) {
        bail!("--fps {}: not a positive frame rate", args.fps);
    }
    let options = SourceOptions {
        start_frame: args.start_frame,
        max_frames: args.max_frames,
        skip_frames: args.skip_frames,
        fps: args.fps,
        ..SourceOptions::default()
    };
    let source = FrameSource::open(&args.source, &options)?;
    let info = source.info().clone();
    let preprocess = Preprocess::predictor(args.long_edge, 1)?;
    let network = args.network.load(quiet)?;
    let skeleton = network.draw_skeleton()?;
    let mut tracker = args.tracker.tracker(network, preprocess, args.decoder.config())?;

    let expected = info.frame_count.map(|n| {
        let remaining = n.saturating_sub(args.start_frame).div_ceil(args.skip_frames.saturating_add(1));
        args.max_frames.map_or(remaining, |max| remaining.min(max))
    });
    let progress = match (quiet, expected) {
        (true, _) => ProgressBar::hidden(),
        (false, Some(n)) => ProgressBar::new(n)
            .with_style(ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {per_sec}, {eta} left")?),
        (false, None) => {
            ProgressBar::new_spinner().with_style(ProgressStyle::with_template("{spinner} {pos} frames, {per_sec}")?)
        }
    };
    let mut outputs = Outputs {
        json: args.json_output.as_deref().map(JsonLinesWriter::create).transpose()?,
        posetrack: args.posetrack_output.as_ref().map(|_| PoseTrackWriter::default()),
        video: None,
    };

    // a frame the source cannot give (an image that does not decode, a truncated last frame)
    // is skipped with a warning; the frames before and after it are tracked
    let mut source = source;
    let warnings = progress.clone();
    let frames = std::iter::from_fn(move || {
        loop {
            match source.next() {
                Some(Ok(frame)) => return Some(Ok(frame)),
                Some(Err(error)) => warnings.suspend(|| eprintln!("pifpaf: warning: {error}; frame skipped")),
                None => {
                    if let Some(messages) = source.ffmpeg_messages() {
                        warnings.suspend(|| eprintln!("pifpaf: warning: ffmpeg reported, and went on: {messages}"));
                    }
                    return None;
                }
            }
        }
    });
    let started = Instant::now();
    let (mut n_frames, mut network_time, mut tracking_time) = (0u64, Duration::ZERO, Duration::ZERO);
    for tracked in tracker.track_frames(frames) {
        let TrackedFrame { frame, poses, timing } = tracked.with_context(|| info.name.display().to_string())?;
        (network_time, tracking_time) = (network_time + timing.network, tracking_time + timing.decoder);
        write_frame(args, &mut outputs, &info, &skeleton, frame, &poses)?;
        n_frames += 1;
        progress.inc(1);
    }
    progress.finish_and_clear();
    finish(args, outputs)?;

    let per_frame = |d: Duration| d.as_secs_f64() * 1000.0 / n_frames.max(1) as f64;
    let elapsed = started.elapsed().as_secs_f64();
    if !quiet {
        eprintln!(
            "pifpaf: {n_frames} frames in {elapsed:.1} s ({:.2} fps); network {:.0} ms, tracking {:.1} ms per frame",
            n_frames as f64 / elapsed.max(1e-9),
            per_frame(network_time),
            per_frame(tracking_time),
        );
    }
    Ok(())
}

/// Writes one frame's tracked poses (original-image pixels) to every output.
fn write_frame(
    args: &Args,
    outputs: &mut Outputs,
    info: &pifpaf::video::SourceInfo,
    skeleton: &[pifpaf::metadata::Connection],
    frame: Frame,
    poses: &[TrackedPose],
) -> Result<()> {
    match &mut outputs.json {
        Some(json) => json.write_frame(frame.index, poses)?,
        None => println!("{}", serde_json::to_string(&FramePredictions::new(frame.index, poses))?),
    }
    let (width, height) = frame.image.dimensions();
    if let Some(posetrack) = &mut outputs.posetrack {
        let file_name = match &frame.path {
            Some(path) => path.display().to_string(),
            None => format!("{}/{:06}.jpg", info.name.display(), frame.index),
        };
        posetrack.add_frame(PoseTrackImage::new(file_name, frame.index), width, height, poses);
    }
    if let Some(path) = &args.video_output {
        let mut image: RgbImage = frame.image;
        pifpaf::draw::draw_tracks(&mut image, poses, skeleton);
        let video = match &mut outputs.video {
            Some(video) => video,
            None => {
                // the frames kept play at the source's pace
                let fps = info.fps / args.skip_frames.saturating_add(1) as f64;
                outputs.video.insert(VideoWriter::create(path, width, height, fps, &Default::default())?)
            }
        };
        video.write_frame(&image)?;
    }
    Ok(())
}

/// Completes the files.
fn finish(args: &Args, outputs: Outputs) -> Result<()> {
    if let Some(json) = outputs.json {
        json.finish()?;
    }
    if let (Some(posetrack), Some(path)) = (outputs.posetrack, &args.posetrack_output) {
        posetrack.write(path)?;
    }
    if let Some(video) = outputs.video {
        video.finish()?;
    }
    Ok(())
}
