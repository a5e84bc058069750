//! COCO person keypoints (openpifpaf `plugins/coco/constants.py`).

use super::{Connection, DatasetSpec, EvaluationDefaults, KeypointMetric, PoseMeta, training};

/// The 17 COCO person keypoints.
pub(super) const KEYPOINTS: &[&str] = &[
    "nose",
    "left_eye",
    "right_eye",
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

/// `COCO_PERSON_SKELETON`, 0-based: the 19 connections of openpifpaf's CAF head.
pub(super) const SKELETON: &[Connection] = &[
    (15, 13),
    (13, 11),
    (16, 14),
    (14, 12),
    (11, 12),
    (5, 11),
    (6, 12),
    (5, 6),
    (5, 7),
    (6, 8),
    (7, 9),
    (8, 10),
    (1, 2),
    (0, 1),
    (0, 2),
    (1, 3),
    (2, 4),
    (3, 5),
    (4, 6),
];

/// `DENSER_COCO_PERSON_CONNECTIONS`, 0-based: the dense skeleton's connections that are not in
/// [`SKELETON`] (paper Fig. 7b), in openpifpaf's order.
pub(super) const DENSER_CONNECTIONS: &[Connection] = &[
    (0, 3),
    (0, 4),
    (3, 4),
    (0, 5),
    (0, 6),
    (1, 5),
    (2, 6),
    (5, 12),
    (6, 11),
    (5, 9),
    (6, 10),
    (7, 8),
    (9, 10),
    (9, 11),
    (10, 12),
    (9, 13),
    (10, 14),
    (11, 14),
    (12, 13),
    (11, 15),
    (12, 16),
    (13, 16),
    (14, 15),
    (13, 14),
    (15, 16),
];

/// `COCO_PERSON_SIGMAS`.
const SIGMAS: &[f32] = &[
    0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072, 0.062, 0.062, 0.107, 0.107, 0.087, 0.087, 0.089,
    0.089,
];

/// `COCO_PERSON_SCORE_WEIGHTS`: the three highest keypoint confidences weigh 3x.
const SCORE_WEIGHTS: &[f32] = &[3.0, 3.0, 3.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];

/// `HFLIP` (CrowdPose and PoseTrack flip with it too: eyes and ears come first).
pub(super) const HFLIP: &[(&str, &str)] = &[
    ("left_eye", "right_eye"),
    ("right_eye", "left_eye"),
    ("left_ear", "right_ear"),
    ("right_ear", "left_ear"),
    ("left_shoulder", "right_shoulder"),
    ("right_shoulder", "left_shoulder"),
    ("left_elbow", "right_elbow"),
    ("right_elbow", "left_elbow"),
    ("left_wrist", "right_wrist"),
    ("right_wrist", "left_wrist"),
    ("left_hip", "right_hip"),
    ("right_hip", "left_hip"),
    ("left_knee", "right_knee"),
    ("right_knee", "left_knee"),
    ("left_ankle", "right_ankle"),
    ("right_ankle", "left_ankle"),
];

/// `COCO_UPRIGHT_POSE`.
const UPRIGHT_POSE: &[[f32; 3]] = &[
    [0.0, 9.3, 2.0],
    [-0.35, 9.7, 2.0],
    [0.35, 9.7, 2.0],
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

/// The COCO person pose.
pub(super) const PERSON: PoseMeta = PoseMeta {
    keypoints: KEYPOINTS,
    skeleton: SKELETON,
    sigmas: SIGMAS,
    score_weights: SCORE_WEIGHTS,
    hflip: HFLIP,
    upright_pose: UPRIGHT_POSE,
    draw_skeleton: SKELETON,
};

/// openpifpaf's `cocokp` data module (`plugins/coco/cocokp.py`).
pub(super) const SPEC: DatasetSpec = DatasetSpec {
    name: "cocokp",
    headmeta_dataset: "cocokp",
    pose: PERSON,
    dense_connections: Some(DENSER_CONNECTIONS),
    frame_pairs: false,
    eval_flag_prefix: "coco",
    training: Some(training::COCOKP),
    evaluation: Some(EvaluationDefaults {
        annotations: "data-mscoco/annotations/person_keypoints_val2017.json",
        image_dir: "data-mscoco/images/val2017/",
        long_edge: Some(641),
        metric: KeypointMetric::Coco,
    }),
};
