//! `pifpaf video`: tracked poses of a video, online, as `python -m openpifpaf.video` with a
//! tracking decoder (`--decoder trackingpose` or `posesimilarity`).
//!
//! Three stages overlap: a thread decodes and preprocesses the frames; the calling thread runs
//! the network frame after frame (a tracking network's feature cache links each frame to the
//! previous one); a thread tracks the poses and writes them.

use std::path::{Path, PathBuf};
use std::sync::mpsc::sync_channel;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use indicatif::{ProgressBar, ProgressStyle};
use ndarray::Array4;
use pifpaf::annotation::InverseTransform;
use pifpaf::decoder::CifCafConfig;
use pifpaf::image::RgbImage;
use pifpaf::preprocess::{Prepared, Preprocess};
use pifpaf::tracking::{
    PoseDistance, PoseSimilarity, PoseSimilarityConfig, TrackConfig, TrackedPose, TrackingConfig, TrackingPose,
};
use pifpaf::video::{
    Frame, FramePredictions, FrameSource, JsonLinesWriter, PoseTrackImage, PoseTrackWriter, SourceOptions, VideoWriter,
};
use pifpaf_nn::Network;
use pifpaf_nn::tracking::FeatureCache;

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

/// A tracker and the heads it reads.
pub enum Tracker {
    Tcaf(Box<TrackingPose>, [usize; 3]),
    Similarity(Box<PoseSimilarity>, [usize; 2]),
}

impl Tracker {
    /// The tracker of the flags, with the CIF/CAF decoder `decoder`, for `network`.
    pub fn new(network: &Network, args: &TrackerArgs, decoder: CifCafConfig) -> Result<Self> {
        let tracks = TrackConfig {
            single_pose_threshold: args.tr_single_pose_threshold,
            multi_pose_threshold: args.tr_multi_pose_threshold,
            multi_pose_n: args.tr_multi_pose_n,
            minimum_threshold: args.tr_minimum_threshold,
        };
        let kind = args.kind.unwrap_or(match network.shell.tcaf() {
            Some(_) => Decoder::Trackingpose,
            None => Decoder::Posesimilarity,
        });
        Ok(match kind {
            Decoder::Trackingpose => {
                let config = TrackingConfig {
                    decoder,
                    tracks,
                    track_recovery: args.trackingpose_track_recovery,
                    single_seed: args.trackingpose_single_seed,
                };
                let (tracker, heads) = network
                    .tracker(config)
                    .context("--decoder trackingpose needs a tracking network, e.g. --checkpoint tshufflenetv2k30")?;
                Self::Tcaf(Box::new(tracker), heads)
            }
            Decoder::Posesimilarity => {
                let distance = match args.posesimilarity_distance {
                    Distance::Euclidean => PoseDistance::euclidean(),
                    Distance::Euclidean4 => PoseDistance::euclidean4(),
                    Distance::Oks => {
                        PoseDistance::Oks { track_poses: vec![1], inflate: args.posesimilarity_oks_inflate }
                    }
                };
                let config = PoseSimilarityConfig { decoder, tracks, distance };
                let (tracker, heads) = network.pose_similarity(config)?;
                Self::Similarity(Box::new(tracker), heads)
            }
        })
    }

    /// The tracked poses of the next frame, in the fields' input pixels.
    fn next(&mut self, fields: &[Array4<f32>]) -> pifpaf::Result<Vec<TrackedPose>> {
        match self {
            Self::Tcaf(tracker, [cif, caf, tcaf]) => {
                tracker.decode_frame(fields[*cif].view(), fields[*caf].view(), fields[*tcaf].view())
            }
            Self::Similarity(tracker, [cif, caf]) => tracker.decode_frame(fields[*cif].view(), fields[*caf].view()),
        }
    }
}

struct Loaded {
    frame: Frame,
    prepared: Prepared,
}

struct Computed {
    frame: Frame,
    transform: InverseTransform,
    fields: Vec<Array4<f32>>,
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
    let mut tracker = Tracker::new(&network, &args.tracker, args.decoder.config())?;
    let skeleton = network.draw_skeleton()?;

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
    let frames = std::iter::from_fn(|| {
        loop {
            match source.next() {
                Some(Ok(frame)) => return Some(Ok(frame)),
                Some(Err(error)) => progress.suspend(|| eprintln!("pifpaf: warning: {error}; frame skipped")),
                None => {
                    if let Some(messages) = source.ffmpeg_messages() {
                        progress.suspend(|| eprintln!("pifpaf: warning: ffmpeg reported, and went on: {messages}"));
                    }
                    return None;
                }
            }
        }
    });
    let started = Instant::now();
    let tracked = track_frames(&network, &mut tracker, &preprocess, frames, &info.name, &progress, |frame, poses| {
        write_frame(args, &mut outputs, &info, &skeleton, frame, &poses)
    });
    progress.finish_and_clear();
    let Timings { frames: n_frames, network: network_time, tracking: tracking_time } = tracked?;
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
/// How long tracking took: frames, time in the network, in the tracker.
pub struct Timings {
    pub frames: u64,
    pub network: Duration,
    pub tracking: Duration,
}

/// The tracked poses of `frames`, in order, each frame's in its own pixels, given to
/// `on_frame` as they come (openpifpaf's online tracking, as `pifpaf video` runs it). Three
/// stages overlap: a thread preprocesses the frames; the calling thread runs the network frame
/// after frame (a tracking network's feature cache links each frame to the previous one); a
/// thread tracks the poses and hands them on. `name` names the source in errors.
pub fn track_frames<F>(
    network: &Network,
    tracker: &mut Tracker,
    preprocess: &Preprocess,
    frames: impl Iterator<Item = Result<Frame>> + Send,
    name: &Path,
    progress: &ProgressBar,
    mut on_frame: F,
) -> Result<Timings>
where
    F: FnMut(Frame, Vec<TrackedPose>) -> Result<()> + Send,
{
    // errors past the source's own name the source and the frame
    let at = |index: u64| format!("{}: frame {index}", name.display());
    let (mut network_time, mut tracking_time) = (Duration::ZERO, Duration::ZERO);
    let (loaded_tx, loaded_rx) = sync_channel::<Result<Loaded>>(2);
    let (computed_tx, computed_rx) = sync_channel::<Computed>(2);
    let n_frames = std::thread::scope(|scope| -> Result<u64> {
        scope.spawn(move || {
            for frame in frames {
                let loaded = frame.and_then(|frame| {
                    let index = frame.index;
                    let prepared = preprocess.apply(&frame.image).with_context(|| at(index))?;
                    Ok(Loaded { frame, prepared })
                });
                let failed = loaded.is_err();
                if loaded_tx.send(loaded).is_err() || failed {
                    return;
                }
            }
        });
        let tracking_time = &mut tracking_time;
        let writer = scope.spawn(move || -> Result<u64> {
            let mut n = 0;
            for computed in computed_rx {
                let start = Instant::now();
                let index = computed.frame.index;
                let poses = tracker.next(&computed.fields).with_context(|| at(index))?;
                *tracking_time += start.elapsed();
                let poses: Vec<TrackedPose> = poses
                    .into_iter()
                    .map(|p| TrackedPose { annotation: computed.transform.apply(&p.annotation), ..p })
                    .collect();
                on_frame(computed.frame, poses)?;
                n += 1;
                progress.inc(1);
            }
            Ok(n)
        });
        let mut cache = FeatureCache::new();
        for loaded in loaded_rx {
            let Loaded { frame, prepared } = loaded?;
            let start = Instant::now();
            let fields = network.frame_fields(&prepared, &mut cache).with_context(|| at(frame.index))?;
            network_time += start.elapsed();
            if computed_tx.send(Computed { frame, transform: prepared.transform, fields }).is_err() {
                break;
            }
        }
        drop(computed_tx);
        writer.join().map_err(|_| anyhow::anyhow!("the tracking thread panicked"))?
    })?;
    Ok(Timings { frames: n_frames, network: network_time, tracking: tracking_time })
}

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
