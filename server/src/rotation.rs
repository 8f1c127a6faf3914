//! Old files kept beside a new one: `x` becomes `x.1`, `x.1` becomes `x.2`, and so on, the oldest of
//! [`KEEP`] going. The telemetry log rotates so at its cap; it and the MCAP recording shift a file
//! already there when the server starts the same way, so a restart never truncates what the last
//! run wrote.

use std::path::{Path, PathBuf};

/// Old files kept beside the current one.
pub const KEEP: usize = 3;

/// `x` → `x.1` → … → `x.KEEP` (the oldest dropped).
pub fn shift_old(path: &Path) {
    let name = |k: usize| PathBuf::from(format!("{}.{k}", path.display()));
    for k in (1..KEEP).rev() {
        let _ = std::fs::rename(name(k), name(k + 1));
    }
    let _ = std::fs::rename(path, name(1));
}

/// Shifts the file at `path` if there is one with something in it.
pub fn keep_existing(path: &Path) {
    if std::fs::metadata(path).is_ok_and(|m| m.len() > 0) {
        shift_old(path);
    }
}
