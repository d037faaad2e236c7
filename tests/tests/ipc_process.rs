//! The `spoolbench-core` process against an in-test daemon: a core killed with SIGKILL is
//! detected (silence, dead node, NOTIFIER_DEAD), its stale resources do not block the next core,
//! and SIGTERM ends a run cleanly with a FINAL command and exit status 0.

use std::path::{Path, PathBuf};
use std::process::{Child, Command as Process, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use controllers::ControllerKind;
use daemon::daemon_ports::{CoreLiveness, DaemonPorts};
use ipc_contract::{command_flags, CoreArgs, CoreSummary, Feedback, StopReason};
use reference::Case;

/// The `spoolbench-core` binary (release, built once per test process with the bench's other
/// binaries: another package's binary has no `CARGO_BIN_EXE_` here).
fn core_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .expect("tests/ is inside the workspace");
        daemon::launch::build_release_bins(root)
            .expect("release binaries")
            .join("spoolbench-core")
    })
}

fn bench_id(name: &str) -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "p-{name}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

fn spawn_core(bench: &str, duration_s: f64) -> Child {
    let args = CoreArgs {
        rate_hz: 500.0,
        controller: ControllerKind::C3,
        case: Case::Three,
        duration_s: Some(duration_s),
        // a test must not take the machine's CPUs away from everyone else
        priority: 0,
        no_mlock: true,
        start_lead_ms: 20,
        ..CoreArgs::new(bench)
    };
    Process::new(core_bin())
        .args(args.to_args())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn spoolbench-core")
}

fn summary(out: &std::process::Output) -> CoreSummary {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON summary")
}

/// Answers CycleStarts until `until` says stop; returns (cycle starts seen, FINAL seen).
/// `disconnected` is set when a NOTIFIER_DROPPED event is seen.
fn serve(
    ports: &mut DaemonPorts,
    give_up: Duration,
    disconnected: &mut bool,
    mut until: impl FnMut(u64, bool) -> bool,
) -> (u64, bool) {
    let end = Instant::now() + give_up;
    let (mut starts, mut fin) = (0u64, false);
    while Instant::now() < end && !until(starts, fin) {
        *disconnected |= ports
            .wait(Duration::from_millis(50))
            .unwrap()
            .core_disconnected;
        while let Some(cs) = ports.recv_cycle_start().unwrap() {
            starts += 1;
            ports
                .send_feedback(Feedback {
                    cycle: cs.cycle,
                    position_m: [0.0; ipc_contract::MAX_AXES],
                    ..Feedback::default()
                })
                .unwrap();
        }
        while let Some(cmd) = ports.recv_command().unwrap() {
            fin |= cmd.flags & command_flags::FINAL != 0;
        }
        while ports.recv_stats().unwrap().is_some() {}
    }
    (starts, fin)
}

#[test]
fn a_killed_core_is_detected_and_does_not_block_the_next_one() {
    let bench = bench_id("kill");
    let mut daemon = DaemonPorts::open(&bench).unwrap();
    let mut dropped = false;
    let mut core = spawn_core(&bench, 60.0);
    let (starts, _) = serve(
        &mut daemon,
        Duration::from_secs(30),
        &mut dropped,
        |n, _| n >= 50,
    );
    assert!(starts >= 50, "the core ran ({starts} cycles seen)");
    assert_eq!(daemon.check_core().unwrap(), CoreLiveness::Alive);
    core.kill().expect("SIGKILL the core");
    core.wait().unwrap();

    // the daemon's view: the samples stop ...
    let mut saw_dead = false;
    let end = Instant::now() + Duration::from_secs(10);
    loop {
        let wake = daemon.wait(Duration::from_millis(50)).unwrap();
        saw_dead |= wake.core_died;
        while daemon.recv_cycle_start().unwrap().is_some() {}
        while daemon.recv_command().unwrap().is_some() {}
        if wake.timed_out && daemon.core_silent_for().unwrap() > Duration::from_millis(200) {
            break;
        }
        assert!(Instant::now() < end, "core samples never stopped");
    }
    // ... the registry no longer has a live core: we find it dead and remove its remains, or
    // another process (any iceoryx2 node start cleans dead nodes) already did ...
    let state = daemon.check_core().unwrap();
    assert!(
        matches!(state, CoreLiveness::Died | CoreLiveness::Absent),
        "{state:?}"
    );
    // ... and whoever cleaned up told the listeners
    let end = Instant::now() + Duration::from_secs(5);
    while !saw_dead && Instant::now() < end {
        saw_dead = daemon.wait(Duration::from_millis(50)).unwrap().core_died;
    }
    assert!(saw_dead, "NOTIFIER_DEAD after the dead core was cleaned up");
    // (a concurrent cleaner may still be finishing: give it a moment)
    let end = Instant::now() + Duration::from_secs(5);
    while daemon.check_core().unwrap() != CoreLiveness::Absent {
        assert!(
            Instant::now() < end,
            "the dead core's node is never removed"
        );
        std::thread::sleep(Duration::from_millis(20));
    }

    // a new core opens the same services and completes a run
    let core = spawn_core(&bench, 0.3);
    let (starts, fin) = serve(
        &mut daemon,
        Duration::from_secs(30),
        &mut dropped,
        |_, fin| fin,
    );
    let out = core.wait_with_output().unwrap();
    assert!(fin && starts > 0);
    let s = summary(&out);
    assert_eq!(s.reason, StopReason::Completed);
    assert_eq!(s.bench, bench);
    // 0.3 s at 500 Hz: each of the 150 grid points either ran or was skipped
    assert_eq!(s.cycles_run + s.skipped_cycles, 150);
}

#[test]
fn sigterm_ends_a_run_cleanly() {
    let bench = bench_id("term");
    let mut daemon = DaemonPorts::open(&bench).unwrap();
    let mut dropped = false;
    let core = spawn_core(&bench, 60.0);
    let (starts, _) = serve(
        &mut daemon,
        Duration::from_secs(30),
        &mut dropped,
        |n, _| n >= 20,
    );
    assert!(starts >= 20);
    // SAFETY: plain kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(core.id() as i32, libc::SIGTERM) }, 0);
    let (_, fin) = serve(
        &mut daemon,
        Duration::from_secs(30),
        &mut dropped,
        |_, fin| fin,
    );
    assert!(fin, "FINAL command after SIGTERM");
    let out = core.wait_with_output().unwrap();
    assert_eq!(summary(&out).reason, StopReason::Stopped);
    // the clean exit dropped the notifier, which tells the listeners
    let end = Instant::now() + Duration::from_secs(5);
    while !dropped && Instant::now() < end {
        dropped = daemon
            .wait(Duration::from_millis(50))
            .unwrap()
            .core_disconnected;
    }
    assert!(dropped, "NOTIFIER_DROPPED after a clean exit");
    assert_eq!(daemon.check_core().unwrap(), CoreLiveness::Absent);
}

#[test]
fn a_core_starts_over_the_remains_of_a_killed_core_with_no_daemon() {
    let bench = bench_id("orphan");
    let mut first = spawn_core(&bench, 60.0);
    // let it create the services and run a few cycles on its own
    std::thread::sleep(Duration::from_millis(300));
    assert!(first.try_wait().unwrap().is_none(), "still running");
    first.kill().unwrap();
    first.wait().unwrap();
    let out = spawn_core(&bench, 0.1).wait_with_output().unwrap();
    let s = summary(&out);
    assert_eq!(s.reason, StopReason::Completed);
    // no daemon: every cycle missed its feedback and the core went safe
    assert_eq!(s.missed_feedback, s.cycles_run);
    assert_eq!(s.safe_state_entries, 1);
    assert!(s.wake_latency.is_some() && s.feedback_rtt.is_none());
}
