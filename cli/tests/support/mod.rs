//! What the cli tests that start benches share: a scratch directory per test and the release
//! build of the bench's processes.

use std::path::{Path, PathBuf};

/// A fresh, empty directory for test `name` of this process.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spoolbench-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The release binaries (built by the first test that asks; `SPOOLBENCH_TEST_BIN_DIR` points
/// at another build).
#[allow(dead_code)] // not every test file starts a bench
pub fn bin_dir() -> &'static Path {
    daemon::launch::test_release_bins()
}
