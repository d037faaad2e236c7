//! `spoolbench replay` and `sim --timing-from` on logs that cannot be replayed: an old bench log
//! (kept in `dashboards/testdata/`, written before replay was logged) and a file that is no run
//! log get a clear error naming what is missing, exit status 2.

use std::path::PathBuf;
use std::process::Command;

fn kept_old_log() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../dashboards/testdata/bench-run-case3-C1pred.mcap")
}

fn spoolbench(args: &[&str], file: &std::path::Path) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .args(args)
        .arg(file)
        .output()
        .expect("run spoolbench");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn an_old_log_names_what_replay_needs() {
    for args in [&["replay"][..], &["sim", "--timing-from"][..]] {
        let (code, err) = spoolbench(args, &kept_old_log());
        assert_eq!(code, Some(2), "{args:?}: {err}");
        // the design it has lacks what the core was built from
        assert!(err.contains("spoolbench.controller"), "{args:?}: {err}");
        assert!(err.contains("has no"), "{args:?}: {err}");
    }
}

#[test]
fn the_report_of_an_old_log_says_it_cannot_tell() {
    let out = Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .arg("report")
        .arg(kept_old_log())
        .output()
        .expect("run spoolbench");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("controller behaviour reproduced from the log: cannot tell"),
        "{text}"
    );
}

#[test]
fn a_file_that_is_no_run_log_is_an_error() {
    let path = std::env::temp_dir().join(format!("not-a-run-{}.mcap", std::process::id()));
    std::fs::write(&path, b"not an mcap file").unwrap();
    let (code, err) = spoolbench(&["replay"], &path);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("not an MCAP file"), "{err}");
    let _ = std::fs::remove_file(&path);
}
