//! The fuzz workspace's lock file (`fuzz/Cargo.lock`) is current: a dependency added to a crate
//! the fuzz targets build must be locked there too, so CI's fuzz stage resolves nothing anew.

use std::path::Path;
use std::process::Command;

#[test]
fn the_fuzz_lock_file_needs_no_update() {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/Cargo.toml");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
    let out = Command::new(cargo)
        .args(["tree", "--locked", "--prefix", "none", "--manifest-path"])
        .arg(&manifest)
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "fuzz/Cargo.lock is out of date with the workspace (run `cargo tree --manifest-path \
         fuzz/Cargo.toml` and commit fuzz/Cargo.lock):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
