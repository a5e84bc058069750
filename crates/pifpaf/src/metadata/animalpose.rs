//! Animal-Pose keypoints (openpifpaf `plugins/animalpose/constants.py`): one `animal` category
//! for cats, cows, dogs, sheep and horses.

use super::{Connection, DatasetSpec, EvaluationDefaults, KeypointMetric, PoseMeta, TrainingDefaults, training};

/// `ANIMAL_KEYPOINTS`: 20 keypoints, spelled as openpifpaf spells them (`withers` in lower
/// case; its VOC-to-COCO conversion script maps the VOC names, `ALTERNATIVE_NAMES`, to these).
const KEYPOINTS: &[&str] = &[
    "Nose",
    "L_eye",
    "R_eye",
    "L_ear",
    "R_ear",
    "Throat",
    "Tail",
    "withers",
    "L_F_elbow",
    "R_F_elbow",
    "L_B_elbow",
    "R_B_elbow",
    "L_F_knee",
    "R_F_knee",
    "L_B_knee",
    "R_B_knee",
    "L_F_paw",
    "R_F_paw",
    "L_B_paw",
    "R_B_paw",
];

/// `ANIMAL_SKELETON`, 0-based: 12 torso and face connections, then 8 leg connections; the CAF
/// head's and the drawn skeleton.
const SKELETON: &[Connection] = &[
    (0, 1),
    (0, 2),
    (0, 5),
    (1, 3),
    (2, 4),
    (1, 2),
    (5, 7),
    (5, 8),
    (5, 9),
    (6, 7),
    (6, 10),
    (6, 11),
    (9, 13),
    (13, 17),
    (8, 12),
    (12, 16),
    (11, 15),
    (15, 19),
    (10, 14),
    (14, 18),
];

/// `ANIMAL_SIGMAS`: COCO's face sigmas; throat, tail and withers take the shoulders' 0.079,
/// elbows, knees and paws COCO's elbows, knees and ankles.
const SIGMAS: &[f32] = &[
    0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.079, 0.072, 0.072, 0.072, 0.072, 0.087, 0.087, 0.087, 0.087,
    0.089, 0.089, 0.089, 0.089,
];

/// `ANIMAL_SCORE_WEIGHTS`: the sorted confidences in quarters weigh 5, 3, 1 and 0.5.
const SCORE_WEIGHTS: &[f32] =
    &[5.0, 5.0, 5.0, 5.0, 5.0, 3.0, 3.0, 3.0, 3.0, 3.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.5];

/// `HFLIP`. Nose, throat, tail and withers map to themselves.
const HFLIP: &[(&str, &str)] = &[
    ("L_eye", "R_eye"),
    ("R_eye", "L_eye"),
    ("L_ear", "R_ear"),
    ("R_ear", "L_ear"),
    ("L_F_elbow", "R_F_elbow"),
    ("R_F_elbow", "L_F_elbow"),
    ("L_B_elbow", "R_B_elbow"),
    ("R_B_elbow", "L_B_elbow"),
    ("L_F_knee", "R_F_knee"),
    ("R_F_knee", "L_F_knee"),
    ("L_B_knee", "R_B_knee"),
    ("R_B_knee", "L_B_knee"),
    ("L_F_paw", "R_F_paw"),
    ("R_F_paw", "L_F_paw"),
    ("L_B_paw", "R_B_paw"),
    ("R_B_paw", "L_B_paw"),
];

/// `ANIMAL_POSE`: a standing quadruped seen from its side, head at the left.
const UPRIGHT_POSE: &[[f32; 3]] = &[
    [0.0, 4.3, 2.0],
    [-0.4, 4.7, 2.0],
    [0.4, 4.7, 2.0],
    [-0.7, 5.0, 2.0],
    [0.7, 5.0, 2.0],
    [0.2, 3.0, 2.0],
    [6.7, 3.8, 2.0],
    [0.8, 4.0, 2.0],
    [1.0, 2.0, 2.0],
    [0.6, 2.2, 2.0],
    [5.8, 2.1, 2.0],
    [6.3, 2.3, 2.0],
    [0.8, 0.8, 2.0],
    [0.4, 1.0, 2.0],
    [6.0, 0.9, 2.0],
    [6.5, 1.1, 2.0],
    [1.0, 0.0, 2.0],
    [0.6, 0.2, 2.0],
    [6.0, 0.1, 2.0],
    [6.5, 0.3, 2.0],
];

/// The animal pose.
const ANIMAL: PoseMeta = PoseMeta {
    keypoints: KEYPOINTS,
    skeleton: SKELETON,
    sigmas: SIGMAS,
    score_weights: SCORE_WEIGHTS,
    hflip: HFLIP,
    upright_pose: UPRIGHT_POSE,
    draw_skeleton: SKELETON,
};

/// openpifpaf's `animal` data module (`plugins/animalpose/animal_kp.py`).
pub(super) const SPEC: DatasetSpec = DatasetSpec {
    name: "animal",
    headmeta_dataset: "animal",
    pose: ANIMAL,
    dense_connections: None,
    frame_pairs: false,
    eval_flag_prefix: "animal",
    training: Some(TrainingDefaults {
        module: "animal",
        module_flags: &[training::IMAGE_FLAGS],
        train_annotations: "data-animalpose/annotations/animal_keypoints_20_train.json",
        train_image_dir: "data-animalpose/images/train/",
        val_image_dir: Some("data-animalpose/images/val/"),
        square_edge: 513,
        scale_range: (0.3, 2.0),
        extended_scale_range: (0.2, 2.5),
        bmin: 1.0,
        ..training::COCOKP
    }),
    evaluation: Some(EvaluationDefaults {
        annotations: "data-animalpose/annotations/animal_keypoints_20_val.json",
        image_dir: "data-animalpose/images/val/",
        long_edge: None,
        metric: KeypointMetric::Coco,
    }),
};
