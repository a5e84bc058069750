//! Several datasets trained as one network (paper Fig. 4 and Sec. V-C; openpifpaf
//! `datasets.MultiDataModule` and `datasets.MultiLoader`): `--dataset` names them joined by
//! `-` ([`TrainingSet::parse_combination`]), the network has every dataset's heads in that
//! order, and the batches of an epoch alternate between the datasets by their weights
//! ([`DatasetWeights`], [`schedule`]), each batch of one dataset only.

use std::fmt;

use crate::metadata::Dataset;
use crate::{Error, Result};

/// A dataset `pifpaf train` trains on: a keypoint dataset, or openpifpaf's `cocokpst`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TrainingSet {
    /// A keypoint dataset, of single images (PoseTrack 2018: of frame pairs).
    Dataset(Dataset),
    /// openpifpaf's `cocokpst` (`plugins/posetrack/cocokpst.py`): COCO's single images as frame
    /// pairs with synthetic camera shifts, for tracking networks; COCO's pose and data flags.
    CocoKpSt,
}

impl TrainingSet {
    /// Every training set of the built-in datasets ([`Dataset::ALL`], `cocokpst` after
    /// `cocokp`), in the order their names are listed.
    pub fn all() -> Vec<TrainingSet> {
        let mut sets: Vec<TrainingSet> = Dataset::ALL.iter().copied().map(TrainingSet::Dataset).collect();
        sets.insert(1, TrainingSet::CocoKpSt);
        sets
    }

    /// The name `--dataset` reads: the dataset's ([`Dataset::name`]) or `cocokpst`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Dataset(dataset) => dataset.name(),
            Self::CocoKpSt => "cocokpst",
        }
    }

    /// The dataset whose pose, annotations and training defaults this set uses (`cocokp` for
    /// `cocokpst`).
    pub fn dataset(self) -> Dataset {
        match self {
            Self::Dataset(dataset) => dataset,
            Self::CocoKpSt => Dataset::COCOKP,
        }
    }

    /// The dataset string of this set's head metas (openpifpaf names `cocokpst`'s heads so).
    pub fn headmeta_dataset(self) -> &'static str {
        match self {
            Self::Dataset(dataset) => dataset.headmeta_dataset(),
            Self::CocoKpSt => "cocokpst",
        }
    }

    /// Whether the samples are frame pairs, for a tracking network.
    pub fn pairs(self) -> bool {
        match self {
            Self::Dataset(dataset) => dataset.frame_pairs(),
            Self::CocoKpSt => true,
        }
    }

    /// The training sets of `--dataset`: one name, or several joined by `-` as openpifpaf's
    /// `datasets.factory` splits them. Names that contain a dash themselves (`apollo-24`) are
    /// read whole: at every position the longest name that ends at a `-` or the end.
    ///
    /// `custom` is a dataset read from a spec file ([`Dataset::from_spec_file`]), named by its
    /// spec's name beside the built-in ones.
    ///
    /// Fails on an unknown name, a name given twice, two sets of one openpifpaf data module
    /// (the cars' `apollo`, whose flags they would share) and a mix of single images and frame
    /// pairs (a network takes one or the other).
    pub fn parse_combination(text: &str, custom: Option<Dataset>) -> Result<Vec<TrainingSet>> {
        let fail = |reason: String| Error::invalid(format!("datasets {text}"), reason);
        let known: Vec<TrainingSet> = Self::all().into_iter().chain(custom.map(TrainingSet::Dataset)).collect();
        let mut by_length = known.clone();
        by_length.sort_by_key(|set| std::cmp::Reverse(set.name().len()));
        let mut sets: Vec<TrainingSet> = Vec::new();
        let mut rest = text;
        loop {
            let found = by_length.iter().copied().find(|set| {
                rest.strip_prefix(set.name()).is_some_and(|after| after.is_empty() || after.starts_with('-'))
            });
            let Some(set) = found else {
                let unknown = rest.split('-').next().unwrap_or(rest);
                let known: Vec<&str> = known.iter().map(|s| s.name()).collect();
                let hint = if custom.is_none() { " (or a dataset spec's name)" } else { "" };
                return Err(fail(format!("`{unknown}` is not one of {}{hint}", known.join(", "))));
            };
            if sets.contains(&set) {
                return Err(fail(format!("{set} is given twice")));
            }
            if let Some(other) = sets.iter().find(|other| {
                other.dataset().headmeta_dataset() == set.dataset().headmeta_dataset() && other.pairs() == set.pairs()
            }) {
                return Err(fail(format!("{other} and {set} are one openpifpaf data module; train one of them")));
            }
            sets.push(set);
            rest = &rest[set.name().len()..];
            match rest.strip_prefix('-') {
                Some(next) => rest = next,
                None => break,
            }
        }
        if let (Some(single), Some(pairs)) = (sets.iter().find(|s| !s.pairs()), sets.iter().find(|s| s.pairs())) {
            return Err(fail(format!(
                "{single} has single images, {pairs} frame pairs: a network trains on one or the other"
            )));
        }
        Ok(sets)
    }
}

impl fmt::Display for TrainingSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The share of the batches each dataset gets (openpifpaf `--dataset-weights`, `MultiLoader`'s
/// `weights`): equal by default; `n - 1` weights given leave the rest to the last dataset; all
/// positive, normalized to sum 1.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetWeights(Vec<f64>);

impl DatasetWeights {
    /// The weights of `n` datasets from `--dataset-weights` (`given`, empty when not given).
    pub fn new(given: &[f64], n: usize) -> Result<Self> {
        let fail = || {
            Error::invalid(
                "dataset weights",
                format!("{given:?}: need {} or {n} positive weights", n.saturating_sub(1)),
            )
        };
        // the arithmetic of `MultiLoader.__init__`, in its order
        let mut weights = match given.len() {
            0 => vec![1.0 / n as f64; n],
            len if len + 1 == n => {
                let mut weights = given.to_vec();
                weights.push(1.0 - given.iter().sum::<f64>());
                weights
            }
            len if len == n => given.to_vec(),
            _ => return Err(fail()),
        };
        if n == 0 || !weights.iter().all(|w| w.is_finite() && *w > 0.0) {
            return Err(fail());
        }
        let sum: f64 = weights.iter().sum();
        weights.iter_mut().for_each(|w| *w /= sum);
        Ok(Self(weights))
    }

    /// The normalized weights, one per dataset.
    pub fn values(&self) -> &[f64] {
        &self.0
    }
}

/// Which dataset each batch of an epoch comes from, as openpifpaf's `MultiLoader.__iter__`
/// draws them from loaders of `batches[i]` batches: every next batch from the dataset with the
/// fewest batches loaded relative to its weight (the first of equals), until a dataset runs out
/// or the epoch has `MultiLoader.n_batches = int(min(batches[i] / weights[i]))` batches. With
/// equal weights two datasets alternate, the first dataset first.
///
/// # Panics
/// Never; `batches` and `weights` of different lengths make an empty schedule.
pub fn schedule(batches: &[usize], weights: &DatasetWeights) -> Vec<usize> {
    let weights = weights.values();
    if batches.len() != weights.len() || batches.is_empty() {
        return Vec::new();
    }
    let n_batches = batches.iter().zip(weights).map(|(&n, w)| n as f64 / w).fold(f64::INFINITY, f64::min) as usize;
    let mut loaded = vec![0usize; batches.len()];
    let mut order = Vec::with_capacity(n_batches);
    loop {
        let mut next = 0;
        for i in 1..loaded.len() {
            if (loaded[i] as f64 / weights[i]) < (loaded[next] as f64 / weights[next]) {
                next = i;
            }
        }
        if loaded[next] == batches[next] {
            break;
        }
        loaded[next] += 1;
        order.push(next);
        if order.len() >= n_batches {
            break;
        }
    }
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<&'static str>> {
        Ok(TrainingSet::parse_combination(text, None)?.into_iter().map(TrainingSet::name).collect())
    }

    #[test]
    fn a_spec_dataset_joins_by_its_name() {
        let spec =
            crate::metadata::DatasetSpec { name: "mice", headmeta_dataset: "mice", ..Dataset::COCOKP.spec().clone() };
        let mice = Dataset::from_spec(spec).unwrap();
        let sets = TrainingSet::parse_combination("cocokp-mice", Some(mice)).unwrap();
        assert_eq!(sets, [TrainingSet::Dataset(Dataset::COCOKP), TrainingSet::Dataset(mice)]);
        let err = parse("cocokp-mice").unwrap_err().to_string();
        assert!(err.contains("`mice` is not one of") && err.contains("wholebody"), "{err}");
    }

    #[test]
    fn combinations_split_at_dashes_between_known_names() {
        assert_eq!(parse("cocokp").unwrap(), ["cocokp"]);
        assert_eq!(parse("cocokp-animal").unwrap(), ["cocokp", "animal"]);
        assert_eq!(parse("apollo-24-cocokp").unwrap(), ["apollo-24", "cocokp"]);
        assert_eq!(parse("crowdpose-apollo-66-animal").unwrap(), ["crowdpose", "apollo-66", "animal"]);
        // the longest name, not its prefix `cocokp`
        assert_eq!(parse("posetrack2018-cocokpst").unwrap(), ["posetrack2018", "cocokpst"]);
        assert_eq!(parse("cocokpst").unwrap(), ["cocokpst"]);
    }

    #[test]
    fn bad_combinations_say_why() {
        let message = |text: &str| parse(text).unwrap_err().to_string();
        assert!(message("cocokp-foo").contains("`foo` is not one of cocokp, cocokpst"), "{}", message("cocokp-foo"));
        assert!(message("apollo").contains("`apollo` is not one of"));
        assert!(message("cocokp-").contains("`` is not one of"));
        assert!(message("cocokpx").contains("`cocokpx`"));
        assert!(message("animal-cocokp-animal").contains("animal is given twice"));
        assert!(message("apollo-24-apollo-66").contains("one openpifpaf data module"));
        assert!(message("cocokp-posetrack2018").contains("one or the other"));
        assert!(message("cocokpst-cocokp").contains("one or the other"));
    }

    #[test]
    fn weights_default_equal_and_the_last_takes_the_rest() {
        assert_eq!(DatasetWeights::new(&[], 2).unwrap().values(), [0.5, 0.5]);
        let weights = DatasetWeights::new(&[0.25], 2).unwrap();
        assert_eq!(weights.values(), [0.25, 0.75]);
        // all given: normalized
        assert_eq!(DatasetWeights::new(&[1.0, 3.0], 2).unwrap().values(), [0.25, 0.75]);
        assert!(DatasetWeights::new(&[1.5], 2).is_err(), "the rest would be negative");
        assert!(DatasetWeights::new(&[1.0, 2.0, 3.0], 2).is_err());
        assert!(DatasetWeights::new(&[0.0, 1.0], 2).is_err());
    }

    #[test]
    fn batches_alternate_and_the_epoch_ends_with_the_shortest_share() {
        let equal = DatasetWeights::new(&[], 2).unwrap();
        // n_batches = min(3 / 0.5, 5 / 0.5) = 6
        assert_eq!(schedule(&[3, 5], &equal), [0, 1, 0, 1, 0, 1]);
        assert_eq!(schedule(&[5, 3], &equal), [0, 1, 0, 1, 0, 1]);
        assert_eq!(schedule(&[4], &DatasetWeights::new(&[], 1).unwrap()), [0, 0, 0, 0]);
        // a quarter of the batches from the first: n_batches = min(2 / 0.25, 9 / 0.75) = 8
        let quarter = DatasetWeights::new(&[0.25], 2).unwrap();
        assert_eq!(schedule(&[2, 9], &quarter), [0, 1, 1, 1, 0, 1, 1, 1]);
        let three = DatasetWeights::new(&[], 3).unwrap();
        assert_eq!(schedule(&[2, 2, 2], &three), [0, 1, 2, 0, 1, 2]);
        assert!(schedule(&[2], &equal).is_empty());
    }
}
