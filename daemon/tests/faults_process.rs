//! Process faults on the real three-process bench: SIGINT and SIGTERM of the daemon finish the
//! run's MCAP with its summary; after SIGKILL of the daemon the MCAP is readable up to its last
//! flush, `spoolbench report` says INCOMPLETE, the valve's command watchdog trips if the valve
//! was enabled (the emulator's exit report lists each silence and the state it found), and a new
//! daemon runs on the same bench (the stale iceoryx2 services and the orphaned core do not block
//! it); a core killed mid-run is detected by the daemon (safe command, run ended, log complete)
//! and the next run starts a new core.

mod faults_support;

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use daemon::launch::{children, signal_pid};
use faults_support::*;
use mcap_log::read_run;

/// Starts a run of `duration_s` and returns the MCAP path it will write.
fn start_run(
    daemon: &daemon::orchestrate::BenchProcesses,
    bench: &Bench,
    name: &str,
    duration_s: f64,
) -> PathBuf {
    let started = daemon
        .api
        .start(&scenario(name, duration_s))
        .expect("start");
    bench.dir.join(format!("{started}.mcap"))
}

/// Waits until the daemon reports a cycle >= `cycle` of the current run.
fn wait_cycle(daemon: &daemon::orchestrate::BenchProcesses, cycle: u64) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline {
        if let Ok(s) = daemon.api.status() {
            if s.cycle.is_some_and(|c| c >= cycle) {
                return;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("the run never reached cycle {cycle}");
}

fn wait_pid_gone(pid: u32, timeout: Duration) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        // gone, or a zombie waiting for its parent
        if stat.is_empty() || stat.split(' ').nth(2) == Some("Z") {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

fn stop_signal_finishes_the_log(sig: libc::c_int, tag: &str) {
    let _g = serial();
    let bench = Bench::new(tag);
    let mut emu = bench.emulator(tag, "");
    let daemon = bench.daemon(tag);
    let mcap = start_run(&daemon, &bench, tag, 10.0);
    wait_cycle(&daemon, 1000);
    let pid = daemon.daemon_pid().unwrap();
    signal_pid(pid, sig);
    assert!(
        wait_pid_gone(pid, Duration::from_secs(10)),
        "the daemon did not exit on signal {sig}"
    );
    let daemon_log = daemon.daemon_log.clone();
    drop(daemon);
    let (status, _) = emu.stop();
    assert_clean_exit("emulator", status);
    assert_no_panic(&[&daemon_log, &emu.log]);
    let log = read_run(&mcap).expect("readable");
    assert!(log.completeness.is_complete(), "{:?}", log.completeness);
    let s = log.summary.as_ref().expect("summary");
    // the status showed cycle 1000 before the signal: the log holds the cycles up to there
    // (cycle numbers skipped after overruns are not logged, so count the last cycle, not rows)
    let last_cycle = log.cycles.last().map_or(0, |c| c.cycle);
    assert!(last_cycle >= 1000, "logged up to cycle {last_cycle}");
    assert!(
        s.cycles_logged < 10_000,
        "the run was cut short, yet {} cycles",
        s.cycles_logged
    );
    assert_eq!(s.cycles_logged, log.cycles.len() as u64);
    let sent = pilot_commands_sent(&log);
    let last = sent.last().expect("PilotCommands on the bus");
    assert!(
        !last.enable && last.pilot_raw == 0,
        "the last command on the bus is not the safe one: {last:?}"
    );
}

#[test]
fn sigterm_of_the_daemon_finishes_the_mcap() {
    stop_signal_finishes_the_log(libc::SIGTERM, "sigterm");
}

#[test]
fn sigint_of_the_daemon_finishes_the_mcap() {
    stop_signal_finishes_the_log(libc::SIGINT, "sigint");
}

#[test]
fn sigkill_of_the_daemon_leaves_a_readable_incomplete_log_and_a_restartable_bench() {
    let _g = serial();
    let tag = "sigkill";
    let bench = Bench::new(tag);
    let mut emu = bench.emulator(tag, "");
    let daemon = bench.daemon(tag);
    let mcap = start_run(&daemon, &bench, tag, 6.0);
    // past one periodic flush (about 1 s)
    wait_cycle(&daemon, 2500);
    let pid = daemon.daemon_pid().unwrap();
    let cores = children(pid);
    signal_pid(pid, libc::SIGKILL);
    assert!(wait_pid_gone(pid, Duration::from_secs(5)));
    let daemon_log = daemon.daemon_log.clone();
    drop(daemon);

    let log = read_run(&mcap).expect("a killed daemon's log is readable");
    assert!(!log.completeness.is_complete(), "{:?}", log.completeness);
    assert!(log.summary.is_none());
    assert!(
        log.cycles.len() >= 1000,
        "only {} cycles survived a SIGKILL at cycle 2500",
        log.cycles.len()
    );
    let out = Command::new(bins().dir.join("spoolbench"))
        .arg("report")
        .arg(&mcap)
        .output()
        .expect("spoolbench report");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("INCOMPLETE"), "{text}");
    assert!(!text.contains("panicked"), "{text}");

    // the orphaned core finishes its run by itself (no daemon: it misses every feedback and
    // commands the safe state into the void)
    for c in &cores {
        assert!(
            wait_pid_gone(*c, Duration::from_secs(15)),
            "the core {c} outlived its daemon by more than its run"
        );
    }
    // the valve sees its commands stop (its watchdog timeout, 100 ms)
    std::thread::sleep(Duration::from_millis(300));

    // a new daemon on the same bench: the killed one's iceoryx2 services must not block it
    let daemon2 = bench.daemon("sigkill2");
    let (r2, log2) = run(&daemon2, &scenario("after-sigkill", 2.0));
    let daemon2_log = daemon2.daemon_log.clone();
    drop(daemon2);
    let (status, stats) = emu.stop();
    assert_clean_exit("emulator", status);
    assert_no_panic(&[&daemon_log, &daemon2_log, &emu.log]);
    let stats = stats.expect("emulator stats");
    // the valve saw its commands stop (the first silence after a command: the kill, or a
    // host stall before it); its watchdog trips exactly when the valve was enabled then (a
    // loaded host can drive the loop unstable and latch the safe state before the kill)
    let silence = &stats["command_silences"][0];
    let enabled = matches!(silence["state"].as_str(), Some("Active" | "Hold"));
    assert_eq!(
        silence["tripped"].as_bool(),
        Some(enabled),
        "the valve's watchdog {} when its commands stopped: {stats}",
        if enabled {
            "did not trip"
        } else {
            "tripped on a disabled valve"
        }
    );
    if enabled {
        assert!(stat(&stats, &["watchdog_faults"]) >= 1, "{stats}");
    } else {
        eprintln!("sigkill: the valve was {silence} when its commands stopped: nothing to trip");
    }
    assert!(log2.completeness.is_complete());
    assert!(!r2.end_reason.starts_with("error"), "{}", r2.end_reason);
    // the new daemon runs the bench: feedback is used and the valve enabled from the start
    // up to the first safe state the core commands (none unless the loaded host stalls past
    // the hold limit: then it latches to the end, the default)
    // (how much of the feedback reaches the core in time is the host's: every miss is put
    // down to its cause, counted where it is seen)
    let fresh = log2.cycles.iter().filter(|c| !c.stale).count();
    assert!(
        fresh > 0,
        "the run after the restart had no fresh feedback in {} cycles",
        log2.cycles.len()
    );
    assert_missed_explained("after-sigkill", &log2);
    // up to the first safe state the core commands or a sensor trip of the relay (a loop the
    // starved host drove past the sensor's range: its own event)
    let end = first_core_safe_state(&log2, 0)
        .into_iter()
        .chain(first_sensor_trip(&log2, 0))
        .min()
        .unwrap_or(u64::MAX);
    let off = log2
        .cycles
        .iter()
        .filter(|c| c.cycle < end && !c.enabled && !c.stale)
        .count();
    assert_eq!(off, 0, "disabled cycles before any safe state (at {end})");
    assert!(
        log2.cycles.iter().any(|c| c.enabled),
        "the run after the restart never enabled the valve"
    );
    eprintln!(
        "after SIGKILL: commands refused by the valve {}, its final state {}",
        stats["commands_refused"], stats["final_state"]
    );
}

#[test]
fn a_killed_core_is_detected_and_the_next_run_starts_a_new_one() {
    let _g = serial();
    let tag = "corekill";
    let bench = Bench::new(tag);
    let mut emu = bench.emulator(tag, "");
    let daemon = bench.daemon(tag);
    let mcap = start_run(&daemon, &bench, tag, 6.0);
    wait_cycle(&daemon, 1000);
    let cores = children(daemon.daemon_pid().unwrap());
    assert_eq!(cores.len(), 1, "one core under the daemon: {cores:?}");
    signal_pid(cores[0], libc::SIGKILL);
    let r = daemon
        .api
        .wait_result(tag, Duration::from_secs(20))
        .expect("the run ends after its core died");
    assert!(r.core_lost, "{r:?}");
    assert_eq!(r.mcap, mcap);
    let log = read_run(&mcap).unwrap();
    assert!(log.completeness.is_complete(), "{:?}", log.completeness);
    assert!(event_count(&log, "core_lost") >= 1, "{:?}", log.events);
    // the daemon's own safe command went out on the bus after the core died
    let safe_after = pilot_commands_sent(&log)
        .iter()
        .rev()
        .take_while(|c| !c.enable)
        .filter(|c| c.pilot_raw == 0)
        .count();
    assert!(safe_after >= 1, "no disabled PilotCommand on the bus");

    let (r2, log2) = run(&daemon, &scenario("after-corekill", 2.0));
    let daemon_log = daemon.daemon_log.clone();
    drop(daemon);
    let (status, _) = emu.stop();
    assert_clean_exit("emulator", status);
    assert_no_panic(&[&daemon_log, &emu.log]);
    assert!(!r2.end_reason.starts_with("error"), "{}", r2.end_reason);
    assert!(log2.completeness.is_complete());
}
