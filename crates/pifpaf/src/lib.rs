//! pifpaf: OpenPifPaf (Kreiss, Bertoni, Alahi, "OpenPifPaf: Composite Fields for Semantic
//! Keypoint Detection and Spatio-Temporal Association") without a deep-learning framework.
//!
//! Data flows one way: image -> [`preprocess`] -> (a network: `pifpaf-nn`, or any runtime) ->
//! [`fields`] (the Composite Intensity and Association Fields) -> [`decoder`] (the greedy
//! frontier decoder of paper Sec. IV-A) or [`tracking`] (Sec. IV-B, with the Temporal CAF) ->
//! [`annotation`] (poses, their JSON and the inverse of the preprocessing) -> [`draw`], [`eval`]
//! (each dataset's metric). The dataset poses live in [`metadata`], the head descriptions every
//! stage is built from in [`headmeta`]; training data in [`dataset`], [`augment`] and
//! [`encoder`], training logs in [`logs`]. Every reader of user files is bounded by the caps of
//! [`limits`]; [`cache`] fetches what the decoder and the networks read next from memory.
//!
//! Fields computed anywhere decode without a network — here the oracle fields of a COCO image
//! from the reference fixtures, which openpifpaf 0.13.11 decodes into one pose:
//!
//! ```
//! use pifpaf::decoder::{CifCaf, CifCafConfig};
//! use pifpaf::headmeta::{PoseHeads, Strides};
//! use pifpaf::metadata::Dataset;
//!
//! let heads = PoseHeads::new(Dataset::COCOKP, Strides::new(8, 1)?, false)?;
//! let decoder = CifCaf::new(&heads.cif, &[&heads.caf], CifCafConfig::default())?;
//! let path = "../../../shared/reference/fixtures/decoder/val-clean/109313/fields.npz";
//! let fields = pifpaf::fields::read_npz(path.as_ref(), &["cif", "caf"])?;
//! let poses = decoder.decode(fields[0].view(), &[fields[1].view()])?;
//! assert_eq!(poses.len(), 1);
//! println!("{}", serde_json::to_string(&poses[0].to_json())?);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Features
//!
//! All on by default; a program that wants only the decoder, the tracker and the fields turns
//! them off (`default-features = false`) and compiles no C code:
//! - `jpeg`: JPEG images through libjpeg-turbo, pixel-equal to Pillow ([`jpeg`]); without it
//!   PNG images still read and a JPEG is refused with the file named.
//! - `eval`: the datasets' metrics ([`eval`], COCO AP through `hotcoco`).
//! - `convert`: the Animal-Pose and ApolloCar3D conversions (`dataset::convert`).
#![warn(missing_docs)]

pub mod annotation;
pub mod atomic;
pub mod augment;
pub mod cache;
pub mod checkpoint;
pub mod dataset;
pub mod decoder;
pub mod draw;
pub mod encoder;
mod error;
#[cfg(feature = "eval")]
pub mod eval;
pub mod fields;
pub mod headmeta;
pub mod jpeg;
pub mod limits;
pub mod logs;
pub mod metadata;
mod numpy;
pub mod posetrack;
pub mod preprocess;
pub mod tracking;
pub mod video;

pub use error::{Error, Result};
/// The image crate, whose `RgbImage` the preprocessing and drawing take.
pub use image;
