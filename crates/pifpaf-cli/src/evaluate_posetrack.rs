//! `pifpaf eval --dataset posetrack2018`: a tracking network over each PoseTrack 2018
//! validation sequence and poseval's AP and MOTA, as `python -m openpifpaf.eval --dataset
//! posetrack2018` (its `Posetrack` metric writing PoseTrack 2018 files and running
//! `poseval.evaluate -e -t` on them).
//!
//! Per sequence file (in name order): every image of the file, in the file's order, through
//! the eval preprocessing (long edge 801, `CenterPadTight(16)`) and the network and tracker
//! as `pifpaf video` runs them (the library's `Tracker`), a fresh tracker and feature
//! cache per sequence (openpifpaf's `LoaderWithReset`); the poses cleaned as openpifpaf's
//! metric writes them (`pifpaf::video::PoseTrackAnnotation::from_pose`); ground truth and
//! predictions converted as poseval converts PoseTrack 2018 files
//! (`pifpaf::eval::posetrack::sequence_of_posetrack18`: head boxes from the ground truth,
//! `head_bottom` as the neck) and scored.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use indicatif::ProgressBar;
use pifpaf::dataset::posetrack::read_sequence_file;
use pifpaf::decoder::CifCafConfig;
use pifpaf::eval::posetrack::{
    ApMetrics, Sequence, TrackingMetrics, evaluate_ap, evaluate_tracking, sequence_of_posetrack18,
};
use pifpaf::preprocess::{Preprocess, read_image};
use pifpaf::video::{Frame, PoseTrackImage, PoseTrackWriter};
use pifpaf_nn::Network;

use pifpaf_nn::tracker::TrackedFrame;

use crate::video::TrackerArgs;

/// openpifpaf's `--posetrack2018-eval-annotations` and `--posetrack2018-data-root` defaults.
pub const DEFAULT_ANNOTATIONS: &str = "data-posetrack2018/annotations/val/*.json";
pub const DEFAULT_DATA_ROOT: &str = "data-posetrack2018";
/// openpifpaf's `--posetrack-eval-long-edge`.
pub const DEFAULT_LONG_EDGE: u32 = 801;

/// The sequences to evaluate and how.
pub struct PoseTrackEvaluation<'a> {
    /// The sequence files.
    pub files: Vec<PathBuf>,
    /// The folder the images' `file_name`s are relative to.
    pub data_root: &'a Path,
    /// The eval long edge, `None` to keep the images' size.
    pub long_edge: Option<u32>,
    /// The CIF/CAF decoder of the tracker.
    pub decoder: CifCafConfig,
    /// The tracker.
    pub tracker: &'a TrackerArgs,
}

/// The evaluation's numbers.
pub struct PoseTrackEvaluated {
    pub ap: ApMetrics,
    pub tracking: TrackingMetrics,
    /// The predictions per sequence file, as openpifpaf's metric writes them.
    pub predictions: Vec<(PathBuf, PoseTrackWriter)>,
    pub n_images: usize,
    pub nn_time: Duration,
    pub decoder_time: Duration,
    pub total_time: Duration,
}

impl PoseTrackEvaluated {
    /// openpifpaf's `Posetrack.stats()`: total MOTA, the AP of the wrists, of the ankles, the
    /// total AP.
    pub const NAMES: [&'static str; 4] = ["MOTA", "AP_wrists", "AP_ankles", "AP"];

    pub fn stats(&self) -> [f64; 4] {
        let ap = &self.ap.ap;
        [self.tracking.mota[15], 0.5 * (ap[6] + ap[11]), 0.5 * (ap[0] + ap[5]), ap[15]]
    }

    /// poseval's two tables.
    pub fn table(&self) -> String {
        format!(
            "Average Precision (AP) metric:\n{}\nMultiple Object Tracking (MOT) metrics:\n{}",
            self.ap, self.tracking
        )
    }
}

/// openpifpaf's PoseTrack evaluation of `network` (see the module docs).
pub fn evaluate(
    network: Network,
    evaluation: &PoseTrackEvaluation<'_>,
    progress: &ProgressBar,
) -> Result<PoseTrackEvaluated> {
    let preprocess = Preprocess::eval(evaluation.long_edge, Preprocess::padding(evaluation.long_edge, 1)?)?;
    let files =
        evaluation.files.iter().map(|path| Ok((path, read_sequence_file(path)?))).collect::<Result<Vec<_>>>()?;
    progress.set_length(files.iter().map(|(_, file)| file.images.len() as u64).sum());
    let mut tracker = evaluation.tracker.tracker(network, preprocess, evaluation.decoder.clone())?;
    let started = Instant::now();
    let (mut nn_time, mut decoder_time, mut n_images) = (Duration::ZERO, Duration::ZERO, 0);
    let mut sequences: Vec<Sequence> = Vec::with_capacity(files.len());
    let mut predictions = Vec::with_capacity(files.len());
    for (path, gt) in &files {
        // a fresh tracker and feature cache per sequence
        tracker.reset();
        let files: Vec<PathBuf> = gt.images.iter().map(|image| evaluation.data_root.join(&image.file_name)).collect();
        let frames = files.into_iter().enumerate().map(|(index, file)| {
            let image = read_image(&file)?;
            Ok(Frame { index: index as u64, image, timestamp_s: 0.0, path: Some(file) })
        });
        let mut writer = PoseTrackWriter::default();
        for tracked in tracker.track_frames(frames) {
            let TrackedFrame { frame, poses, timing } = tracked.with_context(|| path.display().to_string())?;
            let image = &gt.images[frame.index as usize];
            let id = image.id.unwrap_or(image.frame_id);
            let (width, height) = frame.image.dimensions();
            writer.add_frame(PoseTrackImage::new(image.file_name.clone(), id), width, height, &poses);
            (nn_time, decoder_time, n_images) = (nn_time + timing.network, decoder_time + timing.decoder, n_images + 1);
            progress.inc(1);
        }
        sequences.push(sequence_of_posetrack18(gt, path, writer.document())?);
        predictions.push((path.to_path_buf(), writer));
    }
    let total_time = started.elapsed();
    let ap = evaluate_ap(&sequences);
    let tracking = evaluate_tracking(&sequences)?;
    Ok(PoseTrackEvaluated { ap, tracking, predictions, n_images, nn_time, decoder_time, total_time })
}
