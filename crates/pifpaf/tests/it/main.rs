//! The integration tests of `pifpaf`, in one binary: one link instead of one per file keeps a
//! clean build small and fast (see the profile notes in the workspace's Cargo.toml).

mod apollo_animal_eval;
mod checkpoint;
mod common;
mod crowdpose_eval;
mod decoder_parity;
mod encoder_parity;
mod encoder_roundtrip;
mod fuzz_corpus;
mod metadata_parity;
mod posetrack_eval;
mod preprocess_parity;
mod tcaf_encoder_parity;
mod tracking_parity;
mod video;
