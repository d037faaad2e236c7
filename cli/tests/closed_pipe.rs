//! Every command ends quietly on a closed stdout (`spoolbench sim | head`), as Unix tools do:
//! killed by SIGPIPE, no panic, no "failed printing to stdout". Each command here writes into
//! a real pipe whose reading end is already closed.

use std::io::{BufRead as _, BufReader, Write as _};
use std::net::TcpListener;
use std::os::fd::{FromRawFd as _, OwnedFd};
use std::os::unix::process::ExitStatusExt as _;
use std::path::Path;
use std::process::{Command, Stdio};

/// A pipe whose reading end is closed: every write to the other end fails with EPIPE.
fn closed_pipe() -> OwnedFd {
    let mut fds = [0; 2];
    // SAFETY: pipe fills two fresh descriptors, which we own from here on.
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
    let (read, write) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
    drop(read);
    write
}

fn check_quiet_on_closed_pipe(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_spoolbench"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::from(closed_pipe()))
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("panicked") && !stderr.contains("Broken pipe"),
        "spoolbench {args:?} on a closed pipe: {}\n{stderr}",
        out.status
    );
    assert_eq!(
        out.status.signal(),
        Some(libc::SIGPIPE),
        "spoolbench {args:?} should end by SIGPIPE as Unix tools do, not {}: {stderr}",
        out.status
    );
}

#[test]
fn offline_commands_end_quietly_on_a_closed_pipe() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../dashboards/testdata/bench-run-case3-C1pred.mcap")
        .display()
        .to_string();
    for args in [
        vec![
            "sim",
            "--case",
            "1",
            "--controller",
            "C1",
            "--duration",
            "0.2",
        ],
        vec![
            "sim",
            "--case",
            "1",
            "--controller",
            "C1",
            "--duration",
            "0.2",
            "--format",
            "json",
        ],
        vec!["report", &fixture],
        vec!["report", &fixture, "--format", "json"],
        vec!["can", "budget", "--rate", "1000"],
        vec!["can", "dbc"],
        vec!["run", "--help"],
    ] {
        check_quiet_on_closed_pipe(&args);
    }
}

#[test]
fn a_test_plan_ends_quietly_on_a_closed_pipe() {
    let plan = std::env::temp_dir().join(format!("spoolbench-pipe-{}.toml", std::process::id()));
    std::fs::write(
        &plan,
        "[plan]\nname = \"pipe\"\n[[step]]\nname = \"a\"\ncase = 1\ncontroller = \"C1\"\n\
         rate_hz = 1000.0\nduration_s = 0.2\ncriteria = [\"stable == true\"]\n",
    )
    .unwrap();
    check_quiet_on_closed_pipe(&["test", plan.to_str().unwrap()]);
    std::fs::remove_file(&plan).unwrap();
}

/// `spoolbench ctl status` against a stand-in daemon that answers `GET /status`.
#[test]
fn ctl_status_ends_quietly_on_a_closed_pipe() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let status = daemon::Status::idle("pipe", "udp://127.0.0.1:1", "runs");
    let body = serde_json::to_string(&status).unwrap();
    std::thread::spawn(move || {
        for conn in listener.incoming().flatten() {
            let mut reader = BufReader::new(&conn);
            let mut line = String::new();
            while reader.read_line(&mut line).is_ok_and(|n| n > 2) {
                line.clear();
            }
            let _ = write!(
                &conn,
                "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\
                 connection: close\r\n\r\n{body}",
                body.len()
            );
        }
    });
    check_quiet_on_closed_pipe(&["ctl", "--api", &addr.to_string(), "status"]);
}
