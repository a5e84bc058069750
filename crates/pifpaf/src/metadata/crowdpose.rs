//! CrowdPose person keypoints (openpifpaf `plugins/crowdpose/module.py`).

use super::{
    Connection, DatasetSpec, EvaluationDefaults, KeypointMetric, PoseMeta, Rotations, TrainingDefaults, training,
};

/// The 14 CrowdPose keypoints: COCO's body keypoints, then `head` and `neck`.
const KEYPOINTS: &[&str] = &[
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
    "head",
    "neck",
];

/// `SKELETON`, 0-based: the 15 connections of the CAF head, also drawn.
const SKELETON: &[Connection] = &[
    (12, 13),
    (13, 0),
    (13, 1),
    (0, 1),
    (6, 7),
    (0, 2),
    (2, 4),
    (1, 3),
    (3, 5),
    (0, 6),
    (1, 7),
    (6, 8),
    (8, 10),
    (7, 9),
    (9, 11),
];

/// `SIGMAS`, from the CrowdPose evaluation API: COCO's body sigmas; head and neck take the
/// shoulders' 0.079.
const SIGMAS: &[f32] =
    &[0.079, 0.079, 0.072, 0.072, 0.062, 0.062, 0.107, 0.107, 0.087, 0.087, 0.089, 0.089, 0.079, 0.079];

/// The data module gives its CIF meta no score weights, so openpifpaf's `Annotation` weighs
/// every keypoint equally.
const SCORE_WEIGHTS: &[f32] = &[1.0; 14];

/// The entries of COCO's `HFLIP` (which the data module reuses) that name CrowdPose keypoints:
/// all but the eyes and ears. `head` and `neck` map to themselves.
const HFLIP: &[(&str, &str)] = super::coco::HFLIP.split_at(4).1;

/// `UPRIGHT_POSE`: COCO's upright body, with the head above the neck.
const UPRIGHT_POSE: &[[f32; 3]] = &[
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
    [0.0, 10.3, 2.0],
    [0.0, 9.3, 2.0],
];

/// The CrowdPose person pose.
const PERSON: PoseMeta = PoseMeta {
    keypoints: KEYPOINTS,
    skeleton: SKELETON,
    sigmas: SIGMAS,
    score_weights: SCORE_WEIGHTS,
    hflip: HFLIP,
    upright_pose: UPRIGHT_POSE,
    draw_skeleton: SKELETON,
};

/// openpifpaf's `crowdpose` data module: one image directory for training and validation.
pub(super) const SPEC: DatasetSpec = DatasetSpec {
    name: "crowdpose",
    headmeta_dataset: "crowdpose",
    pose: PERSON,
    dense_connections: None,
    frame_pairs: false,
    eval_flag_prefix: "crowdpose",
    training: Some(TrainingDefaults {
        module: "crowdpose",
        module_flags: &[&[
            "train-annotations",
            "train-image-dir",
            "val-annotations",
            "square-edge",
            "upsample",
            "extended-scale",
            "rescale-images",
            "no-augmentation",
            "min-kp-anns",
            "orientation-invariant",
        ]],
        flag_spellings: &[("train-image-dir", "crowdpose-image-dir")],
        train_annotations: "data-crowdpose/json/crowdpose_train.json",
        train_image_dir: "data-crowdpose/images/",
        val_image_dir: None,
        annotation_jitter: 0.5,
        rotations: Rotations::NONE,
        ..training::COCOKP
    }),
    evaluation: Some(EvaluationDefaults {
        annotations: "data-crowdpose/json/crowdpose_val.json",
        image_dir: "data-crowdpose/images/",
        long_edge: Some(641),
        metric: KeypointMetric::CrowdPose,
    }),
};
