//! Training and evaluation data: the COCO keypoint annotation format ([`coco`]).

pub mod coco;
