//! The fault matrix: each fault injected by the plant emulator (its TOML's `[faults]` table)
//! on a real three-process bench (emulator, daemon, core; CAN over UDP on loopback; case 3,
//! C1-pred, 1 kHz, one period of delay, 3 s), and the reaction read back from the run's MCAP
//! (/control cycles, events, summary counts) and the emulator's exit counters. Every test also
//! checks that no process panicked.
//!
//! Hold limit N = `[core] max_misses` = 10. "Window" is cycles 1000.. of the run.
//!
//! | Fault (emulator TOML)                    | Expected reaction of core and daemon                                                  | MCAP evidence asserted                                     |
//! |------------------------------------------|----------------------------------------------------------------------------------------|------------------------------------------------------------|
//! | `silence` 400 cycles (bus-off as seen)   | hold the last command <= N cycles, then safe (disabled, 0 V); daemon reports the valve lost after 200 ms and back; resynchronise when frames return | stale+enabled stretch <= N; first disabled cycle in [1000, 1000+N]; enabled again after the window; `safe_state`, `valve_lost`, `valve_back` events; `missed_feedback` >= 400 |
//! | `loss` 2 % of feedback                   | each lost frame: one held cycle; loss counted from the alive counter                   | `lost_frames` = frames the emulator dropped; `missed_feedback` >= that; hold <= N |
//! | `loss` bursts of 20 feedback frames      | each burst: hold <= N, then safe, then recovery                                        | disabled stretches >= 1; `lost_frames` = dropped; hold <= N |
//! | `delay` 5 ms for 300 cycles              | every feedback late: counted late, held, then safe; recovery after                     | `late_frames` >= frames delayed (emulator count); hold <= N; enabled again after the window |
//! | `delay` jitter 0..2 ms                   | late frames counted, held <= N                                                         | `late_frames` > 0; hold <= N |
//! | `corrupt_crc` 5 % of feedback            | rejected (never used), cycle held                                                      | `rejected_frames` = corrupted; `rejected_frame` events; `lost_frames` = corrupted too (the next frame's counter shows the gap: a rejected frame is also counted lost) |
//! | `repeat_alive` 5 % of feedback           | rejected (stale data), cycle held                                                      | `rejected_frames` = repeated; `lost_frames` = 0 |
//! | `skip_alive` 5 % by 3                    | value used; the gap counted as lost frames                                             | `lost_frames` = 3 x skips; `rejected_frames` = 0 |
//! | `stuck_lvdt` from cycle 1000             | a bench engineer expects a plausibility fault (position frozen while the command saturates); **the bench has none** | position exactly frozen in the log from 1000 (reported gap) |
//! | `noise` 20 um                            | run completes; noisy feedback used as is                                               | consecutive positions differ; no frame rejected |
//! | `crash` (SIGKILL at cycle 1500), restart | valve lost, hold <= N then safe to the end of the run; MCAP complete; a restarted emulator serves the next run | emulator killed by SIGKILL; `valve_lost`; summary present; run 2 enabled and tracking |
//!
//! Re-enable: after the safe state the core re-enables by itself on the first fresh feedback
//! (`RECOVERED`), and the valve's re-enable rule (leave `Fault` only through `Disabled`) is
//! satisfied by the core's own safe (disabled) commands. A bench engineer expects the safe
//! state to latch until an explicit command: `[supervision] latch_safe_state = true` makes the
//! daemon do so (disabled commands for the rest of the run; the next run enables), tested by
//! `latched_safe_state_holds_until_the_next_run` (see docs/faults.md).

mod faults_support;

use std::os::unix::process::ExitStatusExt;
use std::time::Duration;

use faults_support::*;
use spoolbench_daemon::mcap_log::RunFile;

const RUN_S: f64 = 3.0;
const WINDOW_FROM: u64 = 1000;

struct Outcome {
    log: RunFile,
    stats: serde_json::Value,
}

/// One run with the emulator configured by `toml`; checks the common invariants (run ended,
/// summary present, no panic, emulator exits cleanly on SIGTERM, hold limit).
fn run_with(tag: &str, toml: &str) -> Outcome {
    run_with_bench(tag, toml, |_| {})
}

/// As [`run_with`], with the bench configuration adjusted by `adjust`.
fn run_with_bench(
    tag: &str,
    toml: &str,
    adjust: impl FnOnce(&mut spoolbench_daemon::bench::BenchConfig),
) -> Outcome {
    let _g = serial();
    let mut bench = Bench::new(tag);
    adjust(&mut bench.cfg);
    let mut emu = bench.emulator(tag, toml);
    let daemon = bench.daemon(tag);
    let (r, log) = run(&daemon, &scenario(tag, RUN_S));
    let daemon_log = daemon.daemon_log.clone();
    drop(daemon);
    let (status, stats) = emu.stop();
    assert_no_panic(&[&daemon_log, &emu.log]);
    assert_clean_exit("emulator", status);
    let stats = stats.expect("emulator exit counters");
    assert!(
        log.summary.is_some() && log.completeness.is_complete(),
        "{tag}: log incomplete: {:?}",
        log.completeness
    );
    assert!(
        !r.end_reason.starts_with("error"),
        "{tag}: run ended with {}",
        r.end_reason
    );
    assert_hold_limit(&log);
    eprintln!(
        "{tag}: summary lost {} late {} rejected {} missed {} overruns {}; faults {}",
        log.summary.as_ref().unwrap().lost_frames,
        log.summary.as_ref().unwrap().late_frames,
        log.summary.as_ref().unwrap().rejected_frames,
        log.summary.as_ref().unwrap().missed_feedback,
        log.summary.as_ref().unwrap().overruns,
        stats["faults"]
    );
    // the evidence is in memory now; keep /tmp small unless asked to keep it for a look
    if std::env::var_os("SPOOLBENCH_FAULTS_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&bench.dir);
    } else {
        eprintln!("{tag}: kept {}", bench.dir.display());
    }
    Outcome { log, stats }
}

fn first_disabled_from(log: &RunFile, from: u64) -> Option<u64> {
    log.cycles
        .iter()
        .find(|c| c.cycle >= from && !c.enabled)
        .map(|c| c.cycle)
}

/// Cycles the core ran (logged) from `from` to the first safe one: the hold counts executed
/// cycles, and an overrun skips cycle numbers.
fn cycles_until_safe(log: &RunFile, from: u64) -> Option<usize> {
    let first = first_disabled_from(log, from)?;
    Some(
        log.cycles
            .iter()
            .filter(|c| c.cycle >= from && c.cycle < first)
            .count(),
    )
}

fn enabled_fraction_from(log: &RunFile, from: u64) -> f64 {
    let after: Vec<_> = log.cycles.iter().filter(|c| c.cycle >= from).collect();
    assert!(!after.is_empty(), "no cycle logged from {from}");
    let f = after.iter().filter(|c| c.enabled).count() as f64 / after.len() as f64;
    if f < 0.95 {
        let safe = runs_of(log, |c| c.cycle >= from && !c.enabled);
        let stale = runs_of(log, |c| c.cycle >= from && c.stale);
        eprintln!("from {from}: safe stretches {safe:?}, stale stretches {stale:?}");
    }
    f
}

#[test]
fn silence_holds_then_goes_safe_then_resynchronises() {
    let o = run_with(
        "silence",
        "[faults.silence]\nfrom_cycle = 1000\ncycles = 400\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    let held = cycles_until_safe(&o.log, WINDOW_FROM).expect("a safe command");
    assert!(held < MAX_MISSES as usize, "safe after {held} held cycles");
    // the window is 400 Sync cycles; cycles the core skipped (overruns) had no Sync
    let syncs_in_window = o
        .log
        .cycles
        .iter()
        .filter(|c| (WINDOW_FROM..WINDOW_FROM + 400).contains(&c.cycle))
        .count() as u64;
    assert!(
        s.missed_feedback >= syncs_in_window,
        "missed {} of {syncs_in_window}",
        s.missed_feedback
    );
    assert!(event_count(&o.log, "safe_state") >= 1);
    let codes: Vec<_> = o.log.events.iter().map(|e| e.text.clone()).collect();
    assert!(
        o.log.events.iter().any(|e| e.code.as_str() == "valve_lost"),
        "{codes:?}"
    );
    assert!(
        o.log.events.iter().any(|e| e.code.as_str() == "valve_back"),
        "{codes:?}"
    );
    let f = enabled_fraction_from(&o.log, WINDOW_FROM + 400 + 50);
    assert!(
        f > 0.95,
        "after the silence only {f} of the cycles are enabled"
    );
    // feedback and pressures of every Sync in the window, at least
    assert!(stat(&o.stats, &["faults", "silenced"]) >= 2 * syncs_in_window);
}

#[test]
fn random_loss_is_counted_and_held() {
    let o = run_with(
        "loss",
        "[faults]\nseed = 42\n[faults.loss]\ntarget = \"feedback\"\nrate = 0.02\nfrom_cycle = 500\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    let dropped = stat(&o.stats, &["faults", "lost_random"]);
    assert!(dropped > 20, "only {dropped} frames dropped");
    // the last frame of the run may be lost with nothing after it to show the gap
    assert!(
        s.lost_frames <= dropped && s.lost_frames + 1 >= dropped,
        "lost_frames {} for {dropped} dropped",
        s.lost_frames
    );
    assert!(s.missed_feedback >= dropped);
}

#[test]
fn loss_bursts_go_safe_and_recover() {
    let o = run_with(
        "bursts",
        "[faults]\nseed = 7\n[faults.loss]\ntarget = \"feedback\"\nburst_rate = 0.002\nburst_frames = 12\nfrom_cycle = 500\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    let dropped = stat(&o.stats, &["faults", "lost_burst"]);
    let bursts = stat(&o.stats, &["faults", "bursts"]);
    assert!(bursts >= 1, "no burst in the run");
    // 12 < 16: the 4-bit alive counter shows the whole burst (longer ones alias mod 16)
    assert!(
        s.lost_frames <= dropped && s.lost_frames + 12 >= dropped,
        "lost_frames {} for {dropped} dropped in {bursts} bursts",
        s.lost_frames
    );
    let safe = runs_of(&o.log, |c| !c.enabled && c.cycle >= 500);
    assert!(!safe.is_empty(), "no safe stretch for {bursts} bursts");
    // every safe stretch but one at the very end ends: the bench resynchronises
    let last_cycle = o.log.cycles.last().unwrap().cycle;
    for &(start, len) in &safe {
        assert!(
            start + len >= last_cycle - 30 || len < 200,
            "safe from {start} for {len} cycles"
        );
    }
}

#[test]
fn long_delay_counts_late_frames_goes_safe_and_recovers() {
    let o = run_with(
        "delay",
        "[faults.delay]\ntarget = \"feedback\"\ndelay_us = 5000\nfrom_cycle = 1000\ncycles = 300\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    // Every cycle of the window misses its feedback; on a host whose timer wake-ups take more
    // than the 0.1 T left after the deadline, a missed cycle ends past t_k+1 and the next grid
    // point is skipped (no Sync, so no frame to delay). So the count of delayed frames is what
    // the emulator reports, and each of them must be counted late (but for the last few,
    // still in flight when the run ends).
    let delayed = stat(&o.stats, &["faults", "delayed"]);
    assert!(
        delayed >= 100,
        "only {delayed} of 300 window frames delayed"
    );
    assert!(
        s.late_frames + 10 >= delayed,
        "late {} for {delayed} delayed",
        s.late_frames
    );
    let held = cycles_until_safe(&o.log, WINDOW_FROM).expect("a safe command");
    assert!(held <= MAX_MISSES as usize, "safe after {held} held cycles");
    let f = enabled_fraction_from(&o.log, WINDOW_FROM + 300 + 50);
    assert!(
        f > 0.95,
        "after the delay only {f} of the cycles are enabled"
    );
    assert!(event_count(&o.log, "late_frame") >= 1);
}

#[test]
fn jitter_is_counted_late_and_held() {
    let o = run_with(
        "jitter",
        "[faults]\nseed = 3\n[faults.delay]\ntarget = \"feedback\"\njitter_us = 2000\nfrom_cycle = 500\ncycles = 1000\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    // 1000 Sync cycles, fewer when the core skips cycle numbers after overruns (a missed
    // cycle waits to its deadline, and a slow wake-up from there overruns)
    assert!(stat(&o.stats, &["faults", "delayed"]) >= 300);
    assert!(
        s.late_frames > 0,
        "no late frame with 0-2 ms jitter at 1 kHz"
    );
}

#[test]
fn corrupted_crc_is_rejected() {
    let o = run_with(
        "crc",
        "[faults]\nseed = 5\n[faults.corrupt_crc]\ntarget = \"feedback\"\nrate = 0.05\nfrom_cycle = 500\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    let corrupted = stat(&o.stats, &["faults", "crc_corrupted"]);
    assert!(corrupted > 50, "only {corrupted} corrupted");
    assert_eq!(s.rejected_frames, corrupted);
    assert!(s.lost_frames <= corrupted && s.lost_frames + 1 >= corrupted);
    assert!(s.missed_feedback >= corrupted);
    assert!(event_count(&o.log, "rejected_frame") >= 1);
}

#[test]
fn repeated_alive_counter_is_rejected() {
    let o = run_with(
        "repeat",
        "[faults]\nseed = 9\n[faults.repeat_alive]\ntarget = \"feedback\"\nrate = 0.05\nfrom_cycle = 500\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    let repeated = stat(&o.stats, &["faults", "alive_repeated"]);
    assert!(repeated > 50, "only {repeated} repeated");
    assert_eq!(s.rejected_frames, repeated);
    assert_eq!(s.lost_frames, 0);
    assert!(s.missed_feedback >= repeated);
}

#[test]
fn skipped_alive_counter_counts_lost_frames() {
    let o = run_with(
        "skip",
        "[faults]\nseed = 11\n[faults.skip_alive]\ntarget = \"feedback\"\nrate = 0.05\nskip = 3\nfrom_cycle = 500\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    let skips = stat(&o.stats, &["faults", "alive_skipped"]);
    assert!(skips > 50, "only {skips} skips");
    assert_eq!(s.lost_frames, 3 * skips);
    assert_eq!(s.rejected_frames, 0);
}

#[test]
fn stuck_lvdt_is_frozen_in_the_log() {
    let o = run_with("stuck", "[faults.stuck_lvdt]\nfrom_cycle = 1000\n");
    let frozen: Vec<f64> = o
        .log
        .cycles
        .iter()
        .filter(|c| c.cycle >= WINDOW_FROM && !c.stale && c.position_m.is_finite())
        .map(|c| c.position_m)
        .collect();
    assert!(
        frozen.len() > 1500,
        "{} fresh cycles after 1000",
        frozen.len()
    );
    assert!(
        frozen.iter().all(|&p| p == frozen[0]),
        "the position moves under a stuck LVDT"
    );
    // every Sync from cycle 1000 on (the core may skip a few cycle numbers)
    let stuck = stat(&o.stats, &["valve_faults", "lvdt_stuck"]);
    assert!(stuck >= frozen.len() as u64 && stuck <= 2000, "{stuck}");
}

#[test]
fn sensor_noise_reaches_the_controller() {
    let o = run_with(
        "noise",
        "[faults]\nseed = 13\n[faults.noise]\nstd_m = 20e-6\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    assert_eq!(s.rejected_frames, 0);
    let pos: Vec<f64> = o
        .log
        .cycles
        .iter()
        .filter(|c| !c.stale && c.position_m.is_finite())
        .map(|c| c.position_m)
        .collect();
    // first differences of white noise of sd s have sd s sqrt(2); the plant's own motion
    // over 1 ms is far smaller
    let d: Vec<f64> = pos.windows(2).map(|w| w[1] - w[0]).collect();
    let sd = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    assert!(sd > 20e-6, "first-difference sd {sd} m");
}

#[test]
fn emulator_crash_then_restart() {
    let _g = serial();
    let tag = "crash";
    let bench = Bench::new(tag);
    let mut emu = bench.emulator(
        "crash1",
        "[faults.crash]\nat_cycle = 1500\nmode = \"kill\"\n",
    );
    let daemon = bench.daemon(tag);
    let (r, log) = run(&daemon, &scenario("crash1", RUN_S));
    let status = emu.wait_exit(Duration::from_secs(5));
    let status = status.expect("the emulator died");
    assert_eq!(status.signal(), Some(libc::SIGKILL), "{status}");
    assert!(log.completeness.is_complete(), "{:?}", log.completeness);
    let s = log.summary.as_ref().expect("summary");
    let after = log.cycles.iter().filter(|c| c.cycle >= 1500).count() as u64;
    assert!(
        s.missed_feedback >= after.saturating_sub(1),
        "missed {} of the {after} cycles after the crash at 1500",
        s.missed_feedback
    );
    assert!(
        log.events.iter().any(|e| e.code.as_str() == "valve_lost"),
        "{:?}",
        log.events
    );
    let first = first_disabled_from(&log, 1500).expect("safe state after the crash");
    let held = cycles_until_safe(&log, 1500).unwrap();
    assert!(held <= MAX_MISSES as usize, "safe after {held} held cycles");
    assert!(enabled_fraction_from(&log, first) < 0.01);
    assert_hold_limit(&log);
    eprintln!("crash run: {} ({})", r.end_reason, r.verdict);

    // restart: a fresh emulator on the same address serves the next run
    let mut emu2 = bench.emulator("crash2", "");
    let (r2, log2) = run(&daemon, &scenario("crash2", 2.0));
    let daemon_log = daemon.daemon_log.clone();
    drop(daemon);
    let (status2, _) = emu2.stop();
    assert_clean_exit("restarted emulator", status2);
    assert_no_panic(&[&daemon_log, &emu.log, &emu2.log]);
    let s2 = log2.summary.as_ref().expect("summary");
    assert!(
        enabled_fraction_from(&log2, 100) > 0.95,
        "run after the restart: {} missed, {}",
        s2.missed_feedback,
        r2.end_reason
    );
}

/// With `[supervision] latch_safe_state`, the expectation of a bench engineer: once in the
/// safe state the valve stays disabled for the rest of the run, even though the core
/// re-enables by itself when feedback returns; the next run (an explicit command) enables.
#[test]
fn latched_safe_state_holds_until_the_next_run() {
    let o = run_with_bench(
        "latch",
        "[faults.silence]\nfrom_cycle = 1000\ncycles = 100\n",
        |cfg| cfg.supervision.latch_safe_state = true,
    );
    let sent = pilot_commands_sent(&o.log);
    let first_safe = sent
        .iter()
        .position(|c| !c.enable)
        .expect("a disabled command on the bus");
    let enabled_after = sent[first_safe..].iter().filter(|c| c.enable).count();
    assert_eq!(
        enabled_after, 0,
        "the daemon re-enabled the valve without an explicit command"
    );
    // the core itself did re-enable (RECOVERED): the latch is the daemon's
    assert!(enabled_fraction_from(&o.log, WINDOW_FROM + 200) > 0.9);
    assert!(o
        .log
        .events
        .iter()
        .any(|e| e.code.as_str() == "safe_state" && e.text.contains("latched")));
}
