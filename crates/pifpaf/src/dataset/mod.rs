//! Training and evaluation data: the COCO keypoint annotation format ([`coco`]), PoseTrack 2018
//! frame pairs ([`posetrack`]) and the batches of encoded training samples ([`training`]).

pub mod coco;
pub mod posetrack;
pub mod training;
