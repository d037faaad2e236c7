//! The rule "no source file over 600 lines unless the README says why", checked: every `.rs`
//! file of the workspace longer than that is named in the README's "Long files" section, and
//! every file named there is still that long (so the list cannot go stale).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

const MAX_LINES: usize = 600;
const SECTION: &str = "### Long files";

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is inside the workspace")
        .to_owned()
}

/// Every `.rs` file under `dir`, as a path relative to `root` with `/` separators; build
/// output, dependencies and VCS data skipped.
fn rust_files(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
    let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    for entry in entries {
        let entry = entry.unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        let path = entry.path();
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if path.is_dir() {
            if !matches!(
                name.as_ref(),
                "target" | "node_modules" | ".git" | "corpus" | "artifacts"
            ) {
                rust_files(root, &path, out);
            }
        } else if name.ends_with(".rs") {
            out.push(path.strip_prefix(root).expect("under the root").to_owned());
        }
    }
}

/// The backticked `*.rs` paths of the README's section.
fn listed(readme: &str) -> BTreeSet<String> {
    let start = readme
        .find(SECTION)
        .unwrap_or_else(|| panic!("README.md has no '{SECTION}' section"));
    let body = &readme[start + SECTION.len()..];
    let body = &body[..body.find("\n#").unwrap_or(body.len())];
    body.split('`')
        .skip(1)
        .step_by(2)
        .filter(|s| s.ends_with(".rs"))
        .map(str::to_owned)
        .collect()
}

#[test]
fn every_file_over_the_limit_is_named_in_the_readme_and_no_other() {
    let root = workspace_root();
    let mut files = Vec::new();
    rust_files(&root, &root, &mut files);
    assert!(
        files.len() > 50,
        "only {} .rs files found under {}",
        files.len(),
        root.display()
    );
    let long: BTreeSet<String> = files
        .iter()
        .filter_map(|p| {
            let text = std::fs::read_to_string(root.join(p)).ok()?;
            (text.lines().count() > MAX_LINES).then(|| p.to_string_lossy().replace('\\', "/"))
        })
        .collect();
    let readme = std::fs::read_to_string(root.join("README.md")).expect("README.md");
    let named = listed(&readme);
    let unexplained: Vec<_> = long.difference(&named).collect();
    let stale: Vec<_> = named.difference(&long).collect();
    assert!(
        unexplained.is_empty() && stale.is_empty(),
        "over {MAX_LINES} lines but not in README.md's '{SECTION}': {unexplained:?}; \
         named there but not (or no longer) over {MAX_LINES} lines: {stale:?}"
    );
}
