//! Helpers shared by the integration tests of the `pifpaf` binary.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `../shared` beside the checkout.
pub fn shared() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared")
}

/// The tiny checkpoints of `reference/tiny_checkpoints.py`.
pub fn tiny() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/fixtures/tiny")
}

/// Runs the binary.
pub fn pifpaf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pifpaf")).args(args).output().unwrap()
}

/// A fresh, empty directory for this test process.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pifpaf-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
