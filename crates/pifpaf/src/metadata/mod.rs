//! Pose metadata per dataset, as data: keypoint names, skeletons, OKS sigmas, score weights,
//! horizontal-flip pairs and the upright pose used for drawing.
//!
//! The values are those of openpifpaf 0.13.11's `plugins/*/constants.py`, as its data modules put
//! them into their CIF and CAF head metas; `reference/metas_fixture.py` dumps those metas and
//! `tests/it/metadata_parity.rs` checks every [`Dataset`] against them. Skeletons are stored
//! 0-based; [`PoseMeta::skeleton_one_based`] converts at the boundary to the 1-based pairs that
//! COCO files and openpifpaf's metas use.
//!
//! [`TrainingDefaults`] holds each dataset's training settings, as its data module defaults
//! them (square edge, rescale range, flips, `bmin`, ...).

mod animalpose;
mod apollocar;
mod coco;
mod crowdpose;
mod posetrack;
mod training;

pub use training::{Rotations, TrainingDefaults};

use std::fmt;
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

/// The datasets whose poses pifpaf knows (those of the OpenPifPaf paper).
///
/// [`Dataset::name`] is unique and is what [`FromStr`] reads; [`Dataset::headmeta_dataset`] is
/// the dataset string openpifpaf's head metas carry. They differ only for the cars:
///
/// | variant       | `name()`        | head metas' dataset | openpifpaf data module           |
/// |---------------|-----------------|---------------------|----------------------------------|
/// | `CocoKp`      | `cocokp`        | `cocokp`            | `cocokp`                         |
/// | `CrowdPose`   | `crowdpose`     | `crowdpose`         | `crowdpose`                      |
/// | `PoseTrack`   | `posetrack2018` | `posetrack2018`     | `posetrack2018`, `posetrack2017` |
/// | `ApolloCar24` | `apollo-24`     | `apollo`            | `apollo --apollo-use-24-kps`     |
/// | `ApolloCar66` | `apollo-66`     | `apollo`            | `apollo`                         |
/// | `AnimalPose`  | `animal`        | `animal`            | `animal`                         |
///
/// `apollo-24` and `apollo-66` are the suffixes of openpifpaf's car checkpoint names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Dataset {
    /// COCO person keypoints (`cocokp`): 17 keypoints, 19 connections.
    CocoKp,
    /// CrowdPose (`crowdpose`): 14 keypoints (COCO's body, head, neck), 15 connections.
    CrowdPose,
    /// PoseTrack 2018 (`posetrack2018`): 17 keypoints (COCO's, eyes replaced by head bottom and
    /// top), 18 connections. Its temporal (TCAF) head is not described here.
    PoseTrack,
    /// ApolloCar3D with 24 keypoints (`apollo`, `--apollo-use-24-kps`): 49 connections.
    ApolloCar24,
    /// ApolloCar3D with 66 keypoints (`apollo`, the default): 108 connections.
    ApolloCar66,
    /// Animal-Pose (`animal`): 20 keypoints, 20 connections.
    AnimalPose,
}

impl Dataset {
    /// Every dataset.
    pub const ALL: &'static [Dataset] = &[
        Dataset::CocoKp,
        Dataset::CrowdPose,
        Dataset::PoseTrack,
        Dataset::ApolloCar24,
        Dataset::ApolloCar66,
        Dataset::AnimalPose,
    ];

    /// The dataset's unique name: openpifpaf's data-module name, except for the two cars (see
    /// the [table](Dataset)).
    pub fn name(self) -> &'static str {
        match self {
            Dataset::CocoKp => "cocokp",
            Dataset::CrowdPose => "crowdpose",
            Dataset::PoseTrack => "posetrack2018",
            Dataset::ApolloCar24 => "apollo-24",
            Dataset::ApolloCar66 => "apollo-66",
            Dataset::AnimalPose => "animal",
        }
    }

    /// The dataset string of openpifpaf's head metas (`headmeta.Base.dataset`); `apollo` for
    /// both cars.
    pub fn headmeta_dataset(self) -> &'static str {
        match self {
            Dataset::ApolloCar24 | Dataset::ApolloCar66 => "apollo",
            other => other.name(),
        }
    }

    /// The pose of the dataset.
    pub fn pose(self) -> &'static PoseMeta {
        match self {
            Dataset::CocoKp => &coco::PERSON,
            Dataset::CrowdPose => &crowdpose::PERSON,
            Dataset::PoseTrack => &posetrack::PERSON,
            Dataset::ApolloCar24 => &apollocar::CAR_24,
            Dataset::ApolloCar66 => &apollocar::CAR_66,
            Dataset::AnimalPose => &animalpose::ANIMAL,
        }
    }

    /// The extra connections of the dense skeleton (paper Fig. 7b), where the dataset has one:
    /// openpifpaf's dense CAF head (`--cocokp-with-dense`, `--posetrack-with-dense`).
    pub fn dense_connections(self) -> Option<&'static [Connection]> {
        match self {
            Dataset::CocoKp => Some(coco::DENSER_CONNECTIONS),
            Dataset::PoseTrack => Some(posetrack::DENSER_CONNECTIONS),
            Dataset::CrowdPose | Dataset::ApolloCar24 | Dataset::ApolloCar66 | Dataset::AnimalPose => None,
        }
    }
}

impl fmt::Display for Dataset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Dataset {
    type Err = Error;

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
            let pose = dataset.pose();
            let n = pose.n_keypoints();
            assert_eq!(pose.sigmas.len(), n, "{dataset}");
            assert_eq!(pose.score_weights.len(), n, "{dataset}");
            assert_eq!(pose.upright_pose.len(), n, "{dataset}");
            let all_connections =
                pose.skeleton.iter().chain(pose.draw_skeleton).chain(dataset.dense_connections().unwrap_or(&[]));
            for &(a, b) in all_connections {
                assert!(a < n && b < n && a != b, "{dataset}: connection ({a}, {b})");
            }
            for (from, to) in pose.hflip {
                assert!(pose.keypoint_index(from).is_some(), "{dataset}: {from}");
                assert!(pose.keypoint_index(to).is_some(), "{dataset}: {to}");
            }
            let flip = pose.hflip_indices();
            assert!(flip.iter().enumerate().all(|(i, &j)| flip[j] == i), "{dataset}: hflip is an involution");
            assert_eq!(dataset.name().parse::<Dataset>().unwrap(), dataset);
        }
    }

    #[test]
    fn unknown_dataset_names_the_known_ones() {
        let err = "coco".parse::<Dataset>().unwrap_err().to_string();
        assert!(err.contains("cocokp"), "{err}");
    }
}
