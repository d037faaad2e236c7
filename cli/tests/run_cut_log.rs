//! A run whose daemon dies: `spoolbench run` says that the daemon exited, with its exit status
//! and its log, and the cut MCAP it leaves reads as the README says: `spoolbench report` (exit
//! 0, INCOMPLETE, the flushed cycles) and python mcap's `StreamReader`
//! (`scripts/read_cut_mcap.py`), while python mcap's
//! default seeking reader (`make_reader`) fails on it.
//!
//! The processes are the release build (done by the test); python3 with `mcap` (`pip install
//! mcap`, as scripts/test.sh does) is needed for the python half, which is skipped, saying so,
//! without it.

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bin_dir() -> PathBuf {
    match std::env::var_os("SPOOLBENCH_TEST_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => {
            let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
            daemon::launch::build_release_bins(root).unwrap()
        }
    }
}

/// The daemon among the children of `pid`.
fn daemon_of(pid: u32) -> Option<u32> {
    daemon::launch::children(pid).into_iter().find(|c| {
        std::fs::read_to_string(format!("/proc/{c}/comm"))
            .is_ok_and(|n| "spoolbench-daemon".starts_with(n.trim()))
    })
}

const SEEKING_PY: &str = r#"
import sys
from mcap.reader import make_reader
n = sum(1 for _ in make_reader(open(sys.argv[1], "rb")).iter_messages())
print(n)
"#;

#[test]
fn a_killed_daemon_is_reported_and_its_cut_log_reads() {
    let bins = bin_dir();
    let dir = std::env::temp_dir().join(format!("spoolbench-cut-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut run = Command::new(bins.join("spoolbench"))
        .current_dir(&dir)
        .args([
            "run",
            "--case",
            "3",
            "--controller",
            "C1-pred",
            "--rate",
            "500",
        ])
        .args(["--duration", "30", "--name", "cut"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mcap = dir.join("runs/cut.mcap");
    // let the daemon flush a few chunks (every 500 ms) before it is killed
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::fs::metadata(&mcap).map_or(0, |m| m.len()) < 200_000 {
        assert!(
            Instant::now() < deadline,
            "no run log grew at {}",
            mcap.display()
        );
        assert!(
            run.try_wait().unwrap().is_none(),
            "spoolbench run ended early"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let daemon = daemon_of(run.id()).expect("the run's daemon");
    daemon::launch::signal_pid(daemon, libc::SIGKILL);
    let status = run.wait().unwrap();
    let mut stderr = String::new();
    run.stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert_eq!(status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("daemon exited (killed by signal 9)") && stderr.contains("-daemon.log"),
        "spoolbench run should say the daemon died, with its log: {stderr}"
    );
    assert!(!stderr.contains("Connection refused"), "{stderr}");

    // spoolbench report reads the cut file: exit 0, INCOMPLETE, the cycles flushed
    let out = Command::new(bins.join("spoolbench"))
        .arg("report")
        .arg(&mcap)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("INCOMPLETE"), "{text}");
    let file = mcap_log::read_run(&mcap).unwrap();
    assert!(
        !file.is_complete() && file.cycles.len() > 100,
        "{} cycles",
        file.cycles.len()
    );

    // python mcap: the stream reader gets the flushed messages, the seeking reader fails
    let py = |script: &str| {
        Command::new("python3")
            .args(["-c", script])
            .arg(&mcap)
            .output()
    };
    match py("import mcap.stream_reader") {
        Ok(o) if o.status.success() => {
            // the README's reader of a cut log
            let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/read_cut_mcap.py");
            let o = Command::new("python3")
                .arg(script)
                .arg(&mcap)
                .output()
                .unwrap();
            let out = String::from_utf8_lossy(&o.stdout);
            assert!(o.status.success() && out.contains("INCOMPLETE"), "{out}");
            let n: usize = out
                .lines()
                .find_map(|l| l.strip_prefix("/control "))
                .and_then(|n| n.parse().ok())
                .unwrap_or(0);
            assert!(
                n > 100 && n as u64 <= file.cycles.len() as u64 + 1,
                "StreamReader read {n} /control messages, the log has {} cycles: {}",
                file.cycles.len(),
                String::from_utf8_lossy(&o.stderr)
            );
            let o = py(SEEKING_PY).unwrap();
            assert!(
                !o.status.success(),
                "make_reader now reads a cut file: the README's note on it is out of date"
            );
        }
        _ => println!("NOTE: python half skipped: python3 with mcap missing (pip install mcap)"),
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
