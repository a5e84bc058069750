//! The integration tests of `pifpaf-nn`, in one binary: one link instead of one per file keeps a
//! clean build small and fast (see the profile notes in the workspace's Cargo.toml).
//!
//! The networks, losses and trainings run on [`device`]: the CPU, or the device that
//! `PIFPAF_TEST_DEVICE` names (`PIFPAF_TEST_DEVICE=vulkan cargo test -p pifpaf-nn --features
//! vulkan`: the same tests on burn's Vulkan kernels, as `.ci/run` does on lavapipe).

mod converted;
mod evaluator;
mod hostile;
mod loss_parity;
mod network_parity;
mod training;
mod training_run;

use pifpaf_nn::{Device, DeviceName};

/// The device of `PIFPAF_TEST_DEVICE` (a `--device` name), the CPU when it is unset.
pub fn device() -> Device {
    let name = std::env::var("PIFPAF_TEST_DEVICE").unwrap_or_else(|_| "cpu".into());
    let name: DeviceName = name.parse().unwrap_or_else(|e| panic!("PIFPAF_TEST_DEVICE: {e}"));
    name.device().unwrap_or_else(|e| panic!("PIFPAF_TEST_DEVICE: {e}"))
}
