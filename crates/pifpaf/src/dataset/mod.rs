//! Training and evaluation data: the COCO keypoint annotation format ([`coco`]), PoseTrack 2018
//! frame pairs ([`posetrack`]), the batches of encoded training samples ([`training`]) and
//! the alternation of several datasets' batches ([`multi`]).

pub mod coco;
pub mod multi;
pub mod posetrack;
pub mod training;
