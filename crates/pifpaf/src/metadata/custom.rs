//! A dataset of one's own keypoints, from a TOML file: openpifpaf's most asked-for plugin,
//! without writing one. `--dataset custom --dataset-spec mice.toml` trains, evaluates, predicts
//! and tracks it like a built-in dataset; its heads carry the spec's `name`.
//!
//! ```toml
//! name = "mice"                                 # the --dataset name and the heads' dataset
//! keypoints = ["snout", "left_ear", "right_ear", "tail"]
//! skeleton = [[1, 2], [1, 3], [1, 4]]           # 1-based, as in COCO files
//! sigmas = [0.03, 0.04, 0.04, 0.06]             # OKS sigmas [default: 0.05 each]
//! hflip = [["left_ear", "right_ear"]]           # flip partners, both ways [default: none]
//! # score_weights = [...]                       # [default: 1 each]
//! # upright_pose = [[x, y, v], ...]             # drawing [default: the keypoints in a row]
//! # draw_skeleton = [[1, 2], ...]               # [default: the skeleton]
//!
//! [training]                                    # COCO's recipe (cocokp) but for these keys
//! train_annotations = "annotations/train.json"  # COCO keypoint files with these keypoints
//! train_image_dir = "images/train"
//! val_annotations = "annotations/val.json"      # optional; validation runs when given
//! val_image_dir = "images/val"                  # [default: train_image_dir]
//! # square_edge = 385, bmin = 0.1, category_id = 1, min_kp_anns = 1, upsample = 1
//!
//! [evaluation]                                  # optional: pifpaf eval --dataset custom
//! annotations = "annotations/val.json"
//! image_dir = "images/val"
//! long_edge = 641                               # 0: the images as they are [default: 641]
//! ```
//!
//! Relative paths are relative to the spec file's folder. Unknown keys are errors, so that a
//! typo does not silently fall back to a default.

use std::path::Path;

use serde::Deserialize;

use super::{Connection, DatasetSpec, EvaluationDefaults, KeypointMetric, PoseMeta, TrainingDefaults, training};
use crate::{Error, Result, limits};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default = "default_name")]
    name: String,
    keypoints: Vec<String>,
    skeleton: Vec<[usize; 2]>,
    sigmas: Option<Vec<f32>>,
    score_weights: Option<Vec<f32>>,
    #[serde(default)]
    hflip: Vec<[String; 2]>,
    upright_pose: Option<Vec<[f32; 3]>>,
    draw_skeleton: Option<Vec<[usize; 2]>>,
    training: Option<Training>,
    evaluation: Option<Evaluation>,
}

fn default_name() -> String {
    "custom".into()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Training {
    train_annotations: String,
    train_image_dir: String,
    val_annotations: Option<String>,
    val_image_dir: Option<String>,
    square_edge: Option<u32>,
    bmin: Option<f64>,
    category_id: Option<u64>,
    min_kp_anns: Option<usize>,
    upsample: Option<usize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Evaluation {
    annotations: String,
    image_dir: String,
    long_edge: Option<u32>,
}

/// Reads the spec file `path` (it is validated when it becomes a [`super::Dataset`]).
pub fn read(path: &Path) -> Result<DatasetSpec> {
    let fail = |reason: String| Error::Spec { path: path.to_owned(), reason };
    let text = limits::read_to_string(path, limits::MAX_SPEC_BYTES)?;
    let file: File = toml::from_str(&text).map_err(|e| fail(e.to_string().trim_end().replace('\n', " ")))?;
    let folder = path.parent().unwrap_or(Path::new(""));
    spec(file, folder).map_err(fail)
}

/// Leaks `text` for the program's lifetime, as a spec's strings live as long as the built-in
/// ones.
fn leak(text: String) -> &'static str {
    Box::leak(text.into_boxed_str())
}

/// `path` relative to the spec's `folder`, leaked.
fn relative(folder: &Path, path: String) -> &'static str {
    match Path::new(&path).is_absolute() {
        true => leak(path),
        false => leak(folder.join(path).to_string_lossy().into_owned()),
    }
}

fn spec(file: File, folder: &Path) -> std::result::Result<DatasetSpec, String> {
    let n = file.keypoints.len();
    if n > limits::MAX_SPEC_KEYPOINTS {
        return Err(format!("{n} keypoints, more than {}", limits::MAX_SPEC_KEYPOINTS));
    }
    let name_ok = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !name_ok(&file.name) {
        return Err(format!("name `{}`: letters, digits and `_` only (datasets are joined with `-`)", file.name));
    }
    if let Some(k) = file.keypoints.iter().find(|k| k.is_empty()) {
        return Err(format!("keypoint name `{k}` is empty"));
    }
    let zero_based = |key: &str, pairs: Vec<[usize; 2]>| -> std::result::Result<&'static [Connection], String> {
        let pairs = pairs
            .into_iter()
            .map(|[a, b]| match (a.checked_sub(1), b.checked_sub(1)) {
                (Some(a), Some(b)) => Ok((a, b)),
                _ => Err(format!("{key}: [{a}, {b}]: keypoints are numbered from 1")),
            })
            .collect::<std::result::Result<Vec<_>, _>>()?;
        Ok(pairs.leak())
    };
    let skeleton = zero_based("skeleton", file.skeleton)?;
    let draw_skeleton = match file.draw_skeleton {
        Some(pairs) => zero_based("draw_skeleton", pairs)?,
        None => skeleton,
    };
    let hflip: Vec<(&'static str, &'static str)> = file
        .hflip
        .into_iter()
        .flat_map(|[a, b]| {
            let (a, b) = (leak(a), leak(b));
            [(a, b), (b, a)]
        })
        .collect();
    let per_keypoint = |key: &str, values: Option<Vec<f32>>, default: f32| match values {
        Some(v) if v.len() != n => Err(format!("{key}: {} values for {n} keypoints", v.len())),
        Some(v) => Ok(&*v.leak()),
        None => Ok(&*vec![default; n].leak()),
    };
    let upright_pose = match file.upright_pose {
        Some(pose) => pose,
        None => (0..n).map(|i| [i as f32, 0.0, 2.0]).collect(),
    };
    let name = leak(file.name);
    let pose = PoseMeta {
        keypoints: file.keypoints.into_iter().map(leak).collect::<Vec<_>>().leak(),
        skeleton,
        sigmas: per_keypoint("sigmas", file.sigmas, 0.05)?,
        score_weights: per_keypoint("score_weights", file.score_weights, 1.0)?,
        hflip: hflip.leak(),
        upright_pose: upright_pose.leak(),
        draw_skeleton,
    };
    let training = file.training.map(|t| {
        let base = training::COCOKP;
        TrainingDefaults {
            module: name,
            module_flags: &[],
            flag_spellings: &[],
            train_annotations: relative(folder, t.train_annotations),
            train_image_dir: relative(folder, t.train_image_dir),
            val_annotations: t.val_annotations.map(|p| relative(folder, p)),
            val_image_dir: t.val_image_dir.map(|p| relative(folder, p)),
            square_edge: t.square_edge.unwrap_or(base.square_edge),
            bmin: t.bmin.unwrap_or(base.bmin),
            category_id: t.category_id.unwrap_or(base.category_id),
            min_kp_anns: t.min_kp_anns.unwrap_or(base.min_kp_anns),
            upsample_stride: t.upsample.unwrap_or(base.upsample_stride),
            ..base
        }
    });
    let evaluation = file.evaluation.map(|e| EvaluationDefaults {
        annotations: relative(folder, e.annotations),
        image_dir: relative(folder, e.image_dir),
        long_edge: match e.long_edge {
            Some(0) => None,
            edge => Some(edge.unwrap_or(641)),
        },
        metric: KeypointMetric::Coco,
    });
    Ok(DatasetSpec {
        name,
        headmeta_dataset: name,
        pose,
        dense_connections: None,
        frame_pairs: false,
        eval_flag_prefix: name,
        training,
        evaluation,
    })
}

#[cfg(test)]
mod tests {
    use super::super::Dataset;
    use super::*;

    /// A scratch folder for spec files, removed when the guard drops.
    fn scratch() -> tempfile::TempDir {
        tempfile::Builder::new().prefix("pifpaf-spec-").tempdir().unwrap()
    }

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    const MICE: &str = r#"
name = "mice"
keypoints = ["snout", "left_ear", "right_ear", "tail"]
skeleton = [[1, 2], [1, 3], [1, 4]]
hflip = [["left_ear", "right_ear"]]

[training]
train_annotations = "train.json"
train_image_dir = "/data/images"
square_edge = 513

[evaluation]
annotations = "val.json"
image_dir = "images"
long_edge = 0
"#;

    #[test]
    fn a_spec_reads_with_its_defaults_and_paths_relative_to_it() {
        let tmp = scratch();
        let path = write(tmp.path(), "mice.toml", MICE);
        let mice = Dataset::from_spec_file(&path).unwrap();
        assert_eq!((mice.name(), mice.headmeta_dataset()), ("mice", "mice"));
        let pose = mice.pose();
        assert_eq!(pose.skeleton, &[(0, 1), (0, 2), (0, 3)]);
        assert_eq!(pose.draw_skeleton, pose.skeleton);
        assert_eq!((pose.sigmas, pose.score_weights), (&[0.05; 4][..], &[1.0; 4][..]));
        assert_eq!(pose.hflip_indices(), [0, 2, 1, 3]);
        let training = mice.training().unwrap();
        let folder = path.parent().unwrap();
        assert_eq!(training.train_annotations, folder.join("train.json").to_str().unwrap());
        assert_eq!((training.train_image_dir, training.square_edge), ("/data/images", 513));
        // the rest is cocokp's recipe
        assert_eq!((training.bmin, training.scale_range), (0.1, (0.4, 2.0)));
        let evaluation = mice.evaluation().unwrap();
        assert_eq!((evaluation.long_edge, evaluation.metric), (None, KeypointMetric::Coco));
        assert_eq!(evaluation.image_dir, folder.join("images").to_str().unwrap());
        assert_ne!(mice, Dataset::COCOKP);
    }

    #[test]
    fn a_bad_spec_names_its_file_and_the_problem() {
        let cases = [
            (MICE.replace("hflip", "hflips"), "unknown field `hflips`"),
            (MICE.replace("[1, 4]]", "[0, 4]]"), "numbered from 1"),
            (MICE.replace("[1, 4]]", "[1, 5]]"), "connection (0, 4)"),
            (MICE.replace("\"tail\"]", "\"tail\"]\nsigmas = [0.1]"), "sigmas: 1 values for 4 keypoints"),
            (MICE.replace("\"mice\"", "\"my-mice\""), "letters, digits"),
            (MICE.replace("\"mice\"", "\"cocokp\""), "built-in"),
            (MICE.replace("right_ear\"]]", "tails\"]]"), "`tails`"),
            (MICE.replace("keypoints = [", "keypoints = 3 #"), "keypoints"),
            ("name = ".to_owned(), "TOML"),
        ];
        let tmp = scratch();
        for (i, (text, expected)) in cases.iter().enumerate() {
            let path = write(tmp.path(), &format!("bad{i}.toml"), text);
            let err = Dataset::from_spec_file(&path).map(|_| ()).unwrap_err();
            assert!(matches!(err, Error::Spec { .. }), "{err:?}");
            let message = err.to_string();
            assert!(message.contains(&format!("bad{i}.toml")) && message.contains(expected), "{message}");
            assert!(!message.contains('\n'), "{message}");
        }
        let missing = Dataset::from_spec_file(Path::new("/nonexistent/spec.toml")).unwrap_err();
        assert!(matches!(missing, Error::Io { .. }), "{missing:?}");
    }
}
