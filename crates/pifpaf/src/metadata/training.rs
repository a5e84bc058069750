//! Each dataset's training settings as openpifpaf 0.13.11's data modules default them
//! ([`TrainingDefaults`]).

#[cfg(test)]
use super::Dataset;
use super::PoseMeta;

/// A data module's choice of rotation (`RandomChoice([RotateBy90(..), RotateUniform(30)],
/// [by90, uniform])`: one uniform draw picks `RotateBy90` below `by90`, `RotateUniform` below
/// `by90 + uniform`, no rotation above). [`crate::augment`] applies it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotations {
    /// Probability of `RotateBy90` (`--*-orientation-invariant`; PoseTrack's 0.25).
    pub by90: f64,
    /// `RotateBy90(angle_perturbation)`: up to this many degrees added either way to the
    /// multiple of 90 (30 for tracking pairs, else 0).
    pub by90_perturbation: f64,
    /// `RotateBy90(prepad)` (tracking pairs).
    pub by90_prepad: bool,
    /// Probability of `RotateUniform(30)` (with `prepad`).
    pub uniform: f64,
}

impl Rotations {
    /// No rotation.
    pub const NONE: Self = Self { by90: 0.0, by90_perturbation: 0.0, by90_prepad: false, uniform: 0.0 };

    /// The largest angle of `RotateUniform`, either way, in degrees.
    pub const UNIFORM_MAX: f64 = 30.0;

    /// CocoKpSt's rotations of single-image pairs with `orientation_invariant`:
    /// `RotateBy90(30, prepad)` with that probability, `RotateUniform(30)` with 0.4.
    pub fn single_image_pairs(orientation_invariant: f64) -> Self {
        Self { by90: orientation_invariant, by90_perturbation: 30.0, by90_prepad: true, uniform: 0.4 }
    }
}

/// Each dataset's training settings as openpifpaf 0.13.11's data modules default them: their
/// class attributes and what their `_preprocess` and `train_loader` build from them
/// (`plugins/coco/cocokp.py`, `plugins/crowdpose/module.py`, `plugins/apollocar3d/apollo_kp.py`,
/// `plugins/animalpose/animal_kp.py`, `plugins/wholebody/wholebody.py`). Each trainable
/// [`Dataset`](super::Dataset)'s [`DatasetSpec`](super::DatasetSpec) holds its row; a dataset
/// spec file's is cocokp's with its own paths:
///
/// | setting                  | cocokp      | crowdpose   | apollo-24/66   | animal      | wholebody   |
/// |--------------------------|-------------|-------------|----------------|-------------|-------------|
/// | square edge              | 385         | 385         | 513            | 513         | 385         |
/// | upsample stride          | 1           | 1           | 1              | 1           | 1           |
/// | rescale range            | 0.4 – 2     | 0.4 – 2     | 0.33 – 1.33    | 0.3 – 2     | 0.4 – 2     |
/// | `--*-extended-scale`     | 0.25 – 2    | 0.25 – 2    | 0.2 – 2        | 0.2 – 2.5   | 0.25 – 2    |
/// | stretch range            | 0.75 – 1.33 | 0.75 – 1.33 | 0.75 – 1.33    | 0.75 – 1.33 | 0.75 – 1.33 |
/// | hflip probability        | 0.5         | 0.5         | 0.5            | 0.5         | 0.5         |
/// | `AnnotationJitter`       | —           | 0.5 px      | —              | —           | —           |
/// | `RotateUniform(30)` p    | 0.4         | —           | 0.2            | 0.4         | —           |
/// | `RotateBy90` p (`--*-orientation-invariant`) | 0 | 0 | 0 | 0            | 0           |
/// | `MinSize` (to crowd)     | —           | —           | 32 px          | —           | —           |
/// | min_kp_anns              | 1           | 1           | 1              | 1           | 1           |
/// | bmin (CIF, CAF encoders) | 0.1 px      | 0.1 px      | 1 px           | 1 px        | 1 px        |
/// | category id              | 1           | 1           | 1              | 1           | 1           |
/// | field training weights   | —           | —           | 66 kps: opt-in | —           | opt-in      |
///
/// The flips use the dataset's own pairs ([`PoseMeta::hflip`], the cars'
/// `HFLIP_24` / `HFLIP_66`). The keypoint count of the annotation files is the pose's. Every
/// module rescales relative to the image with `power_law` and multiplies the range by
/// `--*-rescale-images`; without augmentation (`--*-no-augmentation`) all of them only rescale
/// the long edge to the square edge and pad.
///
/// `Blur` (`--cocokp-blur`, `--apollo-blur`, `--animal-blur`, `--wholebody-blur`; CrowdPose
/// has none) is off by
/// default everywhere and not in this table. PoseTrack 2018's frame pairs always turn:
/// `RotateBy90` with up to 30 degrees more either way (p 0.25), else `RotateUniform(30)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainingDefaults {
    /// openpifpaf's data module, the prefix of its flags: `cocokp`, `crowdpose`, `apollo`,
    /// `animal`, `posetrack2018` or `wholebody`.
    pub module: &'static str,
    /// The settings the module has a flag for, by their generic names ([`MODULE_FLAGS`]), in
    /// groups (most modules share [`IMAGE_FLAGS`]): `--{module}-{name}` unless
    /// `flag_spellings` spells it otherwise.
    pub module_flags: &'static [&'static [&'static str]],
    /// The module's irregular spellings: (generic name, its flag without `--`), e.g.
    /// CrowdPose's `("train-image-dir", "crowdpose-image-dir")`.
    pub flag_spellings: &'static [(&'static str, &'static str)],
    /// The default training annotations (openpifpaf's `train_annotations`).
    pub train_annotations: &'static str,
    /// The default training images.
    pub train_image_dir: &'static str,
    /// Validation annotations validated on by default (a spec file's); `None`: validation
    /// runs only when they are given.
    pub val_annotations: Option<&'static str>,
    /// The default validation images; `None` where the module has one image directory for
    /// both (CrowdPose's `--crowdpose-image-dir`).
    pub val_image_dir: Option<&'static str>,
    /// The annotations' category read (`CocoDataset(category_ids=[1])`).
    pub category_id: u64,
    /// Side of the square training images (`--*-square-edge`).
    pub square_edge: u32,
    /// Head upsample stride (`--*-upsample`).
    pub upsample_stride: usize,
    /// `RescaleRelative`'s scale range.
    pub scale_range: (f64, f64),
    /// `RescaleRelative`'s `absolute_reference`: scales relative to this long edge, not to the
    /// image (PoseTrack's 801).
    pub absolute_reference: Option<u32>,
    /// The scale range with `--*-extended-scale`.
    pub extended_scale_range: (f64, f64),
    /// `RescaleRelative`'s horizontal stretch range.
    pub stretch_range: (f64, f64),
    /// Probability of `HFlip`.
    pub hflip: f64,
    /// `AnnotationJitter`'s epsilon in pixels, before the flip; 0: none.
    pub annotation_jitter: f64,
    /// The rotations (`RotateBy90` and `RotateUniform(30)`).
    pub rotations: Rotations,
    /// `MinSize(min_side)` after the pad: smaller annotations become crowds.
    pub min_size: Option<f32>,
    /// Images need this many annotated people (`--*-min-kp-anns`).
    pub min_kp_anns: usize,
    /// The encoders' `bmin` in pixels (`--cocokp-bmin`, `--apollo-bmin`, `--animal-bmin`; the
    /// encoders' own default for CrowdPose).
    pub bmin: f64,
    /// Per-keypoint CIF training weights that a flag turns on
    /// (`--apollo-apply-local-centrality-weights` for the 66 car keypoints,
    /// `--wholebody-apply-local-centrality-weights`).
    pub local_centrality_weights: Option<&'static [f32]>,
}

/// The generic names of the settings a data module may have a flag for (see
/// [`TrainingDefaults::module_flags`]).
pub const MODULE_FLAGS: &[&[&str]] = &[IMAGE_FLAGS, &["with-dense", "apply-local-centrality-weights"]];

/// The data flags of the modules that train on COCO-format images (all but CrowdPose's and
/// PoseTrack's), by their generic names.
pub const IMAGE_FLAGS: &[&str] = &[
    "train-annotations",
    "train-image-dir",
    "val-annotations",
    "val-image-dir",
    "square-edge",
    "upsample",
    "extended-scale",
    "rescale-images",
    "no-augmentation",
    "min-kp-anns",
    "bmin",
    "orientation-invariant",
    "blur",
];

impl TrainingDefaults {
    /// Whether the module has a flag for the setting `name` (a [`MODULE_FLAGS`] name).
    pub fn has_module_flag(&self, name: &str) -> bool {
        self.module_flags.iter().any(|group| group.contains(&name))
    }
}

/// CocoKp's row, which the others start from (`plugins/coco/cocokp.py`).
pub(super) const COCOKP: TrainingDefaults = TrainingDefaults {
    module: "cocokp",
    module_flags: &[IMAGE_FLAGS, &["with-dense"]],
    flag_spellings: &[],
    train_annotations: "data-mscoco/annotations/person_keypoints_train2017.json",
    train_image_dir: "data-mscoco/images/train2017/",
    val_annotations: None,
    val_image_dir: Some("data-mscoco/images/val2017/"),
    category_id: 1,
    square_edge: 385,
    upsample_stride: 1,
    scale_range: (0.4, 2.0),
    absolute_reference: None,
    extended_scale_range: (0.25, 2.0),
    stretch_range: (0.75, 1.33),
    hflip: 0.5,
    annotation_jitter: 0.0,
    rotations: Rotations { uniform: 0.4, ..Rotations::NONE },
    min_size: None,
    min_kp_anns: 1,
    bmin: 0.1,
    local_centrality_weights: None,
};

impl TrainingDefaults {
    /// The scale range, extended or not, times `rescale_images` (`--*-rescale-images`).
    pub fn scale_range(&self, extended: bool, rescale_images: f64) -> (f64, f64) {
        let (lo, hi) = if extended { self.extended_scale_range } else { self.scale_range };
        (lo * rescale_images, hi * rescale_images)
    }

    /// The CIF and CAF training weights of `--apollo-apply-local-centrality-weights`: the
    /// keypoints' weights, and per connection the larger of its two keypoints' scaled to a mean
    /// of 1 (`ApolloKp.__init__`). `None` where the dataset has none.
    pub fn training_weights(&self, pose: &PoseMeta) -> Option<(Vec<f32>, Vec<f32>)> {
        let keypoints = self.local_centrality_weights?;
        let per_connection: Vec<f64> =
            pose.skeleton.iter().map(|&(a, b)| f64::from(keypoints[a].max(keypoints[b]))).collect();
        let sum: f64 = per_connection.iter().sum();
        let n = per_connection.len() as f64;
        let caf = per_connection.iter().map(|w| (w / sum * n) as f32).collect();
        Some((keypoints.to_vec(), caf))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crowdpose_is_cocokp_with_jitter_and_without_rotations() {
        // plugins/crowdpose/module.py: class attributes, `_preprocess`, `train_loader`
        let row = Dataset::CROWDPOSE.training().unwrap();
        assert_eq!((row.module, row.square_edge, row.upsample_stride, row.min_kp_anns), ("crowdpose", 385, 1, 1));
        assert_eq!(
            (row.scale_range, row.extended_scale_range, row.stretch_range),
            ((0.4, 2.0), (0.25, 2.0), (0.75, 1.33))
        );
        assert_eq!((row.hflip, row.annotation_jitter, row.rotations.uniform, row.min_size), (0.5, 0.5, 0.0, None));
        // no bmin flag: `encoder.Cif.bmin` / `encoder.Caf.bmin`, 0.1
        assert_eq!((row.bmin, row.category_id, row.val_image_dir), (0.1, 1, None));
        assert_eq!(row.train_annotations, "data-crowdpose/json/crowdpose_train.json");
    }

    #[test]
    fn apollo_has_its_scale_min_size_and_bmin() {
        // plugins/apollocar3d/apollo_kp.py
        for dataset in [Dataset::APOLLOCAR_24, Dataset::APOLLOCAR_66] {
            let row = dataset.training().unwrap();
            assert_eq!((row.module, row.square_edge, row.upsample_stride, row.min_kp_anns), ("apollo", 513, 1, 1));
            assert_eq!((row.scale_range, row.extended_scale_range), ((0.33, 1.33), (0.2, 2.0)));
            assert_eq!((row.stretch_range, row.hflip, row.annotation_jitter), ((0.75, 1.33), 0.5, 0.0));
            assert_eq!((row.rotations.uniform, row.min_size, row.bmin, row.category_id), (0.2, Some(32.0), 1.0, 1));
            assert_eq!(row.val_image_dir, Some("data-apollocar3d/images/val/"));
        }
        let row = Dataset::APOLLOCAR_24.training().unwrap();
        assert!(row.local_centrality_weights.is_none(), "openpifpaf raises for 24 keypoints");
        assert!(row.train_annotations.ends_with("apollo_keypoints_24_train.json"));
    }

    #[test]
    fn animal_has_its_scale_and_bmin() {
        // plugins/animalpose/animal_kp.py
        let row = Dataset::ANIMALPOSE.training().unwrap();
        assert_eq!((row.module, row.square_edge, row.upsample_stride, row.min_kp_anns), ("animal", 513, 1, 1));
        assert_eq!(
            (row.scale_range, row.extended_scale_range, row.stretch_range),
            ((0.3, 2.0), (0.2, 2.5), (0.75, 1.33))
        );
        assert_eq!((row.hflip, row.annotation_jitter, row.rotations.uniform, row.min_size), (0.5, 0.0, 0.4, None));
        // scripts/voc_to_coco.py writes every animal as category 1
        assert_eq!((row.bmin, row.category_id), (1.0, 1));
        assert_eq!(row.train_annotations, "data-animalpose/annotations/animal_keypoints_20_train.json");
    }

    #[test]
    fn cocokp_matches_its_data_module() {
        // plugins/coco/cocokp.py
        let row = Dataset::COCOKP.training().unwrap();
        assert_eq!((row.square_edge, row.upsample_stride, row.min_kp_anns, row.bmin), (385, 1, 1, 0.1));
        assert_eq!((row.scale_range, row.extended_scale_range), ((0.4, 2.0), (0.25, 2.0)));
        assert_eq!((row.hflip, row.rotations.uniform, row.annotation_jitter, row.min_size), (0.5, 0.4, 0.0, None));
        let posetrack = Dataset::POSETRACK.training().unwrap();
        assert_eq!((posetrack.scale_range, posetrack.absolute_reference), ((0.5, 2.0), Some(801)));
    }

    #[test]
    fn scale_ranges_extend_and_rescale() {
        let row = Dataset::ANIMALPOSE.training().unwrap();
        assert_eq!(row.scale_range(false, 1.0), (0.3, 2.0));
        assert_eq!(row.scale_range(true, 2.0), (0.4, 5.0));
    }

    #[test]
    fn local_centrality_weights_are_per_keypoint_and_per_connection() {
        let row = Dataset::APOLLOCAR_66.training().unwrap();
        let pose = Dataset::APOLLOCAR_66.pose();
        let (cif, caf) = row.training_weights(pose).unwrap();
        assert_eq!((cif.len(), caf.len()), (pose.n_keypoints(), pose.skeleton.len()));
        assert_eq!(cif[0], 0.890_968_5);
        let mean = caf.iter().map(|&w| f64::from(w)).sum::<f64>() / caf.len() as f64;
        assert!((mean - 1.0).abs() < 1e-6, "{mean}");
        // a connection weighs its heavier keypoint, relative to the others
        let (a, b) = pose.skeleton[0];
        let ratio = caf[0] / caf[1];
        let (c, d) = pose.skeleton[1];
        let expected = cif[a].max(cif[b]) / cif[c].max(cif[d]);
        assert!((ratio - expected).abs() < 1e-5);
        assert!(Dataset::ANIMALPOSE.training().unwrap().training_weights(Dataset::ANIMALPOSE.pose()).is_none());
    }
}
