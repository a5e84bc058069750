//! The integration tests of `pifpaf-nn`, in one binary: one link instead of one per file keeps a
//! clean build small and fast (see the profile notes in the workspace's Cargo.toml).

mod converted;
mod hostile;
mod loss_parity;
mod network_parity;
mod training;
