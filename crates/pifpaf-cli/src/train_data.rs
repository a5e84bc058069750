//! The dataset flags of `pifpaf train`: one generic name each, with the spellings of
//! openpifpaf's data modules (`--cocokp-*`, `--crowdpose-*`, `--apollo-*`, `--animal-*`) as
//! aliases, resolved once against the dataset's [`TrainingDefaults`].

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use pifpaf::augment::AugmentConfig;
use pifpaf::metadata::{Dataset, TrainingDefaults};

/// The data flags. An alias sets the generic flag whatever `--dataset` is; what is not given
/// comes from openpifpaf's defaults for the dataset.
#[derive(Debug, clap::Args)]
#[command(next_help_heading = "Dataset (openpifpaf's per-dataset spellings are aliases)")]
pub struct DataArgs {
    /// Training annotations, COCO keypoint JSON (for posetrack2018 a folder of sequence files)
    /// [default: openpifpaf's path for the dataset].
    #[arg(long, visible_aliases = ["cocokp-train-annotations", "crowdpose-train-annotations", "apollo-train-annotations", "animal-train-annotations", "posetrack2018-train-annotations"])]
    train_annotations: Option<PathBuf>,
    /// Training images [default: openpifpaf's path; CrowdPose's one image directory; PoseTrack's
    /// data root, which the sequence files' image names are relative to].
    #[arg(long, visible_aliases = ["cocokp-train-image-dir", "crowdpose-image-dir", "apollo-train-image-dir", "animal-train-image-dir", "posetrack2018-data-root"])]
    train_image_dir: Option<PathBuf>,
    /// Validation annotations (validation runs when given).
    #[arg(long, visible_aliases = ["cocokp-val-annotations", "crowdpose-val-annotations", "apollo-val-annotations", "animal-val-annotations"])]
    val_annotations: Option<PathBuf>,
    /// Validation images [default: openpifpaf's path; for crowdpose the training images].
    #[arg(long, visible_aliases = ["cocokp-val-image-dir", "apollo-val-image-dir", "animal-val-image-dir"])]
    val_image_dir: Option<PathBuf>,
    /// Side of the square training images [default: 385 for people, 513 for cars and animals].
    #[arg(long, visible_aliases = ["cocokp-square-edge", "crowdpose-square-edge", "apollo-square-edge", "animal-square-edge"])]
    square_edge: Option<u32>,
    /// Head upsample stride (sub-pixel convolution) [default: 1].
    #[arg(long, visible_aliases = ["cocokp-upsample", "crowdpose-upsample", "apollo-upsample", "animal-upsample"])]
    upsample: Option<usize>,
    /// Rescale over the dataset's extended scale range.
    #[arg(long, visible_aliases = ["cocokp-extended-scale", "crowdpose-extended-scale", "apollo-extended-scale", "animal-extended-scale"])]
    extended_scale: bool,
    /// Overall rescale factor of the images (multiplies the scale range).
    #[arg(long, default_value_t = 1.0, visible_aliases = ["cocokp-rescale-images", "crowdpose-rescale-images", "apollo-rescale-images", "animal-rescale-images"])]
    rescale_images: f64,
    /// Train without augmentation (rescale and pad only).
    #[arg(long, visible_aliases = ["cocokp-no-augmentation", "crowdpose-no-augmentation", "apollo-no-augmentation", "animal-no-augmentation"])]
    no_augmentation: bool,
    /// Skip images with fewer annotated people [default: 1].
    #[arg(long, visible_aliases = ["cocokp-min-kp-anns", "crowdpose-min-kp-anns", "apollo-min-kp-anns", "animal-min-kp-anns"])]
    min_kp_anns: Option<usize>,
    /// The encoders' b_min in pixels [default: 0.1 for people, 1 for cars and animals].
    #[arg(long, visible_aliases = ["cocokp-bmin", "apollo-bmin", "animal-bmin"])]
    bmin: Option<f64>,
    /// Also train the dense-connection head (cocokp).
    #[arg(long, visible_alias = "cocokp-with-dense")]
    with_dense: bool,
    /// Weigh the CIF and CAF fields by the cars' local centrality (apollo-66).
    #[arg(long)]
    apollo_apply_local_centrality_weights: bool,
}

/// The data flags resolved for one dataset.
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

impl DataArgs {
    /// The settings of `dataset`: the flags given, openpifpaf's defaults for the others.
    pub fn resolve(&self, dataset: Dataset) -> Result<DataSettings> {
        let Some(defaults) = TrainingDefaults::of(dataset) else {
            bail!(
                "--dataset {dataset}: not trainable here yet (choose cocokp, cocokpst, crowdpose, apollo-24, apollo-66 or animal)"
            );
        };
        let path = |given: &Option<PathBuf>, default: &str| given.clone().unwrap_or_else(|| default.into());
        let train_images = path(&self.train_image_dir, defaults.train_image_dir);
        let train = (path(&self.train_annotations, defaults.train_annotations), train_images.clone());
        let val = match (&self.val_annotations, &self.val_image_dir, defaults.val_image_dir) {
            (None, None, _) => None,
            (None, Some(_), _) => bail!("--val-image-dir without --val-annotations"),
            (Some(a), Some(d), _) => Some((a.clone(), d.clone())),
            (Some(a), None, Some(d)) => Some((a.clone(), d.into())),
            (Some(a), None, None) => Some((a.clone(), train_images)),
        };
        let (train_flag, val_flag) = (flag(defaults, "train-image-dir"), flag(defaults, "val-image-dir"));
        directory(&train.1, &train_flag)?;
        if let Some((_, dir)) = &val {
            directory(dir, &val_flag)?;
        }
        let square_edge = self.square_edge.unwrap_or(defaults.square_edge);
        if square_edge < 16 {
            bail!("--square-edge {square_edge}: at least 16 pixels");
        }
        if !(self.rescale_images.is_finite() && self.rescale_images > 0.0) {
            bail!("--rescale-images {}: must be positive", self.rescale_images);
        }
        let augment = (!self.no_augmentation).then(|| AugmentConfig {
            square_edge,
            scale_range: defaults.scale_range(self.extended_scale, self.rescale_images),
            ..AugmentConfig::for_dataset(defaults)
        });
        let training_weights = match self.apollo_apply_local_centrality_weights {
            false => None,
            true => match defaults.training_weights(dataset.pose()) {
                Some(weights) => Some(weights),
                None => bail!("--apollo-apply-local-centrality-weights: only with --dataset apollo-66"),
            },
        };
        let bmin = self.bmin.unwrap_or(defaults.bmin);
        if !(bmin.is_finite() && bmin >= 0.0) {
            bail!("--bmin {bmin}: must be a non-negative number of pixels");
        }
        Ok(DataSettings {
            defaults,
            train,
            val,
            upsample: self.upsample.unwrap_or(defaults.upsample_stride),
            dense: self.with_dense,
            augment,
            square_edge,
            min_kp_anns: self.min_kp_anns.unwrap_or(defaults.min_kp_anns),
            bmin,
            training_weights,
        })
    }
}

/// openpifpaf's spelling of a flag for the dataset's module (CrowdPose's one image directory
/// for both image flags).
fn flag(defaults: &TrainingDefaults, name: &str) -> String {
    match (defaults.module, name) {
        ("crowdpose", "train-image-dir" | "val-image-dir") => "--crowdpose-image-dir".into(),
        ("posetrack2018", "train-image-dir") => "--posetrack2018-data-root".into(),
        (module, name) => format!("--{module}-{name}"),
    }
}

/// Fails early, naming the flag, when `dir` is not a directory.
fn directory(dir: &Path, flag: &str) -> Result<()> {
    if !dir.is_dir() {
        bail!("{}: no such image directory (set it with {flag})", dir.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        data: DataArgs,
    }

    fn resolve(dataset: Dataset, args: &[&str]) -> Result<DataSettings> {
        let here = std::env::temp_dir();
        let here = here.to_str().unwrap();
        let mut all = vec!["pifpaf", "--train-image-dir", here];
        all.extend(args);
        Cli::try_parse_from(all)?.data.resolve(dataset)
    }

    #[test]
    fn unset_flags_take_the_datasets_defaults() {
        let car = resolve(Dataset::ApolloCar66, &[]).unwrap();
        assert_eq!((car.square_edge, car.upsample, car.min_kp_anns, car.bmin), (513, 1, 1, 1.0));
        assert_eq!(car.augment.as_ref().unwrap().scale_range, (0.33, 1.33));
        assert_eq!(car.augment.unwrap().min_size, Some(32.0));
        assert!(car.train.0.ends_with("apollo_keypoints_66_train.json"));
        let people = resolve(Dataset::CrowdPose, &["--crowdpose-extended-scale"]).unwrap();
        assert_eq!((people.square_edge, people.bmin), (385, 0.1));
        assert_eq!(people.augment.unwrap().scale_range, (0.25, 2.0));
    }

    #[test]
    fn aliases_set_the_generic_flags() {
        let animal = resolve(
            Dataset::AnimalPose,
            &[
                "--animal-square-edge",
                "161",
                "--animal-upsample",
                "2",
                "--animal-bmin",
                "0.5",
                "--animal-no-augmentation",
            ],
        )
        .unwrap();
        assert_eq!((animal.square_edge, animal.upsample, animal.bmin, animal.augment), (161, 2, 0.5, None));
        let coco = resolve(Dataset::CocoKp, &["--cocokp-with-dense", "--cocokp-min-kp-anns", "3"]).unwrap();
        assert!(coco.dense);
        assert_eq!(coco.min_kp_anns, 3);
    }

    #[test]
    fn crowdpose_validates_in_its_one_image_directory() {
        let people = resolve(Dataset::CrowdPose, &["--crowdpose-val-annotations", "val.json"]).unwrap();
        let (annotations, images) = people.val.unwrap();
        assert_eq!((annotations.as_path(), images), (Path::new("val.json"), people.train.1));
    }

    #[test]
    fn bad_settings_name_their_flag() {
        let err = resolve(Dataset::AnimalPose, &["--apollo-apply-local-centrality-weights"]).unwrap_err();
        assert!(err.to_string().contains("apollo-66"), "{err}");
        let car = resolve(Dataset::ApolloCar66, &["--apollo-apply-local-centrality-weights"]).unwrap();
        assert_eq!(car.training_weights.unwrap().0.len(), 66);
        let err = resolve(Dataset::ApolloCar24, &["--val-annotations", "v.json"]).unwrap_err();
        assert!(err.to_string().contains("--apollo-val-image-dir"), "{err}");
        let posetrack = resolve(Dataset::PoseTrack, &[]).unwrap();
        assert_eq!(posetrack.augment.unwrap().absolute_reference, Some(801));
    }
}
