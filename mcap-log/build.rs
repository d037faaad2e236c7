//! Records the git revision of the build (`SPOOLBENCH_GIT_REVISION`) for the run log's metadata;
//! "unknown" when the source is not a git checkout or git is missing.

use std::path::Path;
use std::process::Command;

fn main() {
    let revision = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|out| out.status.success())
        .and_then(|out| String::from_utf8(out.stdout).ok())
        .map(|s| s.trim().to_owned())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".to_owned());
    println!("cargo:rustc-env=SPOOLBENCH_GIT_REVISION={revision}");

    // Rebuild when HEAD moves: HEAD itself (branch switch) and the ref it points to (commit).
    let git_dir = Command::new("git")
        .args(["rev-parse", "--absolute-git-dir"])
        .output()
        .ok()
        .filter(|out| out.status.success())
        .and_then(|out| String::from_utf8(out.stdout).ok())
        .map(|s| s.trim().to_owned());
    if let Some(git_dir) = git_dir {
        let git_dir = Path::new(&git_dir);
        println!("cargo:rerun-if-changed={}", git_dir.join("HEAD").display());
        // A path that does not exist would make cargo rerun this script on every build, and in
        // a linked worktree the branch's ref and packed-refs live in the common git directory:
        // git says where (`--git-path`).
        let git_path = |name: &str| {
            Command::new("git")
                .args(["rev-parse", "--git-path", name])
                .output()
                .ok()
                .filter(|out| out.status.success())
                .and_then(|out| String::from_utf8(out.stdout).ok())
                .map(|s| std::path::absolute(s.trim()))
                .and_then(Result::ok)
                .filter(|p| p.exists())
        };
        if let Ok(head) = std::fs::read_to_string(git_dir.join("HEAD")) {
            if let Some(reference) = head.trim().strip_prefix("ref: ") {
                if let Some(p) = git_path(reference) {
                    println!("cargo:rerun-if-changed={}", p.display());
                }
            }
        }
        if let Some(p) = git_path("packed-refs") {
            println!("cargo:rerun-if-changed={}", p.display());
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
