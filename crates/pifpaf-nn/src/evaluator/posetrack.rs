//! openpifpaf's PoseTrack 2018 evaluation (`python -m openpifpaf.eval --dataset
//! posetrack2018`: its `Posetrack` metric writing PoseTrack 2018 files and running
//! `poseval.evaluate -e -t` on them): a tracking network over each validation sequence, and
//! poseval's AP and MOTA.
//!
//! Per sequence file (in the order given): every image of the file, in the file's order,
//! through the eval preprocessing (long edge 801, `CenterPadTight(16)`), the network and the
//! [`Tracker`], with a fresh tracker and feature cache per sequence (openpifpaf's
//! `LoaderWithReset`); the poses cleaned as openpifpaf's metric writes them
//! (`pifpaf::posetrack::PoseTrackAnnotation::from_pose`); ground truth and predictions converted
//! as poseval converts PoseTrack 2018 files (`pifpaf::eval::posetrack::sequence_of_posetrack18`:
//! head boxes from the ground truth, `head_bottom` as the neck) and scored.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use pifpaf::eval::posetrack::{
    ApMetrics, Sequence, TrackingMetrics, evaluate_ap, evaluate_tracking, sequence_of_posetrack18,
};
use pifpaf::posetrack::{PoseTrack18, PoseTrackImage, PoseTrackWriter};
use pifpaf::preprocess::{Preprocess, read_image};
use pifpaf::video::Frame;

use crate::tracker::TrackedFrame;
use crate::{Error, Network, Result, Tracker, TrackerConfig};

/// What [`PoseTrackEvaluator::new`] evaluates a tracking network on, and how.
#[derive(Debug, Clone)]
pub struct PoseTrackConfig {
    /// The sequence files (PoseTrack 2018 JSON), evaluated in this order.
    pub files: Vec<PathBuf>,
    /// The folder the images' `file_name`s are relative to.
    pub data_root: PathBuf,
    /// Rescale the long edge to this many pixels (`None`: the images as they are).
    pub long_edge: Option<u32>,
    /// The tracker, its decoder and their settings.
    pub tracker: TrackerConfig,
}

impl PoseTrackConfig {
    /// openpifpaf's `--posetrack2018-eval-annotations` default.
    pub const DEFAULT_ANNOTATIONS: &'static str = "data-posetrack2018/annotations/val/*.json";
    /// openpifpaf's `--posetrack2018-data-root` default.
    pub const DEFAULT_DATA_ROOT: &'static str = "data-posetrack2018";
    /// openpifpaf's `--posetrack-eval-long-edge` default.
    pub const DEFAULT_LONG_EDGE: u32 = 801;
}

/// A tracking network ready to be evaluated on PoseTrack sequences.
pub struct PoseTrackEvaluator {
    tracker: Tracker,
    /// The sequence files, read.
    files: Vec<(PathBuf, PoseTrack18)>,
    data_root: PathBuf,
}

/// A PoseTrack evaluation's numbers.
pub struct PoseTrackEvaluated {
    /// poseval's AP per joint.
    pub ap: ApMetrics,
    /// poseval's MOTA, MOTP, precision and recall per joint.
    pub tracking: TrackingMetrics,
    /// The predictions per sequence file, as openpifpaf's metric writes them.
    pub predictions: Vec<(PathBuf, PoseTrackWriter)>,
    /// The frames evaluated.
    pub n_images: usize,
    /// Time in the network, in the decoder, and in all.
    pub nn_time: Duration,
    /// See `nn_time`.
    pub decoder_time: Duration,
    /// See `nn_time`.
    pub total_time: Duration,
}

impl PoseTrackEvaluated {
    /// The names of [`stats`](Self::stats).
    pub const NAMES: [&'static str; 4] = ["MOTA", "AP_wrists", "AP_ankles", "AP"];

    /// openpifpaf's `Posetrack.stats()`: total MOTA, the AP of the wrists, of the ankles, the
    /// total AP.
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

impl PoseTrackEvaluator {
    /// Reads the sequence files and builds the tracker of `network`.
    pub fn new(network: Network, config: &PoseTrackConfig) -> Result<Self> {
        let preprocess = Preprocess::eval(config.long_edge, Preprocess::padding(config.long_edge, 1)?)?;
        let files =
            config.files.iter().map(|path| Ok((path.clone(), PoseTrack18::read(path)?))).collect::<Result<Vec<_>>>()?;
        let tracker = Tracker::new(network, preprocess, &config.tracker)?;
        Ok(Self { tracker, files, data_root: config.data_root.clone() })
    }

    /// The number of frames [`evaluate`](Self::evaluate) runs on.
    pub fn n_images(&self) -> usize {
        self.files.iter().map(|(_, file)| file.images.len()).sum()
    }

    /// Tracks every sequence, calling `progress(frames done, frames in all)` after each frame,
    /// and scores the tracks. An error names the sequence file.
    pub fn evaluate(&mut self, progress: &mut dyn FnMut(usize, usize)) -> Result<PoseTrackEvaluated> {
        let total = self.n_images();
        let started = Instant::now();
        let (mut nn_time, mut decoder_time, mut n_images) = (Duration::ZERO, Duration::ZERO, 0);
        let mut sequences: Vec<Sequence> = Vec::with_capacity(self.files.len());
        let mut predictions = Vec::with_capacity(self.files.len());
        for (path, gt) in &self.files {
            let in_sequence = |error: Error| Error::InSequence { path: path.clone(), error: Box::new(error) };
            // a fresh tracker and feature cache per sequence
            self.tracker.reset();
            let images: Vec<PathBuf> = gt.images.iter().map(|image| self.data_root.join(&image.file_name)).collect();
            let frames = images.into_iter().enumerate().map(|(index, file)| {
                let image = read_image(&file)?;
                Ok(Frame { index: index as u64, image, timestamp_s: 0.0, path: Some(file) })
            });
            let mut writer = PoseTrackWriter::default();
            for tracked in self.tracker.track_frames(frames) {
                let TrackedFrame { frame, poses, timing } = tracked.map_err(in_sequence)?;
                let image = &gt.images[frame.index as usize];
                let (width, height) = frame.image.dimensions();
                let written = PoseTrackImage::new(image.file_name.clone(), image.image_id());
                writer.add_frame(written, width, height, &poses);
                (nn_time, decoder_time, n_images) =
                    (nn_time + timing.network, decoder_time + timing.decoder, n_images + 1);
                progress(n_images, total);
            }
            sequences.push(sequence_of_posetrack18(gt, path, writer.document())?);
            predictions.push((path.clone(), writer));
        }
        let total_time = started.elapsed();
        let ap = evaluate_ap(&sequences);
        let tracking = evaluate_tracking(&sequences)?;
        Ok(PoseTrackEvaluated { ap, tracking, predictions, n_images, nn_time, decoder_time, total_time })
    }
}
