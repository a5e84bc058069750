//! Training and evaluation data: the COCO keypoint annotation format ([`coco`]) and the
//! batches of encoded training samples ([`training`]).

pub mod coco;
pub mod training;
