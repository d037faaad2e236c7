//! End-to-end: the three processes (plant emulator, daemon, core) over CAN-over-UDP on
//! loopback. (1) Case 3 with C1-pred at 1 kHz and one period of delay (stable in the offline
//! study: `spoolbench sim --case 3 --controller C1-pred --rate 1000 --delay 1`), 5 s: on every
//! run, loaded host or not, `spoolbench replay` reproduces every pilot command from the log and
//! `spoolbench sim --timing-from` the whole /control bit for bit with the run's recorded timing;
//! and the plain offline simulation (no timing from the bench) equals the bench bit for bit up
//! to the first cycle the host disturbed (all of them when none was). (2) The emulator is
//! SIGKILLed mid-run: the daemon reports the valve lost, the core commands the safe state,
//! the MCAP is complete and readable with the counts in its summary, and it replays; (3) the
//! core is killed mid-run: the log is finished and replays as far as it goes.
//!
//! The binaries are built in release mode by the test itself (`cargo build --release`), since a
//! debug emulator and controller are slow enough to miss 1 kHz deadlines on a loaded host.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

use can_protocol::codec::{decode_unchecked, Message};
use can_protocol::{CanFrame, CanId};
use controllers::ControllerKind;
use daemon::orchestrate::{loopback_bench, BenchProcesses};
use daemon::Scenario;
use mcap_log::{read_run, Direction, RunFile};
use reference::Case;
use sim::{SimConfig, Simulation};

const RATE_HZ: f64 = 1000.0;
const DELAY_PERIODS: f64 = 1.0;

/// One bench at a time: two would share the two CPUs and disturb each other's timing.
static SERIAL: Mutex<()> = Mutex::new(());

/// Builds the three binaries (release) once per test process; returns their directory.
fn release_bins() -> &'static Path {
    daemon::launch::test_release_bins()
}

/// `spoolbench replay` and `spoolbench sim --timing-from` on a run's log: both must say the
/// run is reproduced bit for bit (exit 0), whatever its misses, late frames and skipped cycles.
fn assert_reproduced_from_log(bins: &Path, mcap: &Path) {
    for args in [&["replay"][..], &["sim", "--timing-from"][..]] {
        let out = std::process::Command::new(bins.join("spoolbench"))
            .args(args)
            .arg(mcap)
            .output()
            .expect("spoolbench starts");
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            out.status.success(),
            "spoolbench {} {}: {text}",
            args.join(" "),
            mcap.display()
        );
        eprintln!("e2e: spoolbench {}: {}", args.join(" "), text.trim());
    }
}

fn scratch_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spoolbench-e2e-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn scenario(name: &str, duration_s: f64) -> Scenario {
    Scenario {
        case: 3,
        controller: "C1-pred".into(),
        rate_hz: RATE_HZ,
        delay_periods: DELAY_PERIODS,
        duration_s: Some(duration_s),
        name: Some(name.into()),
        stimulus: None,
        axes: vec![],
    }
}

fn tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(30)..].join("\n")
}

fn decode(rec: &mcap_log::FrameRecord) -> Option<Message> {
    let id = CanId::standard(u16::try_from(rec.id).ok()?).ok()?;
    let frame = CanFrame::new_data(id, rec.data()).ok()?;
    decode_unchecked(&frame).ok().map(|(m, _)| m)
}

/// The first cycle k whose command did not reach the valve in time or was not computed from
/// Feedback(k): a stale/safe cycle, a cycle the core skipped, or a PilotCommand(k) sent after
/// Sync(k+1). Up to and including it, the bench's measurements equal the offline run's.
fn first_disturbed_cycle(run: &RunFile) -> Option<u64> {
    let mut first = tests::first_disturbed_record(run, 1);
    let mut note = |k: u64| first = Some(first.map_or(k, |f: u64| f.min(k)));
    // commands after the next Sync, in the order the daemon sent them
    let mut last_sync: Option<u64> = None;
    let mut sync_high = 0u64;
    for f in run.frames.iter().filter(|f| f.direction == Direction::Tx) {
        match decode(f) {
            Some(Message::Sync(s)) => {
                sync_high = u64::from(s.cycle);
                last_sync = Some(sync_high);
            }
            Some(Message::PilotCommand(p)) if p.enable => {
                if let Some(s) = last_sync {
                    let k = can_protocol::unwrap_cycle(s as u32, p.cycle_low) as u64;
                    if k < sync_high {
                        note(k);
                    }
                }
            }
            _ => {}
        }
    }
    first
}

#[test]
fn case3_over_udp_matches_the_offline_simulation() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let bins = release_bins();
    let dir = scratch_dir("bitexact");
    let mut cfg = loopback_bench(&format!("e2e-bit-{}", std::process::id()), &dir).unwrap();
    // this test measures agreement with the offline run, not the fault reaction (the fault
    // matrix does): a host stall past the hold limit must cost a recovery, not the whole run
    cfg.supervision.latch_safe_state = false;
    let duration_s = 5.0;
    let bench = BenchProcesses::start_from(&cfg, "bitexact", RATE_HZ, DELAY_PERIODS, Some(bins))
        .unwrap_or_else(|e| panic!("bench did not start: {e:#}"));
    let result = bench
        .api
        .run(&scenario("bitexact", duration_s), Duration::from_secs(60));
    let daemon_log = bench.daemon_log.clone();
    let emu = bench.stop();
    let result = result.unwrap_or_else(|e| panic!("run failed: {e:#}\n{}", tail(&daemon_log)));
    assert_eq!(result.end_reason, "completed", "{}", tail(&daemon_log));

    let run = read_run(&result.mcap).expect("the MCAP reads back");
    assert!(run.completeness.is_complete(), "{:?}", run.completeness);
    let bench_m = run.recompute_metrics();
    // the daemon's live summary is the same computation
    assert_eq!(
        bench_m.max_err_pct.to_bits(),
        result.summary.max_err_pct.to_bits()
    );

    let sim_cfg = SimConfig {
        case: Case::Three,
        controller: ControllerKind::C1Pred,
        rate_hz: RATE_HZ,
        delay_periods: DELAY_PERIODS,
        duration_s: Some(duration_s),
        ..SimConfig::default()
    };
    let sim = Simulation::new(&sim_cfg, sim_cfg.build_controller().unwrap(), 1)
        .unwrap()
        .run();
    assert!(
        sim.metrics.stable,
        "the offline study must find this point stable"
    );

    let disturbed = first_disturbed_cycle(&run);
    let check_until = disturbed.unwrap_or(u64::MAX);
    let mut compared = 0;
    // a stale cycle has no measurement to compare
    for c in run
        .cycles
        .iter()
        .filter(|c| c.cycle <= check_until && !c.position_m.is_nan())
    {
        let s = &sim.trace[c.cycle as usize];
        assert_eq!(
            c.position_m.to_bits(),
            s.position_m.to_bits(),
            "cycle {}: bench y = {} m, offline y = {} m (first disturbed cycle: {disturbed:?})",
            c.cycle,
            c.position_m,
            s.position_m
        );
        if c.cycle < check_until {
            assert_eq!(
                can_protocol::scale::quantise_pilot(c.pilot_command_v.clamp(-10.0, 10.0)).to_bits(),
                can_protocol::scale::quantise_pilot(s.pilot_v.clamp(-10.0, 10.0)).to_bits(),
                "cycle {}: pilot command differs",
                c.cycle
            );
        }
        compared += 1;
    }
    eprintln!(
        "e2e: {} cycles logged of {}, {} late feedback, {} missed, {} overruns, emulator late commands {}; \
         first disturbed cycle {disturbed:?}; {compared} cycles bit-identical to the offline run",
        result.cycles_logged,
        result.cycles_expected,
        result.late_feedback,
        result.missed_feedback,
        result.overruns,
        emu.as_ref().map_or("?".into(), |e| e["commands_late"].to_string()),
    );
    eprintln!(
        "e2e: offline max {:.6} % rms {:.6} %; bench max {:.6} % rms {:.6} %",
        sim.metrics.max_err_pct, sim.metrics.rms_err_pct, bench_m.max_err_pct, bench_m.rms_err_pct
    );
    // a loaded host may disturb cycle 0 already (its miss counted by cause in the summary):
    // then the plain run compares nothing, and the run with its recorded timing below covers
    // every cycle
    assert!(
        compared > 0 || disturbed == Some(0),
        "undisturbed from cycle 0, yet nothing compared"
    );
    match disturbed {
        None => {
            assert_eq!(result.late_feedback, 0);
            assert_eq!(result.missed_feedback, 0);
            assert_eq!(
                bench_m.max_err_pct.to_bits(),
                sim.metrics.max_err_pct.to_bits()
            );
            assert_eq!(
                bench_m.rms_err_pct.to_bits(),
                sim.metrics.rms_err_pct.to_bits()
            );
            assert_eq!(
                bench_m.max_abs_err_m.to_bits(),
                sim.metrics.max_abs_err_m.to_bits()
            );
            assert_eq!(bench_m.samples, sim.metrics.samples);
            eprintln!(
                "e2e: no frame late: tracking error bit for bit equal to the offline simulation"
            );
        }
        Some(k) => {
            // the plain simulation cannot know the host's timing; the bench's own is replayed
            eprintln!(
                "e2e: plain offline run bit-exact up to cycle {k} ({} late feedback frames, {} \
                 missed cycles: host load); the whole run checked with its recorded timing",
                result.late_feedback, result.missed_feedback
            );
        }
    }
    assert_reproduced_from_log(bins, &result.mcap);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn killing_the_emulator_mid_run_puts_the_valve_safe_and_the_log_stays_complete() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let bins = release_bins();
    let dir = scratch_dir("kill");
    let cfg = loopback_bench(&format!("e2e-kill-{}", std::process::id()), &dir).unwrap();
    let max_misses = u64::from(cfg.core.max_misses);
    let bench = BenchProcesses::start_from(&cfg, "kill", RATE_HZ, DELAY_PERIODS, Some(bins))
        .unwrap_or_else(|e| panic!("bench did not start: {e:#}"));
    let duration_s = 5.0;
    let name = bench.api.start(&scenario("kill", duration_s)).unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    let pid = bench.emulator_pid().expect("the bench has an emulator");
    // SAFETY: SIGKILL to the emulator process this test started.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGKILL);
    }
    let kill_at = mcap_log::monotonic_now_ns();
    let result = bench
        .api
        .wait_result(&name, Duration::from_secs(40))
        .unwrap_or_else(|e| panic!("{e:#}\n{}", tail(&bench.daemon_log)));
    let daemon_log = bench.daemon_log.clone();
    drop(bench);

    // the daemon's reaction, from its result
    assert_eq!(
        result.end_reason, "completed",
        "the core keeps its run to the end"
    );
    assert!(
        result.valve_lost,
        "the daemon did not report the valve lost"
    );
    assert!(!result.core_lost);
    assert!(
        result.missed_feedback > 1000,
        "missed {}",
        result.missed_feedback
    );
    assert!(result.safe_commands > 0);
    assert_ne!(result.verdict, "pass");

    // the log: complete, readable, with the events and counts
    let run = read_run(&result.mcap).expect("the MCAP reads back");
    assert!(run.completeness.is_complete(), "{:?}", run.completeness);
    let summary = run.summary.as_ref().expect("summary record");
    assert_eq!(summary.missed_feedback, result.missed_feedback);
    assert_eq!(summary.cycles_logged, run.cycles.len() as u64);
    let events = run.event_counts();
    for code in [
        "valve_lost",
        "safe_state",
        "missed_feedback",
        "run_start",
        "run_stop",
    ] {
        assert!(
            events.get(code).copied().unwrap_or(0) > 0,
            "no {code} event: {events:?}\n{}",
            tail(&daemon_log)
        );
    }
    // the core held, then went safe: the cycles after the kill end disabled, and stay so
    let after: Vec<_> = run
        .cycles
        .iter()
        .filter(|c| {
            run.metadata
                .as_ref()
                .is_some_and(|m| m.clock.cycle0_monotonic_ns + (c.t_s * 1e9) as u64 > kill_at)
        })
        .collect();
    assert!(
        after.len() as u64 > max_misses + 100,
        "too few cycles after the kill: {}",
        after.len()
    );
    let last = after.last().unwrap();
    assert!(
        !last.enabled,
        "the last command of the run is still enabled"
    );
    assert!(after
        .iter()
        .rev()
        .take(100)
        .all(|c| !c.enabled && c.pilot_command_v == 0.0));
    // and on the bus: the last PilotCommand the daemon sent disables the valve
    let last_cmd = run
        .frames
        .iter()
        .rev()
        .filter(|f| f.direction == Direction::Tx)
        .find_map(|f| match decode(f) {
            Some(Message::PilotCommand(p)) => Some(p),
            _ => None,
        })
        .expect("PilotCommand frames in the log");
    assert!(!last_cmd.enable && last_cmd.pilot_raw == 0);
    assert_reproduced_from_log(bins, &result.mcap);
    eprintln!(
        "e2e kill: {} cycles, {} missed, {} safe commands, events {events:?}",
        run.cycles.len(),
        result.missed_feedback,
        result.safe_commands
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn killing_the_core_mid_run_puts_the_valve_safe_and_finishes_the_log() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let bins = release_bins();
    let dir = scratch_dir("corekill");
    let cfg = loopback_bench(&format!("e2e-core-{}", std::process::id()), &dir).unwrap();
    let bench = BenchProcesses::start_from(&cfg, "corekill", RATE_HZ, DELAY_PERIODS, Some(bins))
        .unwrap_or_else(|e| panic!("bench did not start: {e:#}"));
    let name = bench.api.start(&scenario("corekill", 5.0)).unwrap();
    std::thread::sleep(Duration::from_millis(2000));
    let st = bench.api.status().unwrap();
    let pid = st
        .core_pid
        .expect("the daemon reports the core's pid during a run");
    // SAFETY: SIGKILL to the core the daemon this test started has started.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGKILL);
    }
    let result = bench
        .api
        .wait_result(&name, Duration::from_secs(20))
        .unwrap_or_else(|e| panic!("{e:#}\n{}", tail(&bench.daemon_log)));
    let daemon_log = bench.daemon_log.clone();
    // the daemon survives its core: the next run works
    let next = bench
        .api
        .run(&scenario("after-corekill", 1.0), Duration::from_secs(30))
        .unwrap_or_else(|e| panic!("{e:#}\n{}", tail(&daemon_log)));
    drop(bench);
    assert!(result.core_lost, "{result:?}");
    assert!(
        result.end_reason.starts_with("core lost"),
        "{}",
        result.end_reason
    );
    assert_eq!(result.verdict, "error");
    assert!(
        result.cycles_logged > 1000 && result.cycles_logged < 4000,
        "{}",
        result.cycles_logged
    );
    assert_eq!(next.end_reason, "completed", "{next:?}");

    let run = read_run(&result.mcap).expect("the MCAP reads back");
    assert!(run.completeness.is_complete(), "{:?}", run.completeness);
    let events = run.event_counts();
    assert!(
        events.get("core_lost").copied().unwrap_or(0) > 0,
        "{events:?}"
    );
    assert!(
        events.get("safe_state").copied().unwrap_or(0) > 0,
        "{events:?}"
    );
    let summary = run.summary.as_ref().expect("summary record");
    assert!(summary.end_reason.starts_with("core lost"));
    let last_cmd = run
        .frames
        .iter()
        .rev()
        .filter(|f| f.direction == Direction::Tx)
        .find_map(|f| match decode(f) {
            Some(Message::PilotCommand(p)) => Some(p),
            _ => None,
        })
        .expect("PilotCommand frames in the log");
    assert!(!last_cmd.enable && last_cmd.pilot_raw == 0, "{last_cmd:?}");
    assert_reproduced_from_log(bins, &result.mcap);
    eprintln!(
        "e2e core kill: {} ({} cycles), events {events:?}",
        result.end_reason, result.cycles_logged
    );
    let _ = std::fs::remove_dir_all(&dir);
}
