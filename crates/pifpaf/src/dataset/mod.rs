//! Training and evaluation data: the COCO keypoint annotation format ([`coco`]), PoseTrack 2018
//! frame pairs ([`posetrack`]), the batches of encoded training samples ([`training`]) and
//! the alternation of several datasets' batches ([`multi`]); the conversions of raw
//! Animal-Pose and ApolloCar3D downloads into COCO keypoint files ([`convert`]).

pub mod coco;
#[cfg(feature = "convert")]
pub mod convert;
pub mod multi;
pub mod posetrack;
pub mod training;
