//! Keypoint non-maximum suppression across poses (paper Sec. IV-A "Instance Score and NMS";
//! openpifpaf `utils::NMSKeypoints`).

use super::Pose;
use super::connection::Joint;
use super::occupancy::Occupancy;

/// NMS settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmsConfig {
    /// A keypoint already covered by a better pose keeps this share of its score (1e-5, above
    /// zero so that force-complete poses stay complete).
    pub suppression: f64,
    /// Keypoints at or below this score are removed (0.15; 0 with force-complete).
    pub keypoint_threshold: f64,
    /// Poses whose mean keypoint score is below this are removed (`--instance-threshold`,
    /// 0.15; 0 with force-complete).
    pub instance_threshold: f64,
}

/// openpifpaf's `UniformScore` for NMS ordering: the mean keypoint score, accumulated through
/// a single-precision running sum as the reference does.
pub fn uniform_score(joints: &[Joint]) -> f64 {
    let sum = joints.iter().fold(0.0f64, |acc, j| f64::from(acc as f32) + j.v);
    sum / joints.len() as f64
}

/// Suppresses keypoints covered by a higher-scoring pose, drops weak keypoints and poses, and
/// orders the poses by [`uniform_score`], best first.
pub(super) fn suppress(occupancy: &mut Occupancy, mut poses: Vec<Pose>, config: &NmsConfig) -> Vec<Pose> {
    occupancy.clear();
    sort_by_score(&mut poses);
    let n_occupancy = occupancy.n_fields();
    for pose in &mut poses {
        for (f, joint) in pose.joints.iter_mut().enumerate().take(n_occupancy) {
            if joint.v == 0.0 {
                continue;
            }
            if occupancy.get(f, joint.x, joint.y) {
                joint.v *= config.suppression;
            } else {
                occupancy.set(f, joint.x, joint.y, joint.s);
            }
        }
    }
    for joint in poses.iter_mut().flat_map(|pose| pose.joints.iter_mut()) {
        if joint.v <= config.keypoint_threshold {
            joint.v = 0.0;
        }
    }
    poses.retain(|pose| uniform_score(&pose.joints) >= config.instance_threshold);
    sort_by_score(&mut poses);
    poses
}

/// Best first; equal scores in the order of the reference's unstable sort.
fn sort_by_score(poses: &mut [Pose]) {
    super::introsort::sort_by(poses, |a, b| uniform_score(&a.joints) > uniform_score(&b.joints));
}
