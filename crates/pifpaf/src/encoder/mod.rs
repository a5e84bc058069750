//! Training targets from ground-truth annotations, as openpifpaf 0.13.11's encoders make them:
//! the annotations in field coordinates ([`rescaler`]) and the CIF targets ([`cif`]).

pub mod cif;
pub mod rescaler;

pub use cif::CifEncoder;
pub use rescaler::{AnnRescaler, GroundTruth, Suppression};
