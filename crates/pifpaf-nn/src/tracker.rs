//! Online pose tracking of a video (paper Sec. IV-B; openpifpaf `video` with a tracking
//! decoder): frames in, each frame's poses with their track ids out, in the frames' own
//! pixels, no future frame used.
//!
//! A [`Tracker`] holds the network, the preprocessing and a tracking decoder bound to the
//! network's heads: [`TrackingPose`] (the paper's, through the TCAF of a tracking network, whose
//! feature cache pairs each frame with the previous one) or [`PoseSimilarity`] (the baselines of
//! paper Table V, on any network). [`Tracker::track`] takes one frame; [`Tracker::track_frames`]
//! a whole source through three overlapping stages (read, network, track) as `predict` runs its images.

use std::ops::Deref;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ndarray::Array4;
use pifpaf::decoder::CifCafConfig;
use pifpaf::image::{ImageBuffer, Rgb};
use pifpaf::preprocess::{InverseTransform, Prepared, Preprocess};
use pifpaf::tracking::{
    PoseDistance, PoseSimilarity, PoseSimilarityConfig, TrackConfig, TrackedPose, TrackingConfig, TrackingPose,
};
use pifpaf::video::Frame;

use crate::inference::first_image;
use crate::pipeline::Pipeline;
use crate::predictor::Timing;
use crate::tracking::FeatureCache;
use crate::{DeviceFields, Error, Network, Result};

/// The tracking decoders, with openpifpaf's names (`--decoder`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackingDecoder {
    /// `trackingpose`: spatio-temporal poses through the TCAF (a tracking network).
    TrackingPose,
    /// `posesimilarity`: single-image poses assigned to tracks by a pose distance.
    PoseSimilarity,
}

/// How a [`Tracker`] tracks, with openpifpaf's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerConfig {
    /// The decoder; `None`: `TrackingPose` for a tracking network, `PoseSimilarity` otherwise.
    pub decoder: Option<TrackingDecoder>,
    /// The pose distance of `PoseSimilarity`.
    pub distance: PoseDistance,
    /// When tracks are reported and kept.
    pub tracks: TrackConfig,
    /// `TrackingPose`: new one-frame tracks take over the ids of the most recently lost ones.
    pub track_recovery: bool,
    /// `TrackingPose`: each spatio-temporal pose starts from its best previous keypoint only.
    pub single_seed: bool,
    /// The CIF/CAF decoder under either.
    pub cif_caf: CifCafConfig,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        let tracking = TrackingConfig::default();
        Self {
            decoder: None,
            distance: PoseDistance::euclidean(),
            tracks: tracking.tracks,
            track_recovery: tracking.track_recovery,
            single_seed: tracking.single_seed,
            cif_caf: tracking.decoder,
        }
    }
}

/// A tracking decoder bound to the heads it reads.
enum Decoder {
    Tcaf(Box<TrackingPose>, [usize; 3]),
    Similarity(Box<PoseSimilarity>, [usize; 2]),
}

impl Decoder {
    fn new(network: &Network, config: &TrackerConfig) -> Result<Self> {
        let kind = config.decoder.unwrap_or(match network.shell.tcaf() {
            Some(_) => TrackingDecoder::TrackingPose,
            None => TrackingDecoder::PoseSimilarity,
        });
        Ok(match kind {
            TrackingDecoder::TrackingPose => {
                let tracking = TrackingConfig {
                    decoder: config.cif_caf.clone(),
                    tracks: config.tracks,
                    track_recovery: config.track_recovery,
                    single_seed: config.single_seed,
                };
                let (tracker, heads) = network.tracker(tracking)?;
                Self::Tcaf(Box::new(tracker), heads)
            }
            TrackingDecoder::PoseSimilarity => {
                let similarity = PoseSimilarityConfig {
                    decoder: config.cif_caf.clone(),
                    tracks: config.tracks,
                    distance: config.distance.clone(),
                };
                let (tracker, heads) = network.pose_similarity(similarity)?;
                Self::Similarity(Box::new(tracker), heads)
            }
        })
    }

    /// The good tracks' poses of the next frame, in the fields' input pixels.
    fn next(&mut self, fields: &[Array4<f32>]) -> Result<Vec<TrackedPose>> {
        let head = |i: usize| {
            fields.get(i).map(|f| f.view()).ok_or_else(|| Error::Input {
                what: "fields".into(),
                reason: format!("{} heads, the tracker reads head {i}", fields.len()),
            })
        };
        Ok(match self {
            Self::Tcaf(tracker, [cif, caf, tcaf]) => tracker.decode_frame(head(*cif)?, head(*caf)?, head(*tcaf)?)?,
            Self::Similarity(tracker, [cif, caf]) => tracker.decode_frame(head(*cif)?, head(*caf)?)?,
        })
    }

    fn reset(&mut self) {
        match self {
            Self::Tcaf(tracker, _) => tracker.reset(),
            Self::Similarity(tracker, _) => tracker.reset(),
        }
    }
}

/// A network, its preprocessing and a tracking decoder of its heads, and the state of the
/// sequence being tracked.
pub struct Tracker {
    network: Arc<Network>,
    preprocess: Preprocess,
    decoder: Decoder,
    /// The previous frame's features, for a tracking network's TCAF heads.
    cache: Arc<Mutex<FeatureCache>>,
}

/// One frame's tracked poses.
#[derive(Debug, Clone)]
pub struct TrackedFrame {
    /// The frame.
    pub frame: Frame,
    /// The good tracks' poses in the frame's own pixels.
    pub poses: Vec<TrackedPose>,
    /// Time in the network and in the tracking decoder.
    pub timing: Timing,
}

impl Tracker {
    /// A tracker of `network` with `preprocess` (openpifpaf's predictor's for video, its
    /// evaluation's for PoseTrack).
    pub fn new(network: Network, preprocess: Preprocess, config: &TrackerConfig) -> Result<Self> {
        config.tracks.validated()?;
        let decoder = Decoder::new(&network, config)?;
        Ok(Self { network: Arc::new(network), preprocess, decoder, cache: Arc::default() })
    }

    /// The network.
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Starts a new sequence: no tracks, no previous frame (openpifpaf's `LoaderWithReset`).
    pub fn reset(&mut self) {
        self.decoder.reset();
        *lock(&self.cache) = FeatureCache::new();
    }

    /// The next frame of the sequence, whose pixels may lie in any buffer (an
    /// [`RgbImage`](pifpaf::image::RgbImage), or borrowed).
    pub fn track<C: Deref<Target = [u8]>>(&mut self, image: &ImageBuffer<Rgb<u8>, C>) -> Result<Vec<TrackedPose>> {
        let prepared = self.preprocess.apply(image)?;
        let fields = self.network.frame_fields(&prepared, &mut lock(&self.cache))?;
        let poses = self.decoder.next(&fields)?;
        Ok(in_image(poses, &prepared.transform))
    }

    /// The frames of a source, in order, as they come: the source read and preprocessed on one
    /// thread, the network on another, the copy of the fields and the tracking on the caller's
    /// as it iterates. A frame the source fails on, or its error downstream, ends the stream.
    pub fn track_frames<I>(&mut self, frames: I) -> TrackedFrames<'_>
    where
        I: Iterator<Item = pifpaf::Result<Frame>> + Send + 'static,
    {
        let preprocess = self.preprocess;
        let load = move |frame: pifpaf::Result<Frame>| -> Result<(Frame, Prepared)> {
            let frame = frame?;
            let prepared = preprocess.apply(&frame.image)?;
            Ok((frame, prepared))
        };
        let (network, cache) = (Arc::clone(&self.network), Arc::clone(&self.cache));
        let pipeline = Pipeline::start(frames, 2, load, move |loaded, launched| {
            for item in loaded {
                let launch = item.and_then(|(frame, prepared)| {
                    let started = Instant::now();
                    let fields = network
                        .frame_fields_on_device(&prepared, &mut lock(&cache))
                        .map_err(|e| at_frame(frame.index, e))?;
                    Ok(Launched { frame, transform: prepared.transform, fields, network: started.elapsed() })
                });
                let failed = launch.is_err();
                if launched.send(launch).is_err() || failed {
                    return;
                }
            }
        });
        TrackedFrames { decoder: &mut self.decoder, pipeline }
    }
}

/// A frame the network has been given, its fields still on the device.
struct Launched {
    frame: Frame,
    transform: InverseTransform,
    fields: DeviceFields,
    network: Duration,
}

/// The tracked frames of [`Tracker::track_frames`], in order.
pub struct TrackedFrames<'a> {
    decoder: &'a mut Decoder,
    pipeline: Pipeline<Result<Launched>>,
}

impl Iterator for TrackedFrames<'_> {
    type Item = Result<TrackedFrame>;

    fn next(&mut self) -> Option<Self::Item> {
        let launched = match self.pipeline.next()? {
            Ok(launched) => launched,
            Err(error) => return Some(Err(error)),
        };
        let Launched { frame, transform, fields, network } = launched;
        let (started, index) = (Instant::now(), frame.index);
        let tracked = fields.to_host().and_then(first_image).and_then(|fields| {
            let copied = Instant::now();
            let poses = self.decoder.next(&fields)?;
            let timing = Timing { network: network + (copied - started), decoder: copied.elapsed() };
            Ok(TrackedFrame { poses: in_image(poses, &transform), frame, timing })
        });
        Some(tracked.map_err(|e| at_frame(index, e)))
    }
}

/// An error of the frame `index`.
fn at_frame(index: u64, error: Error) -> Error {
    Error::Input { what: format!("frame {index}"), reason: error.to_string() }
}

/// Poses from the fields' input pixels to the image's.
fn in_image(poses: Vec<TrackedPose>, transform: &InverseTransform) -> Vec<TrackedPose> {
    poses.into_iter().map(|p| TrackedPose { annotation: transform.apply(&p.annotation), ..p }).collect()
}

/// The feature cache, whatever a panicking holder left.
fn lock(cache: &Mutex<FeatureCache>) -> std::sync::MutexGuard<'_, FeatureCache> {
    cache.lock().unwrap_or_else(|e| e.into_inner())
}
