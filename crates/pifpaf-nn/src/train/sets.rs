//! The datasets of a training run (openpifpaf `MultiDataModule`): each one's heads, as its data
//! module builds them, at its place in the network's heads, and its training and validation
//! data encoded for those heads only.

use std::ops::Range;
use std::path::PathBuf;
use std::sync::Arc;

use pifpaf::augment::AugmentConfig;
use pifpaf::augment::pair::PairConfig;
use pifpaf::dataset::coco::CocoKeypoints;
use pifpaf::dataset::multi::TrainingSet;
use pifpaf::dataset::posetrack::PoseTrackPairs;
use pifpaf::dataset::training::{Batch, Loader, TrainingData, Transforms};
use pifpaf::headmeta::{HeadMeta, PoseHeads, Strides, TrackingHeads};
use pifpaf::metadata::{Dataset, Rotations, TrainingDefaults};

use crate::loss::{CompositeLoss, HeadTargets};
use crate::{Device, Error, Result, RunSetting, Tensor, TensorData};

/// One dataset's data and encoding settings, resolved from its data module's defaults
/// ([`TrainingDefaults`]) and what the user set.
#[derive(Debug, Clone, PartialEq)]
pub struct DataSettings {
    /// The dataset's defaults.
    pub defaults: &'static TrainingDefaults,
    /// Training annotations and images.
    pub train: (PathBuf, PathBuf),
    /// Validation annotations and images, when validating.
    pub val: Option<(PathBuf, PathBuf)>,
    /// The heads' upsample stride.
    pub upsample: usize,
    /// The dense head too.
    pub dense: bool,
    /// The training augmentation; `None`: rescale and pad to `square_edge` only.
    pub augment: Option<AugmentConfig>,
    /// Side of the square training images.
    pub square_edge: u32,
    /// Images need this many annotated people.
    pub min_kp_anns: usize,
    /// The encoders' b_min in pixels.
    pub bmin: f64,
    /// The CIF and CAF fields' training weights, if any.
    pub training_weights: Option<(Vec<f32>, Vec<f32>)>,
}

/// A run setting that does not fit.
/// One dataset of a run.
#[derive(Debug)]
pub(crate) struct Part {
    /// The dataset.
    pub set: TrainingSet,
    /// Its data settings.
    pub data: DataSettings,
    /// Where its heads are among the network's.
    pub heads: Range<usize>,
    /// Its training data.
    pub train: Arc<TrainingData>,
    /// Its validation data, when validating.
    pub val: Option<Arc<TrainingData>>,
}

impl DataSettings {
    /// `dataset`'s data module defaults (openpifpaf's: its square edge, upsample stride,
    /// augmentation, `min_kp_anns`, `bmin`), training on the annotations and images of `train`,
    /// no validation.
    pub fn new(dataset: Dataset, train: (PathBuf, PathBuf)) -> Result<Self> {
        let defaults = dataset
            .training()
            .ok_or_else(|| Error::unfit(RunSetting::Dataset, format!("{dataset}: not trainable here yet")))?;
        Ok(Self {
            defaults,
            train,
            val: None,
            upsample: defaults.upsample_stride,
            dense: false,
            augment: Some(AugmentConfig::for_dataset(defaults)),
            square_edge: defaults.square_edge,
            min_kp_anns: defaults.min_kp_anns,
            bmin: defaults.bmin,
            training_weights: None,
        })
    }
}

/// The heads `set`'s data module builds (openpifpaf's `head_metas`): CIF, CAF, the dense CAF
/// when asked for, and for frame pairs a TCAF.
pub fn head_metas(set: TrainingSet, data: &DataSettings) -> Result<Vec<HeadMeta>> {
    let strides = Strides::new(16, data.upsample)?;
    let dataset = set.dataset();
    Ok(match set.pairs() {
        true if data.dense => return Err(Error::unfit(RunSetting::Dense, "not with frame pairs yet")),
        true => {
            let heads = TrackingHeads::for_pose(set.headmeta_dataset(), dataset.pose(), strides);
            vec![HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf), HeadMeta::Tcaf(heads.tcaf)]
        }
        false => {
            let heads = PoseHeads::new(dataset, strides, data.dense)?;
            let mut metas = vec![HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf)];
            metas.extend(heads.dense.map(HeadMeta::Caf));
            metas
        }
    })
}

/// Where each dataset's heads are among `heads` (a network's): all of them for one dataset; for
/// several, the datasets' heads in the run's order, each a run of heads with the dataset's
/// head-meta name, as openpifpaf's `MultiDataModule` concatenates them.
pub fn head_ranges(heads: &[HeadMeta], sets: &[TrainingSet]) -> Result<Vec<Range<usize>>> {
    if let [set] = sets {
        check_heads(heads, *set)?;
        return Ok(std::iter::once(0..heads.len()).collect());
    }
    let mut ranges = Vec::with_capacity(sets.len());
    let mut start = 0;
    for &set in sets {
        let n = heads[start..].iter().take_while(|h| h.dataset() == set.headmeta_dataset()).count();
        if n == 0 {
            let found: Vec<String> = heads.iter().map(|h| format!("{}.{}", h.dataset(), h.name())).collect();
            let reason = format!("the network's heads ({}) have none of {set} at head {start}", found.join(", "));
            return Err(Error::unfit(RunSetting::Dataset, reason));
        }
        check_heads(&heads[start..start + n], set)?;
        ranges.push(start..start + n);
        start += n;
    }
    if start != heads.len() {
        let reason = format!("the network has {} heads after those of the datasets", heads.len() - start);
        return Err(Error::unfit(RunSetting::Dataset, reason));
    }
    Ok(ranges)
}

/// Fails unless the CIF and CAF heads are the dataset's keypoints and skeleton (a checkpoint
/// of another dataset would need new heads, which fine-tuning does not make yet).
fn check_heads(heads: &[HeadMeta], set: TrainingSet) -> Result<()> {
    let pose = set.dataset().pose();
    for head in heads {
        let fits = match head {
            HeadMeta::Cif(m) => m.keypoints.iter().eq(pose.keypoints),
            HeadMeta::Caf(m) if m.name == "caf" => m.keypoints.iter().eq(pose.keypoints) && m.skeleton == pose.skeleton,
            _ => true,
        };
        if !fits {
            let reason = format!(
                "the network's head {} is for {} ({} fields), not for {set}",
                head.name(),
                head.dataset(),
                head.layout().n_fields
            );
            return Err(Error::unfit(RunSetting::Dataset, reason));
        }
    }
    Ok(())
}

impl Part {
    /// `set`'s training (and validation) data for its `heads` at `range` of the network.
    pub fn open(
        set: TrainingSet,
        data: DataSettings,
        heads: &[HeadMeta],
        range: Range<usize>,
        max_shift: f64,
    ) -> Result<Self> {
        let own = &heads[range.clone()];
        // a tracking network trains on pairs, and openpifpaf validates it on augmented pairs too
        let pairs = set.pairs() || own.iter().any(|h| matches!(h, HeadMeta::Tcaf(_)));
        let edge = data.square_edge;
        let (transforms, val_transforms) = match (pairs, data.augment.clone()) {
            (true, None) => return Err(Error::unfit(RunSetting::Augmentation, "not for frame pairs yet")),
            (true, Some(augment)) => {
                // single images turn as CocoKpSt's and blur after the pad; PoseTrack's pairs
                // keep their data module's rotations and have no blur
                let single_images = !set.dataset().frame_pairs();
                let blur = if single_images { augment.blur } else { 0.0 };
                let rotations = match single_images {
                    true => Rotations::single_image_pairs(augment.rotations.by90),
                    false => augment.rotations,
                };
                let augment = AugmentConfig { rotations, blur: 0.0, ..augment };
                let pairs = Transforms::Pairs(PairConfig { augment, max_shift, blur, ..Default::default() });
                (pairs.clone(), pairs)
            }
            (false, None) => (Transforms::Eval(edge), Transforms::Eval(edge)),
            (false, Some(augment)) => (Transforms::Train(augment), Transforms::Eval(edge)),
        };
        let train = open(set, &data, &data.train, own, transforms)?;
        let val = data.val.as_ref().map(|val| open(set, &data, val, own, val_transforms)).transpose()?;
        Ok(Self { set, data, heads: range, train, val })
    }

    /// The losses of this dataset's heads, with its fields' training weights.
    pub fn losses(&self, heads: &[HeadMeta]) -> Result<Vec<CompositeLoss>> {
        heads[self.heads.clone()]
            .iter()
            .map(|meta| {
                let weights = self.data.training_weights.as_ref().and_then(|(cif, caf)| match meta {
                    HeadMeta::Cif(_) => Some(cif.clone()),
                    HeadMeta::Caf(m) if m.name == "caf" => Some(caf.clone()),
                    _ => None,
                });
                CompositeLoss::new(meta, weights)
            })
            .collect()
    }

    /// A batch of this dataset as tensors: the images on the training device, and per head of
    /// the network (`heads`) its targets, `None` for the other datasets' heads (openpifpaf's
    /// `MultiLoader` leaves them `None`).
    pub fn tensors(
        &self,
        batch: &Batch,
        heads: &[HeadMeta],
        device: &Device,
    ) -> Result<(Tensor<4>, Vec<Option<HeadTargets>>)> {
        let images = Tensor::<4>::from_data(TensorData::new(batch.images.clone(), batch.shape), device);
        let mut targets: Vec<Option<HeadTargets>> = (0..heads.len()).map(|_| None).collect();
        for ((slot, meta), t) in
            targets[self.heads.clone()].iter_mut().zip(&heads[self.heads.clone()]).zip(&batch.targets)
        {
            *slot = Some(HeadTargets::new(meta.layout(), t.view(), device)?);
        }
        Ok((images, targets))
    }
}

/// Every dataset's batches of `epoch` (of the data `data` picks), `batch_size` a batch, as many
/// as `order` takes of it; each dataset's order shuffled from `seed` and its place in
/// the run (the first's from `seed` itself, as a run on one dataset).
pub(crate) fn loaders<'a>(
    parts: &'a [Part],
    order: &[usize],
    data: impl Fn(&'a Part) -> Option<&'a Arc<TrainingData>>,
    (batch_size, seed): (usize, u64),
    epoch: usize,
    shuffle: bool,
) -> Vec<Option<Loader>> {
    parts
        .iter()
        .enumerate()
        .map(|(i, part)| {
            let n = order.iter().filter(|&&d| d == i).count();
            let seed = seed.wrapping_add((i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            data(part).map(|data| data.batches(batch_size, seed, epoch, shuffle, Some(n)))
        })
        .collect()
}

/// The next batch of `part`'s loader.
pub(crate) fn next_batch(loader: &mut Option<Loader>, part: &Part) -> Result<Batch> {
    match loader.as_mut().and_then(Iterator::next) {
        Some(batch) => Ok(batch?),
        None => Err(Error::Training(format!("{}: the data loader ended early", part.set))),
    }
}

/// The data of `set` at `paths` (annotations, images), encoded for its heads `heads`.
fn open(
    set: TrainingSet,
    data: &DataSettings,
    (annotations, images): &(PathBuf, PathBuf),
    heads: &[HeadMeta],
    transforms: Transforms,
) -> Result<Arc<TrainingData>> {
    let pose = set.dataset().pose();
    let training = match (set.dataset().frame_pairs(), transforms) {
        // PoseTrack: the sequence files (a folder of them, or one) and the data root
        (true, Transforms::Pairs(config)) => {
            let files = pifpaf::posetrack::sequence_files(annotations)?;
            let pairs = PoseTrackPairs::open(&files, images, pose.n_keypoints())?;
            TrainingData::posetrack(pairs, pose, heads, config)?
        }
        (true, _) => {
            let reason = format!("{} trains a tracking network on frame pairs", set.dataset());
            return Err(Error::unfit(RunSetting::Dataset, reason));
        }
        (_, transforms) => {
            let coco = CocoKeypoints::open(annotations, data.defaults.category_id, pose.n_keypoints())?;
            TrainingData::new(coco, images, pose, heads, transforms, data.min_kp_anns)?
        }
    };
    Ok(Arc::new(training.with_bmin(data.bmin)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metas(dataset: Dataset) -> Vec<HeadMeta> {
        let heads = PoseHeads::new(dataset, Strides::new(16, 1).unwrap(), false).unwrap();
        vec![HeadMeta::Cif(heads.cif), HeadMeta::Caf(heads.caf)]
    }

    #[test]
    fn each_dataset_finds_its_heads_in_order() {
        let (coco, animal) = (TrainingSet::Dataset(Dataset::COCOKP), TrainingSet::Dataset(Dataset::ANIMALPOSE));
        let heads: Vec<HeadMeta> = metas(Dataset::COCOKP).into_iter().chain(metas(Dataset::ANIMALPOSE)).collect();
        assert_eq!(head_ranges(&heads, &[coco, animal]).unwrap(), [0..2, 2..4]);
        let err = head_ranges(&heads, &[animal, coco]).unwrap_err().to_string();
        assert!(err.contains("none of animal at head 0"), "{err}");
        let err = head_ranges(&heads[..2], &[coco, animal]).unwrap_err().to_string();
        assert!(err.contains("none of animal at head 2"), "{err}");
        let crowd = TrainingSet::Dataset(Dataset::CROWDPOSE);
        let err = head_ranges(&heads[..2], &[crowd]).unwrap_err().to_string();
        assert!(err.contains("not for crowdpose"), "{err}");
    }
}
