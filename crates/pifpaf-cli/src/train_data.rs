//! The dataset flags of `pifpaf train`: one generic name each, for every dataset trained, and
//! the spellings of openpifpaf's data modules (`--cocokp-*`, `--crowdpose-*`, `--apollo-*`,
//! `--animal-*`, `--posetrack2018-*`) for one dataset of a combination, resolved once per
//! dataset against its [`TrainingDefaults`].

use std::path::{Path, PathBuf};
use std::sync::LazyLock;

use anyhow::{Result, bail};
use clap::{Arg, ArgAction, ArgMatches, Command, value_parser};
use pifpaf::augment::AugmentConfig;
use pifpaf::dataset::multi::TrainingSet;
use pifpaf::metadata::{Dataset, TrainingDefaults};
use pifpaf_nn::train::DataSettings;

/// One data setting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Field {
    TrainAnnotations,
    TrainImageDir,
    ValAnnotations,
    ValImageDir,
    SquareEdge,
    Upsample,
    ExtendedScale,
    RescaleImages,
    NoAugmentation,
    MinKpAnns,
    Bmin,
    WithDense,
    LocalCentralityWeights,
    OrientationInvariant,
    Blur,
}

/// A data flag: the generic name of its setting, whether that name is a flag of its own (it
/// sets every dataset of a run), and its help. The data modules' spellings come from their
/// specs ([`spellings`]).
struct Flag {
    field: Field,
    name: &'static str,
    generic: bool,
    help: &'static str,
}

/// Every data flag, by the names of [`pifpaf::metadata::MODULE_FLAGS`].
const FLAGS: &[Flag] = &[
    Flag {
        field: Field::TrainAnnotations,
        name: "train-annotations",
        generic: true,
        help: "Training annotations, COCO keypoint JSON (for posetrack2018 a folder of sequence files) [default: openpifpaf's path for the dataset]",
    },
    Flag {
        field: Field::TrainImageDir,
        name: "train-image-dir",
        generic: true,
        help: "Training images [default: openpifpaf's path; CrowdPose's one image directory; PoseTrack's data root, which the sequence files' image names are relative to]",
    },
    Flag {
        field: Field::ValAnnotations,
        name: "val-annotations",
        generic: true,
        help: "Validation annotations (validation runs when given)",
    },
    Flag {
        field: Field::ValImageDir,
        name: "val-image-dir",
        generic: true,
        help: "Validation images [default: openpifpaf's path; for crowdpose the training images]",
    },
    Flag {
        field: Field::SquareEdge,
        name: "square-edge",
        generic: true,
        help: "Side of the square training images [default: 385 for people, 513 for cars and animals]",
    },
    Flag {
        field: Field::Upsample,
        name: "upsample",
        generic: true,
        help: "Head upsample stride (sub-pixel convolution) [default: 1]",
    },
    Flag {
        field: Field::ExtendedScale,
        name: "extended-scale",
        generic: true,
        help: "Rescale over the dataset's extended scale range",
    },
    Flag {
        field: Field::RescaleImages,
        name: "rescale-images",
        generic: true,
        help: "Overall rescale factor of the images (multiplies the scale range) [default: 1]",
    },
    Flag {
        field: Field::NoAugmentation,
        name: "no-augmentation",
        generic: true,
        help: "Train without augmentation (rescale and pad only)",
    },
    Flag {
        field: Field::MinKpAnns,
        name: "min-kp-anns",
        generic: true,
        help: "Skip images with fewer annotated people [default: 1]",
    },
    Flag {
        field: Field::Bmin,
        name: "bmin",
        generic: true,
        help: "The encoders' b_min in pixels [default: 0.1 for people, 1 for cars and animals]",
    },
    Flag {
        field: Field::WithDense,
        name: "with-dense",
        generic: true,
        help: "Also train the dense-connection head (cocokp)",
    },
    Flag {
        field: Field::OrientationInvariant,
        name: "orientation-invariant",
        generic: true,
        help: "Probability of a rotation by a multiple of 90 degrees (RotateBy90; not for posetrack2018, whose pairs turn as openpifpaf's) [default: 0]",
    },
    Flag {
        field: Field::Blur,
        name: "blur",
        generic: true,
        help: "Probability of a Gaussian blur of up to 5 pixels (for cocokpst pairs half of it horizontal only) [default: 0]",
    },
    Flag {
        field: Field::LocalCentralityWeights,
        name: "apply-local-centrality-weights",
        generic: false,
        help: "Weigh the CIF and CAF fields by the keypoints' local centrality (apollo-66, wholebody)",
    },
];

/// Every data module's spelling of a data flag: (field, module, flag without `--`), generated
/// from the built-in datasets' [`TrainingDefaults`] (`--{module}-{name}`, or the module's own
/// spelling), each module once (the cars share `apollo`).
fn spellings() -> &'static [(Field, &'static str, &'static str)] {
    static SPELLINGS: LazyLock<Vec<(Field, &'static str, &'static str)>> = LazyLock::new(|| {
        let mut modules: Vec<&'static TrainingDefaults> = Vec::new();
        for defaults in Dataset::ALL.iter().filter_map(|d| d.training()) {
            if !modules.iter().any(|m| m.module == defaults.module) {
                modules.push(defaults);
            }
        }
        let mut spellings = Vec::new();
        for flag in FLAGS {
            for defaults in modules.iter().filter(|m| m.has_module_flag(flag.name)) {
                let long = match defaults.flag_spellings.iter().find(|(name, _)| *name == flag.name) {
                    Some((_, long)) => *long,
                    None => &*Box::leak(format!("{}-{}", defaults.module, flag.name).into_boxed_str()),
                };
                spellings.push((flag.field, defaults.module, long));
            }
        }
        spellings
    });
    &SPELLINGS
}

/// The data modules' spellings of `field`: (module, flag).
fn modules_of(field: Field) -> impl Iterator<Item = (&'static str, &'static str)> {
    spellings().iter().filter(move |(f, _, _)| *f == field).map(|&(_, module, long)| (module, long))
}

/// The values of the data flags of one scope: the generic flags, or one data module's.
#[derive(Debug, Clone, Default, PartialEq)]
struct Values {
    train_annotations: Option<PathBuf>,
    train_image_dir: Option<PathBuf>,
    val_annotations: Option<PathBuf>,
    val_image_dir: Option<PathBuf>,
    square_edge: Option<u32>,
    upsample: Option<usize>,
    extended_scale: bool,
    rescale_images: Option<f64>,
    no_augmentation: bool,
    min_kp_anns: Option<usize>,
    bmin: Option<f64>,
    with_dense: bool,
    local_centrality_weights: bool,
    orientation_invariant: Option<f64>,
    blur: Option<f64>,
}

impl Values {
    /// Reads `field` from the argument `id` of `matches`.
    fn read(&mut self, field: Field, matches: &ArgMatches, id: &str) {
        let path = || matches.get_one::<PathBuf>(id).cloned();
        let flag = || matches.get_flag(id);
        match field {
            Field::TrainAnnotations => self.train_annotations = path(),
            Field::TrainImageDir => self.train_image_dir = path(),
            Field::ValAnnotations => self.val_annotations = path(),
            Field::ValImageDir => self.val_image_dir = path(),
            Field::SquareEdge => self.square_edge = matches.get_one(id).copied(),
            Field::Upsample => self.upsample = matches.get_one(id).copied(),
            Field::ExtendedScale => self.extended_scale = flag(),
            Field::RescaleImages => self.rescale_images = matches.get_one(id).copied(),
            Field::NoAugmentation => self.no_augmentation = flag(),
            Field::MinKpAnns => self.min_kp_anns = matches.get_one(id).copied(),
            Field::Bmin => self.bmin = matches.get_one(id).copied(),
            Field::WithDense => self.with_dense = flag(),
            Field::LocalCentralityWeights => self.local_centrality_weights = flag(),
            Field::OrientationInvariant => self.orientation_invariant = matches.get_one(id).copied(),
            Field::Blur => self.blur = matches.get_one(id).copied(),
        }
    }

    /// These values where set, `fallback`'s elsewhere.
    fn or(&self, fallback: &Values) -> Values {
        Values {
            train_annotations: self.train_annotations.clone().or_else(|| fallback.train_annotations.clone()),
            train_image_dir: self.train_image_dir.clone().or_else(|| fallback.train_image_dir.clone()),
            val_annotations: self.val_annotations.clone().or_else(|| fallback.val_annotations.clone()),
            val_image_dir: self.val_image_dir.clone().or_else(|| fallback.val_image_dir.clone()),
            square_edge: self.square_edge.or(fallback.square_edge),
            upsample: self.upsample.or(fallback.upsample),
            extended_scale: self.extended_scale || fallback.extended_scale,
            rescale_images: self.rescale_images.or(fallback.rescale_images),
            no_augmentation: self.no_augmentation || fallback.no_augmentation,
            min_kp_anns: self.min_kp_anns.or(fallback.min_kp_anns),
            bmin: self.bmin.or(fallback.bmin),
            with_dense: self.with_dense || fallback.with_dense,
            local_centrality_weights: self.local_centrality_weights || fallback.local_centrality_weights,
            orientation_invariant: self.orientation_invariant.or(fallback.orientation_invariant),
            blur: self.blur.or(fallback.blur),
        }
    }
}

/// The data flags: the generic ones set every dataset's setting, a data module's spelling
/// (`--crowdpose-square-edge`) that dataset's only, over the generic one; what is not given
/// comes from openpifpaf's defaults for the dataset.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DataArgs {
    generic: Values,
    /// The data modules whose flags were given, with their values.
    modules: Vec<(&'static str, Values)>,
    /// Every module flag given, to name in errors.
    given: Vec<(&'static str, &'static str)>,
}

/// The value parser of a field's flag.
fn arg(field: Field, id: &'static str, help: String) -> Arg {
    let arg = Arg::new(id).long(id).help(help);
    match field {
        Field::TrainAnnotations | Field::TrainImageDir | Field::ValAnnotations | Field::ValImageDir => {
            arg.value_parser(value_parser!(PathBuf)).value_name("PATH")
        }
        Field::SquareEdge => arg.value_parser(value_parser!(u32)).value_name("PIXELS"),
        Field::Upsample | Field::MinKpAnns => arg.value_parser(value_parser!(usize)).value_name("N"),
        Field::RescaleImages | Field::Bmin => arg.value_parser(value_parser!(f64)).value_name("VALUE"),
        Field::OrientationInvariant | Field::Blur => arg.value_parser(value_parser!(f64)).value_name("P"),
        Field::ExtendedScale | Field::NoAugmentation | Field::WithDense | Field::LocalCentralityWeights => {
            arg.action(ArgAction::SetTrue)
        }
    }
}

impl clap::Args for DataArgs {
    fn augment_args(cmd: Command) -> Command {
        let mut cmd = cmd.next_help_heading("Dataset (a data module's spelling sets one dataset of a combination)");
        for flag in FLAGS {
            let spellings: Vec<String> = modules_of(flag.field).map(|(_, long)| format!("--{long}")).collect();
            if flag.generic {
                let help = format!("{}; per dataset: {}", flag.help, spellings.join(", "));
                cmd = cmd.arg(arg(flag.field, flag.name, help));
            }
            for (module, long) in modules_of(flag.field) {
                // a module's spelling of a generic flag: listed in the generic flag's help
                let help = format!("{} ({module})", flag.help);
                cmd = cmd.arg(arg(flag.field, long, help).hide(flag.generic));
            }
        }
        cmd
    }

    fn augment_args_for_update(cmd: Command) -> Command {
        Self::augment_args(cmd)
    }
}

impl clap::FromArgMatches for DataArgs {
    fn from_arg_matches(matches: &ArgMatches) -> Result<Self, clap::Error> {
        let mut args = Self::default();
        args.update_from_arg_matches(matches)?;
        Ok(args)
    }

    fn update_from_arg_matches(&mut self, matches: &ArgMatches) -> Result<(), clap::Error> {
        let given = |id: &str| matches.value_source(id) == Some(clap::parser::ValueSource::CommandLine);
        for flag in FLAGS {
            if flag.generic && given(flag.name) {
                self.generic.read(flag.field, matches, flag.name);
            }
            for (module, long) in modules_of(flag.field).filter(|(_, long)| given(long)) {
                let index = match self.modules.iter().position(|(m, _)| *m == module) {
                    Some(index) => index,
                    None => {
                        self.modules.push((module, Values::default()));
                        self.modules.len() - 1
                    }
                };
                self.modules[index].1.read(flag.field, matches, long);
                self.given.push((module, long));
            }
        }
        Ok(())
    }
}

impl DataArgs {
    /// Fails on a data module's flag for no dataset of `sets`, and on the generic data paths
    /// when there are several datasets to give them to.
    pub fn check(&self, sets: &[TrainingSet]) -> Result<()> {
        let names: Vec<&str> = sets.iter().map(|s| s.name()).collect();
        for (module, long) in &self.given {
            if !sets.iter().any(|set| module_of(*set) == *module) {
                bail!("--{long}: a flag of {module}, which --dataset {} does not train", names.join("-"));
            }
        }
        if sets.len() > 1 {
            let generic = &self.generic;
            let paths = [
                (Field::TrainAnnotations, generic.train_annotations.is_some()),
                (Field::TrainImageDir, generic.train_image_dir.is_some()),
                (Field::ValAnnotations, generic.val_annotations.is_some()),
                (Field::ValImageDir, generic.val_image_dir.is_some()),
            ];
            if let Some((field, _)) = paths.iter().find(|(_, given)| *given) {
                let own: Vec<String> =
                    sets.iter().filter_map(|set| spelling(*field, module_of(*set))).map(|s| format!("--{s}")).collect();
                let generic = FLAGS.iter().find(|f| f.field == *field).map_or("", |f| f.name);
                bail!("--{generic}: with several datasets give each its own ({})", own.join(", "));
            }
        }
        Ok(())
    }

    /// The settings of `set`: its data module's flags, the generic flags where those are not
    /// given, openpifpaf's defaults for the others.
    pub fn resolve(&self, set: TrainingSet) -> Result<DataSettings> {
        let dataset = set.dataset();
        let Some(defaults) = dataset.training() else {
            bail!("--dataset {dataset}: not trainable here yet");
        };
        let own = self.modules.iter().find(|(module, _)| *module == defaults.module).map(|(_, values)| values);
        let values = own.map_or_else(|| self.generic.clone(), |own| own.or(&self.generic));
        let path = |given: &Option<PathBuf>, default: &str| given.clone().unwrap_or_else(|| default.into());
        let train_images = path(&values.train_image_dir, defaults.train_image_dir);
        let train = (path(&values.train_annotations, defaults.train_annotations), train_images.clone());
        let val_image_flag = display(Field::ValImageDir, defaults.module);
        let val_annotations = values.val_annotations.clone().or(defaults.val_annotations.map(PathBuf::from));
        let val = match (&val_annotations, &values.val_image_dir, defaults.val_image_dir) {
            (None, None, _) => None,
            (None, Some(_), _) => bail!("{val_image_flag} without {}", display(Field::ValAnnotations, defaults.module)),
            (Some(a), Some(d), _) => Some((a.clone(), d.clone())),
            (Some(a), None, Some(d)) => Some((a.clone(), d.into())),
            (Some(a), None, None) => Some((a.clone(), train_images)),
        };
        directory(&train.1, &display(Field::TrainImageDir, defaults.module))?;
        if let Some((_, dir)) = &val {
            directory(dir, &val_image_flag)?;
        }
        let square_edge = values.square_edge.unwrap_or(defaults.square_edge);
        if square_edge < 16 {
            bail!("--square-edge {square_edge}: at least 16 pixels");
        }
        let rescale_images = values.rescale_images.unwrap_or(1.0);
        if !(rescale_images.is_finite() && rescale_images > 0.0) {
            bail!("--rescale-images {rescale_images}: must be positive");
        }
        let probability = |value: Option<f64>, field: Field| match value.unwrap_or(0.0) {
            p if (0.0..=1.0).contains(&p) => Ok(p),
            p => Err(anyhow::anyhow!("{} {p}: not a probability (from 0 to 1)", display(field, defaults.module))),
        };
        let mut rotations = defaults.rotations;
        if !dataset.frame_pairs() {
            rotations.by90 = probability(values.orientation_invariant, Field::OrientationInvariant)?;
        }
        let blur = probability(values.blur, Field::Blur)?;
        let augment = (!values.no_augmentation).then(|| AugmentConfig {
            square_edge,
            scale_range: defaults.scale_range(values.extended_scale, rescale_images),
            rotations,
            blur,
            ..AugmentConfig::for_dataset(defaults)
        });
        let training_weights = match values.local_centrality_weights {
            false => None,
            true => match defaults.training_weights(dataset.pose()) {
                Some(weights) => Some(weights),
                None => {
                    let with: Vec<&str> = Dataset::ALL
                        .iter()
                        .filter(|d| d.training().is_some_and(|t| t.local_centrality_weights.is_some()))
                        .map(|d| d.name())
                        .collect();
                    let flag = display(Field::LocalCentralityWeights, defaults.module);
                    bail!("{flag}: {dataset} has no local centrality weights (only {})", with.join(" and "))
                }
            },
        };
        let bmin = values.bmin.unwrap_or(defaults.bmin);
        if !(bmin.is_finite() && bmin >= 0.0) {
            bail!("--bmin {bmin}: must be a non-negative number of pixels");
        }
        Ok(DataSettings {
            defaults,
            train,
            val,
            upsample: values.upsample.unwrap_or(defaults.upsample_stride),
            dense: values.with_dense,
            augment,
            square_edge,
            min_kp_anns: values.min_kp_anns.unwrap_or(defaults.min_kp_anns),
            bmin,
            training_weights,
        })
    }
}

/// The openpifpaf data module whose flags `set` reads (`cocokp`'s for `cocokpst`).
fn module_of(set: TrainingSet) -> &'static str {
    set.dataset().training().map_or("", |defaults| defaults.module)
}

/// The data module's spelling of `field`, if it has one. A module with validation annotations
/// but no flag for the validation images validates on its training images (CrowdPose's one
/// image directory).
fn spelling(field: Field, module: &str) -> Option<&'static str> {
    let own = |field| modules_of(field).find(|(m, _)| *m == module).map(|(_, long)| long);
    let shares_images = || field == Field::ValImageDir && own(Field::ValAnnotations).is_some();
    own(field).or_else(|| shares_images().then(|| own(Field::TrainImageDir)).flatten())
}

/// Every data module's spelling of the validation data flag `field` (`ValAnnotations` or
/// `ValImageDir`), for `eval`'s aliases.
fn val_spellings(field: Field) -> Vec<&'static str> {
    let mut modules: Vec<&str> = modules_of(Field::ValAnnotations).map(|(module, _)| module).collect();
    modules.dedup();
    modules.iter().filter_map(|module| spelling(field, module)).collect()
}

/// The data modules' spellings of `--val-annotations`.
pub fn val_annotation_spellings() -> Vec<&'static str> {
    val_spellings(Field::ValAnnotations)
}

/// The data modules' spellings of `--val-image-dir` (CrowdPose's `--crowdpose-image-dir`).
pub fn val_image_dir_spellings() -> Vec<&'static str> {
    val_spellings(Field::ValImageDir)
}

/// `--` and the flag that sets `field` for the data module: its own spelling, else the
/// generic one.
fn display(field: Field, module: &str) -> String {
    let generic = FLAGS.iter().find(|f| f.field == field).map_or("", |f| f.name);
    format!("--{}", spelling(field, module).unwrap_or(generic))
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
    use pifpaf::metadata::Dataset;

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
        let data = Cli::try_parse_from(all)?.data;
        data.check(&[TrainingSet::Dataset(dataset)])?;
        data.resolve(TrainingSet::Dataset(dataset))
    }

    #[test]
    fn unset_flags_take_the_datasets_defaults() {
        let car = resolve(Dataset::APOLLOCAR_66, &[]).unwrap();
        assert_eq!((car.square_edge, car.upsample, car.min_kp_anns, car.bmin), (513, 1, 1, 1.0));
        assert_eq!(car.augment.as_ref().unwrap().scale_range, (0.33, 1.33));
        assert_eq!(car.augment.unwrap().min_size, Some(32.0));
        assert!(car.train.0.ends_with("apollo_keypoints_66_train.json"));
        let people = resolve(Dataset::CROWDPOSE, &["--crowdpose-extended-scale"]).unwrap();
        assert_eq!((people.square_edge, people.bmin), (385, 0.1));
        assert_eq!(people.augment.unwrap().scale_range, (0.25, 2.0));
    }

    #[test]
    fn aliases_set_the_generic_flags() {
        let animal = resolve(
            Dataset::ANIMALPOSE,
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
        let coco = resolve(Dataset::COCOKP, &["--cocokp-with-dense", "--cocokp-min-kp-anns", "3"]).unwrap();
        assert!(coco.dense);
        assert_eq!(coco.min_kp_anns, 3);
    }

    #[test]
    fn crowdpose_validates_in_its_one_image_directory() {
        let people = resolve(Dataset::CROWDPOSE, &["--crowdpose-val-annotations", "val.json"]).unwrap();
        let (annotations, images) = people.val.unwrap();
        assert_eq!((annotations.as_path(), images), (Path::new("val.json"), people.train.1));
    }

    #[test]
    fn bad_settings_name_their_flag() {
        let err = resolve(Dataset::ANIMALPOSE, &["--apollo-apply-local-centrality-weights"]).unwrap_err();
        assert!(err.to_string().contains("a flag of apollo, which --dataset animal does not train"), "{err}");
        let err = resolve(Dataset::APOLLOCAR_24, &["--apollo-apply-local-centrality-weights"]).unwrap_err();
        assert!(err.to_string().contains("apollo-66"), "{err}");
        let car = resolve(Dataset::APOLLOCAR_66, &["--apollo-apply-local-centrality-weights"]).unwrap();
        assert_eq!(car.training_weights.unwrap().0.len(), 66);
        let err = resolve(Dataset::APOLLOCAR_24, &["--val-annotations", "v.json"]).unwrap_err();
        assert!(err.to_string().contains("--apollo-val-image-dir"), "{err}");
        let posetrack = resolve(Dataset::POSETRACK, &[]).unwrap();
        assert_eq!(posetrack.augment.unwrap().absolute_reference, Some(801));
    }

    #[test]
    fn a_modules_spelling_sets_its_dataset_of_a_combination_only() {
        let here = std::env::temp_dir().display().to_string();
        let all = [
            "pifpaf",
            "--cocokp-train-image-dir",
            &here,
            "--crowdpose-image-dir",
            &here,
            "--cocokp-train-annotations",
            "people.json",
            "--crowdpose-train-annotations",
            "crowd.json",
            "--square-edge",
            "129",
            "--crowdpose-square-edge",
            "161",
            "--cocokp-with-dense",
        ];
        let data = Cli::try_parse_from(all).unwrap().data;
        let sets = [TrainingSet::Dataset(Dataset::COCOKP), TrainingSet::Dataset(Dataset::CROWDPOSE)];
        data.check(&sets).unwrap();
        let (coco, crowd) = (data.resolve(sets[0]).unwrap(), data.resolve(sets[1]).unwrap());
        assert_eq!((coco.train.0.as_path(), coco.square_edge, coco.dense), (Path::new("people.json"), 129, true));
        assert_eq!((crowd.train.0.as_path(), crowd.square_edge, crowd.dense), (Path::new("crowd.json"), 161, false));
        // a flag of a module not trained, and generic paths for two datasets
        let err = data.check(&sets[..1]).unwrap_err().to_string();
        assert!(err.starts_with("--crowdpose-train-annotations: a flag of crowdpose, which --dataset cocokp"), "{err}");
        let generic = Cli::try_parse_from(["pifpaf", "--train-annotations", "a.json"]).unwrap().data;
        let err = generic.check(&sets).unwrap_err().to_string();
        assert!(err.contains("--cocokp-train-annotations, --crowdpose-train-annotations"), "{err}");
        generic.check(&sets[1..]).unwrap();
    }

    #[test]
    fn missing_data_names_the_datasets_flag() {
        let data = Cli::try_parse_from(["pifpaf"]).unwrap().data;
        let err = data.resolve(TrainingSet::Dataset(Dataset::CROWDPOSE)).unwrap_err().to_string();
        assert!(err.contains("(set it with --crowdpose-image-dir)"), "{err}");
        let err = data.resolve(TrainingSet::CocoKpSt).unwrap_err().to_string();
        assert!(err.contains("(set it with --cocokp-train-image-dir)"), "{err}");
    }
}
