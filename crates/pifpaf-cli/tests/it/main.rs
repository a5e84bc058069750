//! The integration tests of `pifpaf-cli`, in one binary: one link instead of one per file keeps a
//! clean build small and fast (see the profile notes in the workspace's Cargo.toml).

mod cli;
mod common;
mod convert_datasets;
mod download;
mod encode;
mod evaluate;
mod predict;
mod serve;
mod train;
mod video;
#[cfg(feature = "vulkan")]
mod vulkan;
