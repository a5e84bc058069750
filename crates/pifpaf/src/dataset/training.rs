//! Training data (openpifpaf `CocoDataset` with `annotation_filter` and its `DataLoader`): the
//! images of a keypoint dataset that show at least one person with a keypoint, each decoded,
//! augmented ([`crate::augment`]) and encoded into every head's targets on worker threads, and
//! stacked into batches that a background thread prepares ahead of the training loop (a
//! bounded queue of two batches).
//!
//! Every sample's random choices come from the run's seed, the epoch and the sample's place in
//! the epoch, and the epoch's order from the seed and the epoch: a run, and a resumed run,
//! see the same batches.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, sync_channel};
use std::thread::JoinHandle;

use ndarray::{Array4, Array5, Axis, Slice};
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;

use super::coco::CocoKeypoints;
use super::posetrack::PoseTrackPairs;
use crate::augment::pair::PairConfig;
use crate::augment::{self, AugmentConfig, Sample};
use crate::encoder::caf::CafEncoder;
use crate::encoder::cif::CifEncoder;
use crate::encoder::tcaf::{TcafEncoder, TrackedGroundTruth};
use crate::headmeta::HeadMeta;
use crate::metadata::PoseMeta;
use crate::preprocess::{normalize, read_image};
use crate::{Error, Result};

/// The encoder of one head.
#[derive(Debug, Clone)]
enum HeadEncoder {
    Cif(CifEncoder),
    Caf(CafEncoder),
    Tcaf(TcafEncoder),
}

/// How samples are transformed.
#[derive(Debug, Clone, PartialEq)]
pub enum Transforms {
    /// The training augmentations.
    Train(AugmentConfig),
    /// No augmentation (validation): rescale and pad to this square edge.
    Eval(u32),
    /// Frame pairs made from single images, for tracking networks ([`augment::pair`]; openpifpaf
    /// validates with the same augmented pairs).
    Pairs(PairConfig),
}

/// Where the samples come from.
#[derive(Debug)]
enum Source {
    /// The selected images of a COCO keypoint file.
    Coco { coco: CocoKeypoints, image_dir: PathBuf, ids: Vec<u64> },
    /// PoseTrack 2018 frame pairs.
    PoseTrack(PoseTrackPairs),
}

/// A dataset ready to be encoded for training.
#[derive(Debug)]
pub struct TrainingData {
    source: Source,
    pose: &'static PoseMeta,
    encoders: Vec<HeadEncoder>,
    transforms: Transforms,
}

/// One encoded sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoded {
    /// The normalized image, `(3, height, width)` row-major; for a pair, frame A then frame B.
    pub images: Vec<Vec<f32>>,
    /// `[3, height, width]`.
    pub shape: [usize; 3],
    /// Every head's targets, `(fields, target components, h, w)`.
    pub targets: Vec<Array4<f32>>,
}

/// A batch: images and every head's targets.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Normalized images, `[batch, 3, edge, edge]` row-major; for pairs `[2 batch, ...]`, each
    /// sample's frames A and B in a row (openpifpaf's `collate_tracking_images_targets_meta`).
    pub images: Vec<f32>,
    /// The images' shape.
    pub shape: [usize; 4],
    /// Per head, the targets `[batch, fields, target components, h, w]`.
    pub targets: Vec<Array5<f32>>,
    /// The images' ids.
    pub image_ids: Vec<u64>,
}

impl Batch {
    /// The batch in `n` equal shares of consecutive samples, a pair's two frames together: the
    /// shards of data-parallel training, one per device (openpifpaf's `DistributedSampler` gives
    /// each process its own samples).
    pub fn split(&self, n: usize) -> Result<Vec<Batch>> {
        let samples = self.image_ids.len();
        if n == 0 || !samples.is_multiple_of(n) || !self.shape[0].is_multiple_of(samples.max(1)) {
            return Err(Error::invalid(
                "batch",
                format!("{samples} samples ({} images) do not split into {n} equal shards", self.shape[0]),
            ));
        }
        let m = samples / n;
        let floats = self.images.len() / samples;
        let frames = self.shape[0] / samples;
        Ok((0..n)
            .map(|k| {
                let range = k * m..(k + 1) * m;
                Batch {
                    images: self.images[range.start * floats..range.end * floats].to_vec(),
                    shape: [frames * m, self.shape[1], self.shape[2], self.shape[3]],
                    targets: self
                        .targets
                        .iter()
                        .map(|t| t.slice_axis(Axis(0), Slice::from(range.clone())).to_owned())
                        .collect(),
                    image_ids: self.image_ids[range].to_vec(),
                }
            })
            .collect())
    }
}

impl TrainingData {
    /// The images of `coco` (in `image_dir`) with at least `min_kp_anns` non-crowd annotations
    /// with a visible keypoint, encoded for `heads` (CIF, CAF and optionally the dense CAF, as
    /// openpifpaf's keypoint datamodules) of a dataset with pose `pose`.
    pub fn new(
        coco: CocoKeypoints,
        image_dir: &Path,
        pose: &'static PoseMeta,
        heads: &[HeadMeta],
        transforms: Transforms,
        min_kp_anns: usize,
    ) -> Result<Self> {
        let encoders = encoders(heads, pose, &transforms)?;
        let ids: Vec<u64> = coco.images_with_people(min_kp_anns.max(1)).iter().map(|image| image.id).collect();
        if ids.is_empty() {
            return Err(Error::invalid(
                coco.path().display().to_string(),
                format!("no image has {} annotated people with keypoints", min_kp_anns.max(1)),
            ));
        }
        let source = Source::Coco { coco, image_dir: image_dir.to_owned(), ids };
        Ok(Self { source, pose, encoders, transforms })
    }

    /// The frame pairs of `pairs`, for the heads of a tracking network (CIF, CAF and TCAF), with
    /// the pair transforms of `config` (openpifpaf's `Posetrack2018` data module).
    pub fn posetrack(
        pairs: PoseTrackPairs,
        pose: &'static PoseMeta,
        heads: &[HeadMeta],
        config: PairConfig,
    ) -> Result<Self> {
        let transforms = Transforms::Pairs(config);
        let encoders = encoders(heads, pose, &transforms)?;
        Ok(Self { source: Source::PoseTrack(pairs), pose, encoders, transforms })
    }

    /// The CIF and CAF encoders with `bmin` pixels (`--cocokp-bmin`, `--apollo-bmin`, ...;
    /// 0.1 unless set). The TCAF encoder keeps its own.
    pub fn with_bmin(mut self, bmin: f64) -> Self {
        for encoder in &mut self.encoders {
            match encoder {
                HeadEncoder::Cif(e) => e.bmin = bmin,
                HeadEncoder::Caf(e) => e.bmin = bmin,
                HeadEncoder::Tcaf(_) => {}
            }
        }
        self
    }

    /// The number of images used.
    pub fn len(&self) -> usize {
        match &self.source {
            Source::Coco { ids, .. } => ids.len(),
            Source::PoseTrack(pairs) => pairs.len(),
        }
    }

    /// Whether no image is used (never: [`new`](Self::new) refuses that).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Decodes, transforms and encodes image `index` of the dataset (random choices from
    /// `rng`): the normalized image and every head's targets.
    pub fn sample(&self, index: usize, rng: &mut StdRng) -> Result<Encoded> {
        if let Source::PoseTrack(pairs) = &self.source {
            return self.posetrack_sample(pairs, index, rng);
        }
        let (sample, path) = self.read(index)?;
        let named = |e: Error| Error::invalid(path.display().to_string(), e.to_string());
        let frames = match &self.transforms {
            Transforms::Train(config) => vec![augment::train(sample, self.pose, config, rng).map_err(named)?],
            Transforms::Eval(edge) => vec![augment::eval(sample, *edge).map_err(named)?],
            Transforms::Pairs(config) => {
                // the replacing frame of `RandomizeOneFrame`: another image, drawn from the seed,
                // read only when it replaces one
                let n = self.len();
                let other = (n > 1).then(|| (index + rng.random_range(1..n)) % n);
                let read = other.map(|j| move || self.read(j).map(|(sample, _)| sample));
                let read = read.as_ref().map(|read| read as &dyn Fn() -> Result<Sample>);
                augment::pair::single_image_pair(sample, read, self.pose, config, rng).map_err(named)?.to_vec()
            }
        };
        self.encode(frames).map_err(named)
    }

    /// PoseTrack pair `index`: its frames through the pair transforms, the replacing frame of
    /// `RandomizeOneFrame` the current frame of another pair drawn from the seed, its people on
    /// other tracks when it is of another sequence.
    fn posetrack_sample(&self, pairs: &PoseTrackPairs, index: usize, rng: &mut StdRng) -> Result<Encoded> {
        let Transforms::Pairs(config) = &self.transforms else {
            return Err(Error::invalid("PoseTrack", "pairs need the pair transforms"));
        };
        let frames = pairs.read(index)?;
        let n = pairs.len();
        let other = (n > 1).then(|| (index + rng.random_range(1..n)) % n);
        let read = other.map(|j| {
            move || -> Result<Sample> {
                let [other, _] = pairs.read(j)?;
                let same_sequence = pairs.sequence(j) == pairs.sequence(index);
                Ok(if same_sequence { other } else { augment::pair::other_tracks(other) })
            }
        });
        let read = read.as_ref().map(|read| read as &dyn Fn() -> Result<Sample>);
        let what = || format!("PoseTrack pair {index}");
        let frames = augment::pair::frame_pair(frames, read, self.pose, config, rng)
            .map_err(|e| Error::invalid(what(), e.to_string()))?;
        self.encode(frames.to_vec()).map_err(|e| Error::invalid(what(), e.to_string()))
    }

    /// Every head's targets of `frames` (one frame, or a pair: current then previous).
    fn encode(&self, frames: Vec<Sample>) -> Result<Encoded> {
        let current = &frames[0];
        let (w, h) = current.image.dimensions();
        let size = (w as usize, h as usize);
        let tracked = |frame: &Sample| -> Vec<TrackedGroundTruth> {
            frame
                .annotations
                .iter()
                .zip(&frame.track_ids)
                .map(|(truth, &track_id)| TrackedGroundTruth { track_id, truth: truth.clone() })
                .collect()
        };
        let targets = self
            .encoders
            .iter()
            .map(|encoder| match encoder {
                HeadEncoder::Cif(e) => e.encode(&current.annotations, size, Some(current.valid_area)),
                HeadEncoder::Caf(e) => e.encode(&current.annotations, size, Some(current.valid_area)),
                HeadEncoder::Tcaf(e) => match frames.get(1) {
                    Some(previous) => e.encode(&tracked(current), &tracked(previous), size),
                    None => e.encode(&[], &[], size),
                },
            })
            .collect();
        if let Some(other) = frames.iter().find(|f| f.image.dimensions() != (w, h)) {
            return Err(Error::invalid("pair", format!("frames of {:?} and {:?}", (w, h), other.image.dimensions())));
        }
        let images = frames.iter().map(|frame| normalize(&frame.image)).collect();
        Ok(Encoded { images, shape: [3, h as usize, w as usize], targets })
    }

    /// Image `index` with its annotations, and its file.
    fn read(&self, index: usize) -> Result<(Sample, PathBuf)> {
        let Source::Coco { coco, image_dir, ids } = &self.source else {
            return Err(Error::invalid("dataset", "not a COCO dataset"));
        };
        let id = ids[index];
        let entry = coco.image(id).ok_or_else(|| Error::invalid("dataset", format!("no image {id}")))?;
        let path = image_dir.join(&entry.file_name);
        Ok((Sample::new(read_image(&path)?, coco.ground_truth(id).to_vec()), path))
    }

    /// The batches of epoch `epoch`: the images in an order shuffled by `(seed, epoch)` when
    /// `shuffle`, `batch_size` at a time, the last incomplete batch dropped (openpifpaf's
    /// `drop_last`), at most `limit` batches; prepared on a background thread.
    pub fn batches(
        self: &Arc<Self>,
        batch_size: usize,
        seed: u64,
        epoch: usize,
        shuffle: bool,
        limit: Option<usize>,
    ) -> Loader {
        let mut order: Vec<usize> = (0..self.len()).collect();
        if shuffle {
            order.shuffle(&mut StdRng::seed_from_u64(mix(seed, epoch as u64, u64::MAX)));
        }
        let batch_size = batch_size.max(1);
        let n = (order.len() / batch_size).min(limit.unwrap_or(usize::MAX));
        let (sender, receiver) = sync_channel(2);
        let data = Arc::clone(self);
        let handle = std::thread::spawn(move || {
            for b in 0..n {
                let batch = data.batch(&order[b * batch_size..(b + 1) * batch_size], seed, epoch, b * batch_size);
                if sender.send(batch).is_err() {
                    return;
                }
            }
        });
        Loader { receiver, handle: Some(handle), len: n }
    }

    fn batch(&self, indices: &[usize], seed: u64, epoch: usize, first: usize) -> Result<Batch> {
        let samples = indices
            .par_iter()
            .enumerate()
            .map(|(i, &index)| {
                self.sample(index, &mut StdRng::seed_from_u64(mix(seed, epoch as u64, (first + i) as u64)))
            })
            .collect::<Result<Vec<_>>>()?;
        let shape = samples[0].shape;
        if let Some(other) = samples.iter().find(|s| s.shape != shape) {
            return Err(Error::invalid(
                "batch",
                format!("images of shapes {shape:?} and {:?} do not stack", other.shape),
            ));
        }
        let frames = samples[0].images.len();
        let images = samples.iter().flat_map(|s| s.images.iter().flatten().copied()).collect();
        let targets = (0..self.encoders.len())
            .map(|head| {
                let views: Vec<_> = samples.iter().map(|s| s.targets[head].view()).collect();
                ndarray::stack(Axis(0), &views).map_err(|e| Error::invalid("batch", e.to_string()))
            })
            .collect::<Result<_>>()?;
        let image_ids = indices
            .iter()
            .map(|&i| match &self.source {
                Source::Coco { ids, .. } => ids[i],
                Source::PoseTrack(_) => i as u64,
            })
            .collect();
        Ok(Batch { images, shape: [frames * indices.len(), shape[0], shape[1], shape[2]], targets, image_ids })
    }
}

/// The encoders of `heads`: CIF, CAF, optionally the dense CAF, and a TCAF exactly when the
/// samples are frame pairs.
fn encoders(heads: &[HeadMeta], pose: &PoseMeta, transforms: &Transforms) -> Result<Vec<HeadEncoder>> {
    let bad_heads = || Error::invalid("heads", "expected CIF, CAF, at most a dense CAF, and a TCAF for pairs");
    let (cif, caf, rest) = match heads {
        [HeadMeta::Cif(cif), HeadMeta::Caf(caf), rest @ ..] => (cif, caf, rest),
        _ => return Err(bad_heads()),
    };
    let mut encoders =
        vec![HeadEncoder::Cif(CifEncoder::new(cif)), HeadEncoder::Caf(CafEncoder::new(caf, pose.upright_pose))];
    let (dense, tcaf) = match rest {
        [] => (None, None),
        [HeadMeta::Caf(dense)] => (Some(dense), None),
        [HeadMeta::Tcaf(tcaf)] => (None, Some(tcaf)),
        [HeadMeta::Caf(dense), HeadMeta::Tcaf(tcaf)] => (Some(dense), Some(tcaf)),
        _ => return Err(bad_heads()),
    };
    if let Some(dense) = dense {
        encoders.push(HeadEncoder::Caf(CafEncoder::dense(dense, caf, pose.upright_pose)));
    }
    match (tcaf, matches!(transforms, Transforms::Pairs(_))) {
        (Some(tcaf), true) => encoders.push(HeadEncoder::Tcaf(TcafEncoder::new(tcaf, pose.upright_pose))),
        (None, false) => {}
        (Some(_), false) => return Err(Error::invalid("heads", "a TCAF head trains on frame pairs")),
        (None, true) => return Err(Error::invalid("heads", "frame pairs train a TCAF head, and there is none")),
    }
    Ok(encoders)
}

/// A seed from the run's seed, the epoch and a position (splitmix64 finalizer of their mix).
fn mix(seed: u64, epoch: u64, position: u64) -> u64 {
    let mut z = seed ^ epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ position.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The batches of an epoch, as a background thread prepares them.
pub struct Loader {
    receiver: Receiver<Result<Batch>>,
    handle: Option<JoinHandle<()>>,
    len: usize,
}

impl Loader {
    /// The number of batches.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no batches.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl Iterator for Loader {
    type Item = Result<Batch>;

    fn next(&mut self) -> Option<Self::Item> {
        match self.receiver.recv() {
            Ok(batch) => Some(batch),
            Err(_) => {
                if let Some(handle) = self.handle.take()
                    && handle.join().is_err()
                {
                    return Some(Err(Error::invalid("data loader", "a worker thread panicked")));
                }
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four frame pairs: sample `s`, frame `f` has every value `10 s + f`; its targets `s`.
    fn pairs() -> Batch {
        let images = (0..4).flat_map(|s| (0..2).flat_map(move |f| vec![(10 * s + f) as f32; 3 * 2 * 2])).collect();
        let targets = vec![Array5::from_shape_fn((4, 2, 3, 1, 1), |(s, ..)| s as f32)];
        Batch { images, shape: [8, 3, 2, 2], targets, image_ids: vec![7, 8, 9, 10] }
    }

    #[test]
    fn shards_keep_a_pairs_frames_together_and_join_to_the_batch() {
        let batch = pairs();
        let shards = batch.split(2).unwrap();
        assert_eq!(shards.len(), 2);
        assert_eq!(shards[1].shape, [4, 3, 2, 2]);
        assert_eq!(shards[1].image_ids, [9, 10]);
        assert_eq!(shards[1].images[0], 20.0);
        assert_eq!(shards[1].images[12], 21.0);
        assert_eq!(shards[1].targets[0].index_axis(Axis(0), 0).iter().next(), Some(&2.0));
        let images: Vec<f32> = shards.iter().flat_map(|s| s.images.iter().copied()).collect();
        assert_eq!(images, batch.images);
        let views: Vec<_> = shards.iter().map(|s| s.targets[0].view()).collect();
        assert_eq!(ndarray::concatenate(Axis(0), &views).unwrap(), batch.targets[0]);
        assert_eq!(batch.split(1).unwrap(), std::slice::from_ref(&batch));
    }

    #[test]
    fn uneven_shards_are_an_error() {
        assert!(pairs().split(3).is_err());
        assert!(pairs().split(0).is_err());
    }
}
