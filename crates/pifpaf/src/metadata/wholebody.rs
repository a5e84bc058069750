//! COCO-WholeBody (openpifpaf `plugins/wholebody/`): 133 keypoints per person, COCO's 17 body
//! keypoints, then 6 foot, 68 face and 21 per hand, on COCO's images. The published
//! `shufflenetv2k16-wholebody` and `shufflenetv2k30-wholebody` checkpoints predict them.
//!
//! Its evaluation joins the ground truth's `keypoints`, `foot_kpts`, `face_kpts`,
//! `lefthand_kpts` and `righthand_kpts` into 133 keypoints (openpifpaf `WholebodyMetric`,
//! the `keypoints_wholebody` evaluation of xtcocotools), [`KeypointMetric::Wholebody`].

mod constants;

use self::constants::{HFLIP, KEYPOINTS, LOCAL_CENTRALITY_WEIGHTS, SCORE_WEIGHTS, SIGMAS, SKELETON, UPRIGHT_POSE};
use super::{DatasetSpec, EvaluationDefaults, KeypointMetric, PoseMeta, TrainingDefaults, training};

/// openpifpaf's `wholebody` data module (`plugins/wholebody/wholebody.py`): COCO's training
/// recipe with `bmin` 1 and no rotation, its flags spelled `--wholebody-*`.
pub(super) const SPEC: DatasetSpec = DatasetSpec {
    name: "wholebody",
    headmeta_dataset: "wholebody",
    pose: PoseMeta {
        keypoints: KEYPOINTS,
        skeleton: SKELETON,
        sigmas: SIGMAS,
        score_weights: SCORE_WEIGHTS,
        hflip: HFLIP,
        upright_pose: UPRIGHT_POSE,
        draw_skeleton: SKELETON,
    },
    dense_connections: None,
    frame_pairs: false,
    eval_flag_prefix: "wholebody",
    training: Some(TrainingDefaults {
        module: "wholebody",
        module_flags: &[training::IMAGE_FLAGS, &["apply-local-centrality-weights"]],
        train_annotations: "data-mscoco/annotations/person_keypoints_train2017_wholebody_pifpaf_style.json",
        train_image_dir: "data-mscoco/images/train2017/",
        val_image_dir: Some("data-mscoco/images/val2017"),
        rotations: super::Rotations::NONE,
        bmin: 1.0,
        local_centrality_weights: Some(LOCAL_CENTRALITY_WEIGHTS),
        ..training::COCOKP
    }),
    evaluation: Some(EvaluationDefaults {
        annotations: "data-mscoco/annotations/coco_wholebody_val_v1.0.json",
        image_dir: "data-mscoco/images/val2017",
        long_edge: Some(641),
        metric: KeypointMetric::Wholebody,
    }),
};

/// The keys under which a COCO-WholeBody annotation (`coco_wholebody_*_v1.0.json`) keeps its
/// keypoints, with their counts, in the order of the 133 keypoints. openpifpaf's training files
/// (`*_wholebody_pifpaf_style.json`) hold the 133 under `keypoints` instead.
pub const PARTS: [(&str, usize); 5] =
    [("keypoints", 17), ("foot_kpts", 6), ("face_kpts", 68), ("lefthand_kpts", 21), ("righthand_kpts", 21)];

/// Keypoints of a COCO-WholeBody person.
pub const N_KEYPOINTS: usize = 133;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_parts_make_the_133_keypoints() {
        assert_eq!(PARTS.iter().map(|(_, n)| n).sum::<usize>(), N_KEYPOINTS);
        assert_eq!(SPEC.pose.n_keypoints(), N_KEYPOINTS);
        assert_eq!(&SPEC.pose.keypoints[..17], super::super::coco::KEYPOINTS);
    }
}
