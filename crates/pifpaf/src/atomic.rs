//! Writing files so that a crash or a failed write leaves either the old file or the new one.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// Writes `bytes` to `path` through `<path>.partial` beside it, renamed into place once
/// complete; the partial file is removed when anything fails.
pub fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    let written = std::fs::write(&partial, bytes).and_then(|()| std::fs::rename(&partial, path));
    written.map_err(|e| {
        let _ = std::fs::remove_file(&partial);
        Error::io(path, e)
    })
}
