//! PoseTrack person keypoints (openpifpaf `plugins/posetrack/constants.py`), as the
//! `posetrack2018` data module builds its single-image CIF and CAF metas. The `posetrack2017`
//! data module remaps its annotations to these keypoints and uses the same metas.

use super::{Connection, DatasetSpec, PoseMeta, Rotations, TrainingDefaults, training};

/// The 17 PoseTrack 2018 keypoints: COCO's, with the eyes replaced by `head_bottom` and
/// `head_top`. The ears are never annotated.
const KEYPOINTS: &[&str] = &[
    "nose",
    "head_bottom",
    "head_top",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// `SKELETON`, 0-based: the 18 connections of the CAF head, also drawn.
const SKELETON: &[Connection] = &[
    (15, 13),
    (13, 11),
    (16, 14),
    (14, 12),
    (11, 12),
    (5, 11),
    (6, 12),
    (5, 7),
    (6, 8),
    (7, 9),
    (8, 10),
    (1, 5),
    (1, 6),
    (1, 2),
    (0, 1),
    (0, 2),
    (0, 3),
    (0, 4),
];

/// `DENSER_CONNECTIONS`, 0-based: the 23 connections of the dense CAF head
/// (`--posetrack-with-dense`), none of them in [`SKELETON`].
pub(super) const DENSER_CONNECTIONS: &[Connection] = &[
    (5, 6),
    (7, 8),
    (9, 10),
    (13, 14),
    (15, 16),
    (5, 9),
    (6, 10),
    (9, 11),
    (10, 12),
    (1, 9),
    (1, 10),
    (11, 14),
    (12, 13),
    (13, 16),
    (14, 15),
    (5, 12),
    (6, 11),
    (5, 2),
    (6, 2),
    (5, 0),
    (6, 0),
    (7, 1),
    (8, 1),
];

/// `SIGMAS`: COCO's, with 0.08 for `head_bottom` and 0.06 for `head_top`.
const SIGMAS: &[f32] = &[
    0.026, 0.08, 0.06, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072, 0.062, 0.062, 0.107, 0.107, 0.087, 0.087, 0.089, 0.089,
];

/// The data module gives its CIF meta no score weights, so openpifpaf's `Annotation` weighs
/// every keypoint equally. (The tracking decoder re-weighs its tracks' poses itself.)
const SCORE_WEIGHTS: &[f32] = &[1.0; 17];

/// The entries of COCO's `HFLIP` (which the data module flips with) that name PoseTrack
/// keypoints: all but the eyes. The head keypoints map to themselves.
const HFLIP: &[(&str, &str)] = super::coco::HFLIP.split_at(2).1;

/// `UPRIGHT_POSE`: COCO's body below a PoseTrack head.
const UPRIGHT_POSE: &[[f32; 3]] = &[
    [0.2, 9.3, 2.0],
    [-0.05, 9.0, 2.0],
    [0.05, 10.0, 2.0],
    [-0.7, 9.5, 2.0],
    [0.7, 9.5, 2.0],
    [-1.4, 8.0, 2.0],
    [1.4, 8.0, 2.0],
    [-1.75, 6.0, 2.0],
    [1.75, 6.2, 2.0],
    [-1.75, 4.0, 2.0],
    [1.75, 4.2, 2.0],
    [-1.26, 4.0, 2.0],
    [1.26, 4.0, 2.0],
    [-1.4, 2.0, 2.0],
    [1.4, 2.1, 2.0],
    [-1.4, 0.0, 2.0],
    [1.4, 0.1, 2.0],
];

/// The PoseTrack person pose.
const PERSON: PoseMeta = PoseMeta {
    keypoints: KEYPOINTS,
    skeleton: SKELETON,
    sigmas: SIGMAS,
    score_weights: SCORE_WEIGHTS,
    hflip: HFLIP,
    upright_pose: UPRIGHT_POSE,
    draw_skeleton: SKELETON,
};

/// openpifpaf's `posetrack2018` data module (`plugins/posetrack/posetrack2018.py`): frame
/// pairs of annotation files (one JSON per sequence) under its data root, evaluated on
/// sequences (`crate::eval::posetrack`), not single images.
pub(super) const SPEC: DatasetSpec = DatasetSpec {
    name: "posetrack2018",
    headmeta_dataset: "posetrack2018",
    pose: PERSON,
    dense_connections: Some(DENSER_CONNECTIONS),
    frame_pairs: true,
    eval_flag_prefix: "posetrack",
    training: Some(TrainingDefaults {
        module: "posetrack2018",
        module_flags: &[&["train-annotations", "train-image-dir"]],
        flag_spellings: &[("train-image-dir", "posetrack2018-data-root")],
        train_annotations: "data-posetrack2018/annotations/train",
        train_image_dir: "data-posetrack2018",
        val_image_dir: None,
        scale_range: (0.5, 2.0),
        absolute_reference: Some(801),
        extended_scale_range: (0.5, 2.0),
        rotations: Rotations { by90: 0.25, by90_perturbation: 30.0, by90_prepad: true, uniform: 0.75 },
        ..training::COCOKP
    }),
    evaluation: None,
};
