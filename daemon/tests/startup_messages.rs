//! What the daemon says when it starts, into a log file (not a terminal): no colour codes; what
//! it serves is announced only once it serves it; a daemon that cannot start says why once,
//! without first announcing a dashboard, and without repeating the cause.

use std::net::{TcpListener, UdpSocket};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn free_udp() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn free_tcp() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A daemon on `udp` (peer `peer`) with its API on `api`, stderr into `log`.
fn daemon(udp: u16, peer: u16, api: u16, log: &std::path::Path, id: &str) -> Child {
    let dir = log.parent().unwrap();
    Command::new(env!("CARGO_BIN_EXE_spoolbench-daemon"))
        .args([
            "--transport",
            &format!("udp://127.0.0.1:{udp}?remote=127.0.0.1:{peer}"),
            "--api",
            &format!("127.0.0.1:{api}"),
            "--bench",
            id,
        ])
        .arg("--log-dir")
        .arg(dir.join("runs"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap()
}

fn wait_for(log: &std::path::Path, text: &str) -> String {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let t = std::fs::read_to_string(log).unwrap_or_default();
        if t.contains(text) || Instant::now() > deadline {
            return t;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_daemon_that_cannot_start_says_why_once_and_announces_nothing() {
    let dir = std::env::temp_dir().join(format!("spoolbench-startup-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (udp, peer) = (free_udp(), free_udp());
    let first_log = dir.join("first.log");
    let mut first = daemon(
        udp,
        peer,
        free_tcp(),
        &first_log,
        &format!("st1-{}", std::process::id()),
    );
    let text = wait_for(&first_log, "live dashboard");
    assert!(text.contains("live dashboard: http://"), "{text}");
    assert!(
        !text.contains('\u{1b}'),
        "colour codes in a log file:\n{text:?}"
    );

    // a second daemon on the same UDP port (its own API port): the transport cannot open
    let second_log = dir.join("second.log");
    let mut second = daemon(
        udp,
        peer,
        free_tcp(),
        &second_log,
        &format!("st2-{}", std::process::id()),
    );
    let status = second.wait().unwrap();
    let text = std::fs::read_to_string(&second_log).unwrap();
    assert_eq!(status.code(), Some(2), "{text}");
    let error = text
        .lines()
        .find(|l| l.contains("spoolbench-daemon: error:"))
        .unwrap_or_else(|| panic!("no error line:\n{text}"));
    assert!(error.contains("in use"), "{error}");
    assert!(
        !text.contains("live dashboard") && !text.contains("API http://"),
        "a daemon that did not start announced what it serves:\n{text}"
    );
    // no cause printed twice ("...in use (os error 98): ...in use (os error 98)")
    let parts: Vec<&str> = error.split(": ").collect();
    for (i, p) in parts.iter().enumerate() {
        assert!(
            !parts[i + 1..].contains(p),
            "repeated in the error: {p:?}\n{error}"
        );
    }
    assert!(!text.contains('\u{1b}'), "{text:?}");
    daemon::launch::signal_pid(first.id(), libc::SIGTERM);
    first.wait().unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}
