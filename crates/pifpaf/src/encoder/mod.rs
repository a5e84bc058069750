//! Training targets from ground-truth annotations, as openpifpaf 0.13.11's encoders make them:
//! the annotations in field coordinates ([`rescaler`]), the CIF targets ([`cif`]) and the CAF
//! targets ([`caf`]).

pub mod caf;
pub mod cif;
pub mod rescaler;

pub use caf::{CafEncoder, SparseSkeleton};
pub use cif::CifEncoder;
pub use rescaler::{AnnRescaler, GroundTruth, Suppression};
