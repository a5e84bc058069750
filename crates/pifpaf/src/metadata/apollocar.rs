//! ApolloCar3D car keypoints (openpifpaf `plugins/apollocar3d/constants.py`), with 24 or 66
//! keypoints. openpifpaf's `apollo` data module builds both (66 by default, 24 with
//! `--apollo-use-24-kps`) and its head metas carry the dataset name `apollo` for either.
//!
//! `get_constants` overwrites the third column of both car poses with 2.0 before the data module
//! sees them: the head metas' poses are 2D, their depth (`CAR_POSE_*[:, 2]`) is not kept here.

use super::{
    Connection, DatasetSpec, EvaluationDefaults, KeypointMetric, PoseMeta, Rotations, TrainingDefaults, training,
};

/// `CAR_KEYPOINTS_24`.
const KEYPOINTS_24: &[&str] = &[
    "front_up_right",
    "front_up_left",
    "front_light_right",
    "front_light_left",
    "front_low_right",
    "front_low_left",
    "central_up_left",
    "front_wheel_left",
    "rear_wheel_left",
    "rear_corner_left",
    "rear_up_left",
    "rear_up_right",
    "rear_light_left",
    "rear_light_right",
    "rear_low_left",
    "rear_low_right",
    "central_up_right",
    "rear_corner_right",
    "rear_wheel_right",
    "front_wheel_right",
    "rear_plate_left",
    "rear_plate_right",
    "mirror_edge_left",
    "mirror_edge_right",
];

/// `CAR_SKELETON_24`, 0-based: the 66-keypoint `SKELETON_ORIG` (49 connections) mapped through
/// `KPS_MAPPING`; the CAF head's and the drawn skeleton.
const SKELETON_24: &[Connection] = &[
    (0, 16),
    (0, 1),
    (0, 2),
    (1, 3),
    (1, 6),
    (2, 3),
    (2, 4),
    (3, 5),
    (4, 5),
    (5, 7),
    (7, 8),
    (6, 9),
    (8, 9),
    (9, 12),
    (17, 13),
    (22, 6),
    (22, 7),
    (22, 8),
    (7, 3),
    (22, 3),
    (22, 1),
    (10, 11),
    (10, 12),
    (10, 6),
    (12, 13),
    (12, 14),
    (11, 13),
    (11, 16),
    (13, 15),
    (14, 15),
    (20, 21),
    (20, 12),
    (20, 14),
    (20, 8),
    (21, 15),
    (21, 13),
    (21, 18),
    (15, 18),
    (14, 8),
    (17, 18),
    (17, 16),
    (18, 19),
    (19, 4),
    (16, 23),
    (23, 18),
    (23, 0),
    (19, 2),
    (23, 2),
    (23, 19),
];

/// `HFLIP_24`: every keypoint has a mirror partner.
const HFLIP_24: &[(&str, &str)] = &[
    ("front_up_right", "front_up_left"),
    ("front_light_right", "front_light_left"),
    ("front_low_right", "front_low_left"),
    ("central_up_left", "central_up_right"),
    ("front_wheel_left", "front_wheel_right"),
    ("rear_wheel_left", "rear_wheel_right"),
    ("rear_corner_left", "rear_corner_right"),
    ("rear_up_left", "rear_up_right"),
    ("rear_light_left", "rear_light_right"),
    ("rear_low_left", "rear_low_right"),
    ("front_up_left", "front_up_right"),
    ("front_light_left", "front_light_right"),
    ("front_low_left", "front_low_right"),
    ("central_up_right", "central_up_left"),
    ("front_wheel_right", "front_wheel_left"),
    ("rear_wheel_right", "rear_wheel_left"),
    ("rear_corner_right", "rear_corner_left"),
    ("rear_up_right", "rear_up_left"),
    ("rear_light_right", "rear_light_left"),
    ("rear_low_right", "rear_low_left"),
    ("rear_plate_left", "rear_plate_right"),
    ("rear_plate_right", "rear_plate_left"),
    ("mirror_edge_left", "mirror_edge_right"),
    ("mirror_edge_right", "mirror_edge_left"),
];

/// `CAR_POSE_24` as the head metas hold it (x, y; third column 2.0).
const POSE_24: &[[f32; 3]] = &[
    [-2.9, 4.0, 2.0],
    [2.9, 4.0, 2.0],
    [-2.0, 2.0, 2.0],
    [2.0, 2.0, 2.0],
    [-2.5, 0.0, 2.0],
    [2.5, 0.0, 2.0],
    [2.6, 4.2, 2.0],
    [3.2, 0.2, 2.0],
    [3.0, 0.3, 2.0],
    [3.1, 2.1, 2.0],
    [2.4, 4.3, 2.0],
    [-2.4, 4.3, 2.0],
    [2.5, 2.2, 2.0],
    [-2.5, 2.2, 2.0],
    [2.1, 0.1, 2.0],
    [-2.1, 0.1, 2.0],
    [-2.6, 4.2, 2.0],
    [-3.1, 2.1, 2.0],
    [-3.0, 0.3, 2.0],
    [-3.2, 0.2, 2.0],
    [1.0, 1.3, 2.0],
    [-1.0, 1.3, 2.0],
    [2.8, 3.0, 2.0],
    [-2.8, 3.0, 2.0],
];

/// The 24-keypoint car: sigmas 0.05 throughout (`CAR_SIGMAS_24`); `CAR_SCORE_WEIGHTS_24`
/// weighs the sorted confidences in quarters 10, 3, 1 and 0.1.
const CAR_24: PoseMeta = PoseMeta {
    keypoints: KEYPOINTS_24,
    skeleton: SKELETON_24,
    sigmas: &[0.05; 24],
    score_weights: &[
        10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1,
        0.1, 0.1, 0.1,
    ],
    hflip: HFLIP_24,
    upright_pose: POSE_24,
    draw_skeleton: SKELETON_24,
};

/// `CAR_KEYPOINTS_66`, in pairs (the spelling, `Left_c_rear_bumper` included, is openpifpaf's).
#[rustfmt::skip]
const KEYPOINTS_66: &[&str] = &[
    "top_left_c_left_front_car_light", "bottom_left_c_left_front_car_light",
    "top_right_c_left_front_car_light", "bottom_right_c_left_front_car_light",
    "top_right_c_left_front_fog_light", "bottom_right_c_left_front_fog_light",
    "front_section_left_front_wheel", "center_left_front_wheel",
    "top_right_c_front_glass", "top_left_c_left_front_door",
    "bottom_left_c_left_front_door", "top_right_c_left_front_door",
    "middle_c_left_front_door", "front_c_car_handle_left_front_door",
    "rear_c_car_handle_left_front_door", "bottom_right_c_left_front_door",
    "top_right_c_left_rear_door", "front_c_car_handle_left_rear_door",
    "rear_c_car_handle_left_rear_door", "bottom_right_c_left_rear_door",
    "center_left_rear_wheel", "rear_section_left_rear_wheel",
    "top_left_c_left_rear_car_light", "bottom_left_c_left_rear_car_light",
    "top_left_c_rear_glass", "top_right_c_left_rear_car_light",
    "bottom_right_c_left_rear_car_light", "bottom_left_c_trunk",
    "Left_c_rear_bumper", "Right_c_rear_bumper",
    "bottom_right_c_trunk", "bottom_left_c_right_rear_car_light",
    "top_left_c_right_rear_car_light", "top_right_c_rear_glass",
    "bottom_right_c_right_rear_car_light", "top_right_c_right_rear_car_light",
    "rear_section_right_rear_wheel", "center_right_rear_wheel",
    "bottom_left_c_right_rear_car_door", "rear_c_car_handle_right_rear_car_door",
    "front_c_car_handle_right_rear_car_door", "top_left_c_right_rear_car_door",
    "bottom_left_c_right_front_car_door", "rear_c_car_handle_right_front_car_door",
    "front_c_car_handle_right_front_car_door", "middle_c_right_front_car_door",
    "top_left_c_right_front_car_door", "bottom_right_c_right_front_car_door",
    "top_right_c_right_front_car_door", "top_left_c_front_glass",
    "center_right_front_wheel", "front_section_right_front_wheel",
    "bottom_left_c_right_fog_light", "top_left_c_right_fog_light",
    "bottom_left_c_right_front_car_light", "top_left_c_right_front_car_light",
    "bottom_right_c_right_front_car_light", "top_right_c_right_front_car_light",
    "top_right_c_front_lplate", "top_left_c_front_lplate",
    "bottom_right_c_front_lplate", "bottom_left_c_front_lplate",
    "top_left_c_rear_lplate", "top_right_c_rear_lplate",
    "bottom_right_c_rear_lplate", "bottom_left_c_rear_lplate",
];

/// `CAR_SKELETON_66`, 0-based, 108 connections: `SKELETON_LEFT` (49), its mirror image through
/// the flip pairs (49), then `SKELETON_CONNECT` (10) across the car; the CAF head's and the
/// drawn skeleton.
#[rustfmt::skip]
const SKELETON_66: &[Connection] = &[
    // left side
    (59, 61), (59, 1), (61, 5), (0, 1), (0, 2), (2, 3), (3, 1),
    (3, 4), (4, 5), (5, 6), (6, 7), (4, 7), (2, 9), (9, 8),
    (8, 11), (7, 10), (6, 10), (9, 10), (11, 12), (11, 24), (9, 12),
    (10, 15), (12, 15), (9, 13), (13, 14), (14, 12), (14, 15), (24, 16),
    (12, 16), (12, 17), (17, 18), (18, 16), (15, 19), (19, 20), (19, 18),
    (20, 21), (16, 21), (16, 22), (21, 28), (22, 23), (23, 28), (22, 25),
    (25, 26), (23, 26), (26, 27), (25, 62), (27, 65), (62, 65), (28, 65),
    // right side
    (58, 60), (58, 56), (60, 52), (57, 56), (57, 55), (55, 54), (54, 56),
    (54, 53), (53, 52), (52, 51), (51, 50), (53, 50), (55, 48), (48, 49),
    (49, 46), (50, 47), (51, 47), (48, 47), (46, 45), (46, 33), (48, 45),
    (47, 42), (45, 42), (48, 44), (44, 43), (43, 45), (43, 42), (33, 41),
    (45, 41), (45, 40), (40, 39), (39, 41), (42, 38), (38, 37), (38, 39),
    (37, 36), (41, 36), (41, 35), (36, 29), (35, 34), (34, 29), (35, 32),
    (32, 31), (34, 31), (31, 30), (32, 63), (30, 64), (63, 64), (29, 64),
    // across
    (28, 29), (62, 63), (65, 64), (24, 33), (46, 11),
    (48, 9), (59, 58), (60, 61), (0, 57), (49, 8),
];

/// `HFLIP_66`, built in openpifpaf from `HFLIP_ids`: every keypoint has a mirror partner.
#[rustfmt::skip]
const HFLIP_66: &[(&str, &str)] = &[
    ("top_left_c_left_front_car_light", "top_right_c_right_front_car_light"),
    ("top_right_c_right_front_car_light", "top_left_c_left_front_car_light"),
    ("bottom_left_c_left_front_car_light", "bottom_right_c_right_front_car_light"),
    ("bottom_right_c_right_front_car_light", "bottom_left_c_left_front_car_light"),
    ("top_right_c_left_front_car_light", "top_left_c_right_front_car_light"),
    ("top_left_c_right_front_car_light", "top_right_c_left_front_car_light"),
    ("bottom_right_c_left_front_car_light", "bottom_left_c_right_front_car_light"),
    ("bottom_left_c_right_front_car_light", "bottom_right_c_left_front_car_light"),
    ("top_right_c_left_front_fog_light", "top_left_c_right_fog_light"),
    ("top_left_c_right_fog_light", "top_right_c_left_front_fog_light"),
    ("bottom_right_c_left_front_fog_light", "bottom_left_c_right_fog_light"),
    ("bottom_left_c_right_fog_light", "bottom_right_c_left_front_fog_light"),
    ("front_section_left_front_wheel", "front_section_right_front_wheel"),
    ("front_section_right_front_wheel", "front_section_left_front_wheel"),
    ("center_left_front_wheel", "center_right_front_wheel"),
    ("center_right_front_wheel", "center_left_front_wheel"),
    ("top_right_c_front_glass", "top_left_c_front_glass"),
    ("top_left_c_front_glass", "top_right_c_front_glass"),
    ("top_left_c_left_front_door", "top_right_c_right_front_car_door"),
    ("top_right_c_right_front_car_door", "top_left_c_left_front_door"),
    ("bottom_left_c_left_front_door", "bottom_right_c_right_front_car_door"),
    ("bottom_right_c_right_front_car_door", "bottom_left_c_left_front_door"),
    ("top_right_c_left_front_door", "top_left_c_right_front_car_door"),
    ("top_left_c_right_front_car_door", "top_right_c_left_front_door"),
    ("middle_c_left_front_door", "middle_c_right_front_car_door"),
    ("middle_c_right_front_car_door", "middle_c_left_front_door"),
    ("front_c_car_handle_left_front_door", "front_c_car_handle_right_front_car_door"),
    ("front_c_car_handle_right_front_car_door", "front_c_car_handle_left_front_door"),
    ("rear_c_car_handle_left_front_door", "rear_c_car_handle_right_front_car_door"),
    ("rear_c_car_handle_right_front_car_door", "rear_c_car_handle_left_front_door"),
    ("bottom_right_c_left_front_door", "bottom_left_c_right_front_car_door"),
    ("bottom_left_c_right_front_car_door", "bottom_right_c_left_front_door"),
    ("top_right_c_left_rear_door", "top_left_c_right_rear_car_door"),
    ("top_left_c_right_rear_car_door", "top_right_c_left_rear_door"),
    ("front_c_car_handle_left_rear_door", "front_c_car_handle_right_rear_car_door"),
    ("front_c_car_handle_right_rear_car_door", "front_c_car_handle_left_rear_door"),
    ("rear_c_car_handle_left_rear_door", "rear_c_car_handle_right_rear_car_door"),
    ("rear_c_car_handle_right_rear_car_door", "rear_c_car_handle_left_rear_door"),
    ("bottom_right_c_left_rear_door", "bottom_left_c_right_rear_car_door"),
    ("bottom_left_c_right_rear_car_door", "bottom_right_c_left_rear_door"),
    ("center_left_rear_wheel", "center_right_rear_wheel"),
    ("center_right_rear_wheel", "center_left_rear_wheel"),
    ("rear_section_left_rear_wheel", "rear_section_right_rear_wheel"),
    ("rear_section_right_rear_wheel", "rear_section_left_rear_wheel"),
    ("top_left_c_left_rear_car_light", "top_right_c_right_rear_car_light"),
    ("top_right_c_right_rear_car_light", "top_left_c_left_rear_car_light"),
    ("bottom_left_c_left_rear_car_light", "bottom_right_c_right_rear_car_light"),
    ("bottom_right_c_right_rear_car_light", "bottom_left_c_left_rear_car_light"),
    ("top_left_c_rear_glass", "top_right_c_rear_glass"),
    ("top_right_c_rear_glass", "top_left_c_rear_glass"),
    ("top_right_c_left_rear_car_light", "top_left_c_right_rear_car_light"),
    ("top_left_c_right_rear_car_light", "top_right_c_left_rear_car_light"),
    ("bottom_right_c_left_rear_car_light", "bottom_left_c_right_rear_car_light"),
    ("bottom_left_c_right_rear_car_light", "bottom_right_c_left_rear_car_light"),
    ("bottom_left_c_trunk", "bottom_right_c_trunk"),
    ("bottom_right_c_trunk", "bottom_left_c_trunk"),
    ("Left_c_rear_bumper", "Right_c_rear_bumper"),
    ("Right_c_rear_bumper", "Left_c_rear_bumper"),
    ("top_left_c_front_lplate", "top_right_c_front_lplate"),
    ("top_right_c_front_lplate", "top_left_c_front_lplate"),
    ("bottom_left_c_front_lplate", "bottom_right_c_front_lplate"),
    ("bottom_right_c_front_lplate", "bottom_left_c_front_lplate"),
    ("top_left_c_rear_lplate", "top_right_c_rear_lplate"),
    ("top_right_c_rear_lplate", "top_left_c_rear_lplate"),
    ("bottom_left_c_rear_lplate", "bottom_right_c_rear_lplate"),
    ("bottom_right_c_rear_lplate", "bottom_left_c_rear_lplate"),
];

/// `CAR_POSE_66` as the head metas hold it: `CAR_POSE_HALF` completed by mirroring x through the
/// flip pairs; third column 2.0. Two keypoints per row.
#[rustfmt::skip]
const POSE_66: &[[f32; 3]] = &[
    [-0.8, 0.0, 2.0], [-0.8, -0.2, 2.0],
    [-1.0, 0.0, 2.0], [-1.0, -0.2, 2.0],
    [-1.0, -0.4, 2.0], [-1.0, -0.6, 2.0],
    [-1.0, -0.75, 2.0], [-1.0, -0.65, 2.0],
    [-0.9, 0.5, 2.0], [-1.0, 0.1, 2.0],
    [-1.0, -0.75, 2.0], [-0.9, 0.5, 2.0],
    [-1.0, 0.1, 2.0], [-1.0, 0.0, 2.0],
    [-1.0, 0.0, 2.0], [-1.0, -0.75, 2.0],
    [-1.0, 0.1, 2.0], [-1.0, 0.0, 2.0],
    [-1.0, 0.0, 2.0], [-1.0, -0.75, 2.0],
    [-1.0, -0.65, 2.0], [-1.0, -0.75, 2.0],
    [-1.0, 0.0, 2.0], [-1.0, -0.2, 2.0],
    [-0.9, 0.4, 2.0], [-0.8, 0.0, 2.0],
    [-0.8, -0.2, 2.0], [-0.7, -0.3, 2.0],
    [-0.9, -0.75, 2.0], [0.9, -0.75, 2.0],
    [0.7, -0.3, 2.0], [0.8, -0.2, 2.0],
    [0.8, 0.0, 2.0], [0.9, 0.4, 2.0],
    [1.0, -0.2, 2.0], [1.0, 0.0, 2.0],
    [1.0, -0.75, 2.0], [1.0, -0.65, 2.0],
    [1.0, -0.75, 2.0], [1.0, 0.0, 2.0],
    [1.0, 0.0, 2.0], [1.0, 0.1, 2.0],
    [1.0, -0.75, 2.0], [1.0, 0.0, 2.0],
    [1.0, 0.0, 2.0], [1.0, 0.1, 2.0],
    [0.9, 0.5, 2.0], [1.0, -0.75, 2.0],
    [1.0, 0.1, 2.0], [0.9, 0.5, 2.0],
    [1.0, -0.65, 2.0], [1.0, -0.75, 2.0],
    [1.0, -0.6, 2.0], [1.0, -0.4, 2.0],
    [1.0, -0.2, 2.0], [1.0, 0.0, 2.0],
    [0.8, -0.2, 2.0], [0.8, 0.0, 2.0],
    [0.3, -0.2, 2.0], [-0.3, -0.2, 2.0],
    [0.3, -0.4, 2.0], [-0.3, -0.4, 2.0],
    [-0.3, -0.2, 2.0], [0.3, -0.2, 2.0],
    [0.3, -0.4, 2.0], [-0.3, -0.4, 2.0],
];

/// `CAR_SCORE_WEIGHTS_66`: the sorted confidences in quarters of 16 weigh 10, 3, 1 and 0.1; the
/// two left over weigh 0.1.
#[rustfmt::skip]
const SCORE_WEIGHTS_66: &[f32] = &[
    10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0,
    3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0,
    1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0,
    0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1,
];

/// The 66-keypoint car: sigmas 0.05 throughout (`CAR_SIGMAS_66`).
const CAR_66: PoseMeta = PoseMeta {
    keypoints: KEYPOINTS_66,
    skeleton: SKELETON_66,
    sigmas: &[0.05; 66],
    score_weights: SCORE_WEIGHTS_66,
    hflip: HFLIP_66,
    upright_pose: POSE_66,
    draw_skeleton: SKELETON_66,
};

/// `training_weights_local_centrality`: per-keypoint CIF training weights of the 66-keypoint
/// car, in keypoint order (`--apollo-apply-local-centrality-weights`; openpifpaf refuses them
/// for 24 keypoints). openpifpaf's float64 literals, kept as written.
#[rustfmt::skip]
#[allow(clippy::excessive_precision)]
const LOCAL_CENTRALITY_WEIGHTS_66: &[f32] = &[
    0.890968488270775, 0.716506138617812, 1.05674590410869, 0.764774195768455,
    0.637682585483328, 0.686680807728366, 0.955422595797394, 0.936714585642375,
    1.34823795445326, 1.38308992581967, 1.32689945125819, 1.38838655605483,
    1.18980184904613, 1.02584355494795, 0.90969156732068, 1.24732068576104,
    1.11338768064342, 0.933815217550391, 0.852297518872114, 1.04167641424727,
    1.01668968075247, 1.34625964088011, 0.911796331039028, 0.866206536337413,
    1.55957820407853, 0.730844382675724, 0.651138644197359, 0.758018559633786,
    1.31842501396691, 1.32186116654782, 0.744347016851606, 0.636390683664723,
    0.715244950821949, 1.63122349407032, 0.849835699185461, 0.910488007220499,
    1.44244151650561, 1.14150437331681, 1.19808610191343, 0.960186788642886,
    1.05023623286937, 1.19761709710598, 1.3872216313401, 1.01256700741214,
    1.1167909667759, 1.27893496336199, 1.54475684725655, 1.40343733870633,
    1.45552060866114, 1.47264222155031, 0.970060423999993, 0.944450314768933,
    0.623987071240172, 0.5745237907704, 0.66890646050993, 0.978411632994504,
    0.587396395188292, 0.76307999741129, 0.609793563449648, 0.67983566494545,
    0.685883538168462, 0.753587600664775, 0.770335133588157, 0.764713638033368,
    0.792364155965385, 0.796435233566833,
];

/// ApolloKp's training row with 66 keypoints, its default (`plugins/apollocar3d/apollo_kp.py`).
const TRAINING_66: TrainingDefaults = TrainingDefaults {
    module: "apollo",
    module_flags: &[training::IMAGE_FLAGS, &["apply-local-centrality-weights"]],
    train_annotations: "data-apollocar3d/annotations/apollo_keypoints_66_train.json",
    train_image_dir: "data-apollocar3d/images/train/",
    val_image_dir: Some("data-apollocar3d/images/val/"),
    square_edge: 513,
    scale_range: (0.33, 1.33),
    extended_scale_range: (0.2, 2.0),
    rotations: Rotations { uniform: 0.2, ..Rotations::NONE },
    min_size: Some(32.0),
    bmin: 1.0,
    local_centrality_weights: Some(LOCAL_CENTRALITY_WEIGHTS_66),
    ..training::COCOKP
};

/// openpifpaf's `apollo` data module with 66 keypoints.
pub(super) const SPEC_66: DatasetSpec = DatasetSpec {
    name: "apollo-66",
    headmeta_dataset: "apollo",
    pose: CAR_66,
    dense_connections: None,
    frame_pairs: false,
    eval_flag_prefix: "apollo",
    training: Some(TRAINING_66),
    evaluation: Some(EvaluationDefaults {
        annotations: "data-apollocar3d/annotations/apollo_keypoints_66_val.json",
        image_dir: "data-apollocar3d/images/val/",
        long_edge: None,
        metric: KeypointMetric::Coco,
    }),
};

/// openpifpaf's `apollo` data module with `--apollo-use-24-kps`. That flag changes the
/// constants, not the paths: openpifpaf asks for the 24-keypoint files, here they are the
/// defaults; it has no local centrality weights (openpifpaf raises).
pub(super) const SPEC_24: DatasetSpec = DatasetSpec {
    name: "apollo-24",
    pose: CAR_24,
    training: Some(TrainingDefaults {
        train_annotations: "data-apollocar3d/annotations/apollo_keypoints_24_train.json",
        local_centrality_weights: None,
        ..TRAINING_66
    }),
    evaluation: Some(EvaluationDefaults {
        annotations: "data-apollocar3d/annotations/apollo_keypoints_24_val.json",
        image_dir: "data-apollocar3d/images/val/",
        long_edge: None,
        metric: KeypointMetric::Coco,
    }),
    ..SPEC_66
};
