//! Pose metadata per dataset, as data: one [`DatasetSpec`] per openpifpaf data module, holding
//! its pose (keypoint names, skeleton, OKS sigmas, score weights, horizontal-flip pairs, the
//! upright pose used for drawing), its dense connections, its training defaults (with the
//! prefix and spellings of its flags) and its evaluation defaults.
//!
//! The values are those of openpifpaf 0.13.11's `plugins/*/constants.py` and data modules, as
//! they put them into their CIF and CAF head metas; `reference/metas_fixture.py` dumps those
//! metas and `tests/it/metadata_parity.rs` checks every built-in [`Dataset`] against them.
//! Skeletons are stored 0-based; [`PoseMeta::skeleton_one_based`] converts at the boundary to
//! the 1-based pairs that COCO files and openpifpaf's metas use.
//!
//! A dataset of one's own is a [`DatasetSpec`] too, read from a TOML file
//! ([`Dataset::from_spec_file`], see [`custom`]).
//!
//! [`TrainingDefaults`] holds each dataset's training settings, as its data module defaults
//! them (square edge, rescale range, flips, `bmin`, ...).

mod animalpose;
mod apollocar;
mod coco;
mod crowdpose;
pub mod custom;
mod posetrack;
mod training;
pub mod wholebody;

pub use training::{IMAGE_FLAGS, MODULE_FLAGS, Rotations, TrainingDefaults};

use std::fmt;
use std::hash::{Hash, Hasher};
use std::path::Path;
use std::str::FromStr;

use crate::Error;
/// A connection between two keypoints, as 0-based keypoint indices `(from, to)`.
pub type Connection = (usize, usize);

/// The pose description of one dataset. Every field is data; nothing is computed at run time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseMeta {
    /// Keypoint names, in field order.
    pub keypoints: &'static [&'static str],
    /// The connections the CAF head predicts, 0-based, in field order.
    pub skeleton: &'static [Connection],
    /// COCO OKS sigmas, one per keypoint.
    pub sigmas: &'static [f32],
    /// Instance-score weights (unnormalized) applied to the keypoint confidences sorted from
    /// highest to lowest (openpifpaf `Annotation.score`). All ones where openpifpaf's data
    /// module sets none (CrowdPose, PoseTrack): `Annotation` then weighs keypoints equally.
    pub score_weights: &'static [f32],
    /// Horizontal-flip partners by name, both directions; keypoints not listed map to themselves.
    /// Only pairs of this pose's keypoints (openpifpaf hands CrowdPose and PoseTrack COCO's
    /// dictionary, whose other entries it never looks up).
    pub hflip: &'static [(&'static str, &'static str)],
    /// The upright pose, `[x, y, z-or-visibility]` per keypoint, for drawing and scale priors.
    pub upright_pose: &'static [[f32; 3]],
    /// The connections drawn for this pose, 0-based (openpifpaf `draw_skeleton`).
    pub draw_skeleton: &'static [Connection],
}

impl PoseMeta {
    /// Number of keypoints.
    pub fn n_keypoints(&self) -> usize {
        self.keypoints.len()
    }

    /// The skeleton as 1-based pairs, as in COCO files and openpifpaf's head metas.
    pub fn skeleton_one_based(&self) -> Vec<[usize; 2]> {
        self.skeleton.iter().map(|&(a, b)| [a + 1, b + 1]).collect()
    }

    /// The index of a keypoint by name.
    pub fn keypoint_index(&self, name: &str) -> Option<usize> {
        self.keypoints.iter().position(|k| *k == name)
    }

    /// The horizontal-flip partner of each keypoint, as indices.
    pub fn hflip_indices(&self) -> Vec<usize> {
        self.keypoints
            .iter()
            .enumerate()
            .map(|(i, name)| {
                self.hflip
                    .iter()
                    .find(|(from, _)| from == name)
                    .and_then(|(_, to)| self.keypoint_index(to))
                    .unwrap_or(i)
            })
            .collect()
    }
}

/// The metric a dataset is evaluated with on single images.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeypointMetric {
    /// COCO's keypoint AP (pycocotools `COCOeval(iouType='keypoints')`) with the dataset's
    /// sigmas.
    Coco,
    /// CrowdPose's AP (`xtcocotools` with the crowd index: AP easy, medium, hard).
    CrowdPose,
    /// COCO-WholeBody's AP over all 133 keypoints (openpifpaf `WholebodyMetric`: the ground
    /// truth's body, foot, face and hand keypoints joined).
    Wholebody,
}

/// A data module's evaluation defaults (openpifpaf's `eval_annotations`, `eval_image_dir`,
/// `eval_long_edge`), relative to the working directory as openpifpaf's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvaluationDefaults {
    /// The annotations, a COCO keypoint file.
    pub annotations: &'static str,
    /// The folder of the images.
    pub image_dir: &'static str,
    /// The long edge images are rescaled to; `None`: as they are.
    pub long_edge: Option<u32>,
    /// The metric.
    pub metric: KeypointMetric,
}

/// One data module as data (openpifpaf's plugin per dataset): everything pifpaf needs to
/// train, evaluate, decode and draw a dataset's poses.
///
/// The built-in ones are constants ([`Dataset::ALL`]); [`Dataset::from_spec_file`] reads one
/// from a file.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSpec {
    /// The unique name `--dataset` reads.
    pub name: &'static str,
    /// The dataset string of its head metas (`headmeta.Base.dataset`; `apollo` for both cars).
    pub headmeta_dataset: &'static str,
    /// The pose.
    pub pose: PoseMeta,
    /// The extra connections of the dense skeleton (paper Fig. 7b), where the dataset has one:
    /// openpifpaf's dense CAF head (`--cocokp-with-dense`, `--posetrack-with-dense`).
    pub dense_connections: Option<&'static [Connection]>,
    /// Whether its samples are frame pairs with a temporal (TCAF) head (PoseTrack).
    pub frame_pairs: bool,
    /// The prefix of its data module's evaluation flags (`--coco-eval-long-edge`,
    /// `--posetrack-eval-long-edge`: not always the module's name).
    pub eval_flag_prefix: &'static str,
    /// How it trains; `None` where pifpaf does not train it.
    pub training: Option<TrainingDefaults>,
    /// How it is evaluated on single images; `None` where it is not (PoseTrack is evaluated
    /// on sequences).
    pub evaluation: Option<EvaluationDefaults>,
}

impl DatasetSpec {
    /// Checks that the pose is consistent: one sigma, score weight and upright-pose entry per
    /// keypoint, connections and flip pairs between known keypoints, the flip an involution,
    /// finite positive sigmas.
    pub fn validate(&self) -> Result<(), String> {
        let pose = &self.pose;
        let n = pose.n_keypoints();
        if n == 0 {
            return Err("no keypoints".into());
        }
        if let Some(name) =
            pose.keypoints.iter().enumerate().find_map(|(i, k)| pose.keypoints[..i].contains(k).then_some(k))
        {
            return Err(format!("keypoint `{name}` is listed twice"));
        }
        for (what, len) in [
            ("sigmas", pose.sigmas.len()),
            ("score weights", pose.score_weights.len()),
            ("upright pose", pose.upright_pose.len()),
        ] {
            if len != n {
                return Err(format!("{len} {what} for {n} keypoints"));
            }
        }
        if pose.skeleton.is_empty() {
            return Err("no skeleton: the CAF head needs at least one connection".into());
        }
        if let Some(s) = pose.sigmas.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return Err(format!("sigma {s}: sigmas are positive"));
        }
        if let Some(w) = pose.score_weights.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
            return Err(format!("score weight {w}: weights are non-negative"));
        }
        if pose.upright_pose.iter().flatten().any(|v| !v.is_finite()) {
            return Err("the upright pose has a non-finite coordinate".into());
        }
        let connections = pose.skeleton.iter().chain(pose.draw_skeleton).chain(self.dense_connections.unwrap_or(&[]));
        for &(a, b) in connections {
            if a >= n || b >= n || a == b {
                return Err(format!("connection ({a}, {b}) (0-based) is not between two of the {n} keypoints"));
            }
        }
        for name in pose.hflip.iter().flat_map(|(from, to)| [from, to]) {
            if pose.keypoint_index(name).is_none() {
                return Err(format!("flip pair names `{name}`, not a keypoint"));
            }
        }
        let flip = pose.hflip_indices();
        if let Some(i) = (0..n).find(|&i| flip[flip[i]] != i) {
            return Err(format!("the flip pairs of `{}` do not flip back", pose.keypoints[i]));
        }
        Ok(())
    }
}

/// A dataset whose poses pifpaf knows: a handle on its [`DatasetSpec`], copied freely. The
/// built-in ones are those of the OpenPifPaf paper and COCO-WholeBody; others come from files
/// ([`Dataset::from_spec_file`]). Two handles are equal when their names are.
///
/// [`Dataset::name`] is unique and is what [`FromStr`] reads; [`Dataset::headmeta_dataset`] is
/// the dataset string openpifpaf's head metas carry. They differ only for the cars:
///
/// | constant       | `name()`        | head metas' dataset | openpifpaf data module           |
/// |----------------|-----------------|---------------------|----------------------------------|
/// | `COCOKP`       | `cocokp`        | `cocokp`            | `cocokp`                         |
/// | `CROWDPOSE`    | `crowdpose`     | `crowdpose`         | `crowdpose`                      |
/// | `POSETRACK`    | `posetrack2018` | `posetrack2018`     | `posetrack2018`, `posetrack2017` |
/// | `APOLLOCAR_24` | `apollo-24`     | `apollo`            | `apollo --apollo-use-24-kps`     |
/// | `APOLLOCAR_66` | `apollo-66`     | `apollo`            | `apollo`                         |
/// | `ANIMALPOSE`   | `animal`        | `animal`            | `animal`                         |
/// | `WHOLEBODY`    | `wholebody`     | `wholebody`         | `wholebody`                      |
///
/// `apollo-24` and `apollo-66` are the suffixes of openpifpaf's car checkpoint names.
#[derive(Clone, Copy)]
pub struct Dataset(&'static DatasetSpec);

impl Dataset {
    /// COCO person keypoints (`cocokp`): 17 keypoints, 19 connections.
    pub const COCOKP: Dataset = Dataset(&coco::SPEC);
    /// CrowdPose (`crowdpose`): 14 keypoints (COCO's body, head, neck), 15 connections.
    pub const CROWDPOSE: Dataset = Dataset(&crowdpose::SPEC);
    /// PoseTrack 2018 (`posetrack2018`): 17 keypoints (COCO's, eyes replaced by head bottom and
    /// top), 18 connections, frame pairs with a temporal (TCAF) head.
    pub const POSETRACK: Dataset = Dataset(&posetrack::SPEC);
    /// ApolloCar3D with 24 keypoints (`apollo`, `--apollo-use-24-kps`): 49 connections.
    pub const APOLLOCAR_24: Dataset = Dataset(&apollocar::SPEC_24);
    /// ApolloCar3D with 66 keypoints (`apollo`, the default): 108 connections.
    pub const APOLLOCAR_66: Dataset = Dataset(&apollocar::SPEC_66);
    /// Animal-Pose (`animal`): 20 keypoints, 20 connections.
    pub const ANIMALPOSE: Dataset = Dataset(&animalpose::SPEC);
    /// COCO-WholeBody (`wholebody`): 133 keypoints (body, feet, face, hands), 160 connections.
    pub const WHOLEBODY: Dataset = Dataset(&wholebody::SPEC);

    /// Every built-in dataset.
    pub const ALL: &'static [Dataset] = &[
        Dataset::COCOKP,
        Dataset::CROWDPOSE,
        Dataset::POSETRACK,
        Dataset::APOLLOCAR_24,
        Dataset::APOLLOCAR_66,
        Dataset::ANIMALPOSE,
        Dataset::WHOLEBODY,
    ];

    /// The dataset that `spec` describes, after [`DatasetSpec::validate`]. The spec lives as
    /// long as the program (it is leaked once, as the built-in ones are constants): read each
    /// file once. Its name must not be a built-in one.
    pub fn from_spec(spec: DatasetSpec) -> crate::Result<Self> {
        let what = || format!("dataset spec {}", spec.name);
        spec.validate().map_err(|reason| Error::invalid(what(), reason))?;
        if Dataset::ALL.iter().any(|d| d.name() == spec.name) {
            return Err(Error::invalid(what(), "the name of a built-in dataset"));
        }
        Ok(Dataset(Box::leak(Box::new(spec))))
    }

    /// The dataset described by the TOML file `path` ([`custom`] has the format).
    pub fn from_spec_file(path: &Path) -> crate::Result<Self> {
        Dataset::from_spec(custom::read(path)?).map_err(|e| match e {
            Error::Invalid { reason, .. } => Error::Spec { path: path.to_owned(), reason },
            other => other,
        })
    }

    /// Its description.
    pub fn spec(self) -> &'static DatasetSpec {
        self.0
    }

    /// The dataset's unique name: openpifpaf's data-module name, except for the two cars (see
    /// the [table](Dataset)).
    pub fn name(self) -> &'static str {
        self.0.name
    }

    /// The dataset string of openpifpaf's head metas (`headmeta.Base.dataset`); `apollo` for
    /// both cars.
    pub fn headmeta_dataset(self) -> &'static str {
        self.0.headmeta_dataset
    }

    /// The pose of the dataset.
    pub fn pose(self) -> &'static PoseMeta {
        &self.0.pose
    }

    /// The extra connections of the dense skeleton (paper Fig. 7b), where the dataset has one.
    pub fn dense_connections(self) -> Option<&'static [Connection]> {
        self.0.dense_connections
    }

    /// Its training defaults, where pifpaf trains it.
    pub fn training(self) -> Option<&'static TrainingDefaults> {
        self.0.training.as_ref()
    }

    /// Its evaluation defaults, where it is evaluated on single images.
    pub fn evaluation(self) -> Option<&'static EvaluationDefaults> {
        self.0.evaluation.as_ref()
    }

    /// Whether its samples are frame pairs with a temporal head (PoseTrack).
    pub fn frame_pairs(self) -> bool {
        self.0.frame_pairs
    }
}

impl PartialEq for Dataset {
    fn eq(&self, other: &Self) -> bool {
        self.name() == other.name()
    }
}

impl Eq for Dataset {}

impl Hash for Dataset {
    fn hash<H: Hasher>(&self, state: &mut H) {
        self.name().hash(state);
    }
}

impl fmt::Debug for Dataset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Dataset({})", self.name())
    }
}

impl fmt::Display for Dataset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Dataset {
    type Err = Error;

    /// A built-in dataset by name (a custom one is read with [`Dataset::from_spec_file`]).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Dataset::ALL.iter().copied().find(|d| d.name() == s).ok_or_else(|| {
            let known: Vec<_> = Dataset::ALL.iter().map(|d| d.name()).collect();
            Error::invalid("dataset", format!("`{s}` is not one of {}", known.join(", ")))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_pose_is_consistent() {
        for &dataset in Dataset::ALL {
            dataset.spec().validate().unwrap_or_else(|e| panic!("{dataset}: {e}"));
            assert_eq!(dataset.name().parse::<Dataset>().unwrap(), dataset);
            if let Some(training) = dataset.training() {
                assert!(
                    training
                        .module_flags
                        .iter()
                        .flat_map(|g| g.iter())
                        .all(|f| MODULE_FLAGS.iter().any(|g| g.contains(f))),
                    "{dataset}"
                );
            }
        }
    }

    #[test]
    fn validation_names_the_problem() {
        let spec = |edit: fn(&mut DatasetSpec)| {
            let mut spec = Dataset::COCOKP.spec().clone();
            spec.name = "mine";
            edit(&mut spec);
            Dataset::from_spec(spec).map(|_| ()).unwrap_err().to_string()
        };
        assert!(spec(|s| s.pose.sigmas = &[0.1; 3]).contains("3 sigmas for 17 keypoints"));
        assert!(spec(|s| s.pose.skeleton = &[(0, 17)]).contains("connection (0, 17)"));
        assert!(spec(|s| s.pose.hflip = &[("nose", "left_eye")]).contains("do not flip back"));
        assert!(spec(|s| s.pose.hflip = &[("nose", "tail")]).contains("`tail`"));
        assert!(spec(|s| s.name = "cocokp").contains("built-in"));
        assert!(spec(|s| s.pose.skeleton = &[]).contains("no skeleton"));
    }

    #[test]
    fn unknown_dataset_names_the_known_ones() {
        let err = "coco".parse::<Dataset>().unwrap_err().to_string();
        assert!(err.contains("cocokp") && err.contains("wholebody"), "{err}");
    }
}
