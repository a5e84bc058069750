//! pifpaf: OpenPifPaf (Kreiss, Bertoni, Alahi, "OpenPifPaf: Composite Fields for Semantic
//! Keypoint Detection and Spatio-Temporal Association") without a deep-learning framework.
//!
//! Data flows one way: [`fields`] (the network's Composite Intensity and Association Fields) ->
//! [`decoder`] (the greedy frontier decoder of paper Sec. IV-A) -> [`annotation`] (poses, their
//! JSON and the inverse of the preprocessing) -> [`eval`] (COCO keypoint AP). The dataset poses
//! live in [`metadata`], the head descriptions every stage is built from in [`headmeta`].
#![warn(missing_docs)]

pub mod annotation;
pub mod atomic;
pub mod augment;
pub mod checkpoint;
pub mod dataset;
pub mod decoder;
pub mod draw;
pub mod encoder;
mod error;
pub mod eval;
pub mod fields;
pub mod headmeta;
pub mod metadata;
mod numpy;
pub mod preprocess;
pub mod tracking;
pub mod video;

pub use error::{Error, Result};
/// The image crate, whose `RgbImage` the preprocessing and drawing take.
pub use image;
