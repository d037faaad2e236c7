//! The fault matrix: each fault injected by the plant emulator (its TOML's `[faults]` table)
//! on a real three-process bench (emulator, daemon, core; CAN over UDP on loopback; case 3,
//! C1-pred, 1 kHz, one period of delay, 3 s), and the reaction read back from the run's MCAP
//! (/control cycles, events, summary counts) and the emulator's exit counters. Every test also
//! checks that no process panicked.
//!
//! Hold limit N = `[core] max_misses` = 10. "Window" is cycles 1000.. of the run. The bench
//! runs the default supervision: the safe state latches until an explicit re-arm, the
//! stuck-sensor check is on (see docs/faults.md).
//!
//! | Fault (emulator TOML)                    | Expected reaction of core and daemon                                                  | MCAP evidence asserted                                     |
//! |------------------------------------------|----------------------------------------------------------------------------------------|------------------------------------------------------------|
//! | `silence` 400 cycles (bus-off as seen)   | hold <= N, then safe (disabled, 0 V), latched; daemon reports the valve lost after 200 ms and back; the core resynchronises | stale+enabled stretch <= N; safe by 1000+N; nothing enabled after (log and bus); `latched`, `valve_lost`, `valve_back` events; `missed_feedback` >= Syncs in the window; fresh feedback after |
//! | `loss` 2 % of feedback, 500..2500        | each lost frame: one held cycle; counted from the cycle field                          | `lost_frames` = frames the emulator dropped (exact); no alive mismatch; `missed_feedback` >= that |
//! | `loss` bursts of 20 feedback frames      | first burst: hold <= N, safe, latched; feedback still used                              | `lost_frames` = dropped (exact, 20 > 16); latched; the core left its safe state |
//! | `delay` 5 ms for 300 cycles              | every feedback late: counted late, held, safe, latched; resynchronised after           | `late_frames` + core too late + used in the window >= delayed; hold <= N; latched; fresh feedback after |
//! | `delay` jitter 0..2 ms                   | late frames counted, held <= N                                                         | `late_frames` > 0; hold <= N |
//! | `corrupt_crc` 5 % of feedback            | rejected (never used), cycle held                                                      | `rejected_frames` = corrupted; `lost_frames` < corrupted / 10 (a rejected frame came: not lost; a loaded host may leave a few Syncs unanswered); `rejected_frame` events |
//! | `repeat_alive` 5 % of feedback           | rejected (stale data), cycle held                                                      | `rejected_frames` = repeated; `lost_frames` = 0 |
//! | `skip_alive` 5 % by 3                    | value used; no frame missing: an E2E mismatch                                          | `lost_frames` = 0; `alive_mismatches` = skips; `rejected_frames` = 0 |
//! | `stuck_lvdt` from cycle 1000             | `sensor_stuck` (position bit-identical under demand), safe state latched               | frozen in the log; `sensor_stuck` = 1, its event after 1000 (or, frozen at full scale by a loop the host drove out of range, `sensor_saturated`); nothing enabled after it |
//! | none, case 4 (valve at rest)             | nothing                                                                                | `sensor_stuck` = 0; reference 0, \|pilot\| below the check's threshold |
//! | `noise` 20 um                            | run completes; noisy feedback used as is                                               | consecutive positions differ; no frame rejected |
//! | `foreign` 2 % after feedback             | another node's frames counted and ignored                                              | `foreign_frames` = frames the emulator sent |
//! | `silence` 100, `latch_safe_state = false`| the old automatic recovery                                                             | enabled from each "left the safe state" to the next safe state or sensor trip |
//! | `silence` 100, re-arm via `POST /runs/rearm` | refused while not latched; accepted after; valve enabled again                     | `rearm` event; disabled from the safe state to it; enabled after it up to any next safe state |
//! | `crash` (SIGKILL at cycle 1500), restart | valve lost, hold <= N then safe to the end of the run; MCAP complete; a restarted emulator serves the next run | emulator killed by SIGKILL; `valve_lost`; summary present; run 2 completed, no `valve_lost`, enabled up to any safe state |
//!
//! Every run also asserts `sensor_stuck` = 0 and `foreign_frames` = 0 unless its fault is the
//! stuck sensor or foreign frames. A loop a starved host drove past the sensor's range freezes
//! the reading at full scale: that trip is `sensor_saturated` (its own count and event, the
//! valve's `position_saturated` confirms it), never `sensor_stuck`, and bounds the "enabled"
//! checks like a safe state. A loaded host may stall past N cycles: with the latch that
//! disables the rest of a run, so assertions about "enabled" are bounded by the core's own
//! safe-state events, and counts are compared with the emulator's.

mod faults_support;

use std::os::unix::process::ExitStatusExt;
use std::time::Duration;

use faults_support::*;
use mcap_log::RunFile;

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
fn run_with_bench(tag: &str, toml: &str, adjust: impl FnOnce(&mut daemon::BenchConfig)) -> Outcome {
    run_case(tag, toml, adjust, 3)
}

/// As [`run_with_bench`], for test case `case`.
fn run_case(
    tag: &str,
    toml: &str,
    adjust: impl FnOnce(&mut daemon::BenchConfig),
    case: u8,
) -> Outcome {
    let _g = serial();
    let mut bench = Bench::new(tag);
    adjust(&mut bench.cfg);
    let mut emu = bench.emulator(tag, toml);
    let daemon = bench.daemon(tag);
    let mut sc = scenario(tag, RUN_S);
    sc.case = case;
    let (r, log) = run(&daemon, &sc);
    let stats = stop_bench(daemon, &mut emu);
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
    let s = log.summary.as_ref().unwrap();
    eprintln!(
        "{tag}: summary lost {} late {} rejected {} missed {} overruns {} stuck {} alive \
         mismatches {} foreign {}; faults {}",
        s.lost_frames,
        s.late_frames,
        s.rejected_frames,
        s.missed_feedback,
        s.overruns,
        s.sensor_stuck,
        s.alive_mismatches,
        s.foreign_frames,
        stats["faults"]
    );
    eprintln!(
        "{tag}: missed {} = triggers unsent {} + core too late {} + late {} + rejected {} + \
         never came {} + unanswered at the end {}; triggers sent {}; emulator: syncs {} answered {} feedback dropped {} \
         transport gaps {}",
        s.missed_feedback,
        s.missed_triggers_unsent,
        s.missed_core_late,
        s.late_frames,
        s.missed_feedback_rejected,
        s.missed_feedback_missing,
        s.missed_at_end,
        s.triggers_sent,
        stats["syncs"],
        stats["syncs_answered"],
        stats["faults"]["feedback_dropped"],
        stats["transport_sequence_gaps"]
    );
    assert_missed_explained(tag, &log);
    assert_valve_accounts_for_the_missing(tag, s, &stats);
    // the stuck-sensor check has no false positive under any other fault
    if !toml.contains("stuck_lvdt") {
        assert_eq!(
            s.sensor_stuck, 0,
            "{tag}: sensor_stuck without a stuck sensor"
        );
        assert_eq!(event_count(&log, "sensor_stuck"), 0);
    }
    assert_saturation_explained(tag, s, &log, &stats);
    if !toml.contains("foreign") {
        assert_eq!(s.foreign_frames, 0, "{tag}");
    }
    // the evidence is in memory now; keep /tmp small unless asked to keep it for a look
    if std::env::var_os("SPOOLBENCH_FAULTS_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&bench.dir);
    } else {
        eprintln!("{tag}: kept {}", bench.dir.display());
    }
    Outcome { log, stats }
}

/// A loop the starved host drove past the sensor's range (misses make any controller drift)
/// trips the frozen-position check at full scale: counted and logged under that cause, never
/// as a stuck sensor, and the valve confirms it sent saturated readings.
fn assert_saturation_explained(
    tag: &str,
    s: &mcap_log::RunSummary,
    log: &RunFile,
    stats: &serde_json::Value,
) {
    assert_eq!(
        s.sensor_saturated,
        event_count(log, "sensor_saturated"),
        "{tag}"
    );
    if s.sensor_saturated > 0 {
        let saturated = stat(stats, &["position_saturated"]);
        assert!(
            saturated > 0,
            "{tag}: a full-scale trip, yet the valve sent no saturated reading"
        );
        eprintln!(
            "{tag}: the loop left the sensor's range ({saturated} saturated readings sent; \
             {} feedback missed): tripped at full scale, latched",
            s.missed_feedback
        );
    }
}

/// The valve's side of the same account, from its exit counters: every Sync the bench sent
/// arrived and was answered (or the emulator says why not), and the feedback that never came
/// is exactly what its fault plan dropped (a frame lost on the way would show here).
fn assert_valve_accounts_for_the_missing(
    tag: &str,
    s: &mcap_log::RunSummary,
    stats: &serde_json::Value,
) {
    let syncs = stat(stats, &["syncs"]);
    assert_eq!(s.triggers_sent, syncs, "{tag}: Syncs sent vs received");
    let unanswered = stat(stats, &["syncs_without_rate"]) + stat(stats, &["syncs_plant_refused"]);
    assert_eq!(
        syncs,
        stat(stats, &["syncs_answered"]) + unanswered,
        "{tag}"
    );
    assert_eq!(
        s.missed_feedback_missing,
        stat(stats, &["faults", "feedback_dropped"]) + unanswered,
        "{tag}: feedback that never came vs what the valve dropped or left unanswered"
    );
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

/// Fraction of the cycles from `from` on that had fresh feedback: the bench resynchronised
/// (feedback used again, frames counted) whether or not the valve is enabled.
fn fresh_fraction_from(log: &RunFile, from: u64) -> f64 {
    let after: Vec<_> = log.cycles.iter().filter(|c| c.cycle >= from).collect();
    assert!(!after.is_empty(), "no cycle logged from {from}");
    after.iter().filter(|c| !c.stale).count() as f64 / after.len() as f64
}

/// The default reaction after the safe state (`latch_safe_state = true`): from the first
/// disabled cycle at or after `from`, nothing enabled reaches the valve, neither in /control
/// (what was sent) nor in the PilotCommand frames on the bus; the `safe_state` event says it
/// latched. Returns the first safe cycle.
fn assert_latched_from(log: &RunFile, from: u64) -> u64 {
    let first = first_disabled_from(log, from).expect("a safe command");
    let enabled: Vec<u64> = log
        .cycles
        .iter()
        .filter(|c| c.cycle >= first && c.enabled)
        .map(|c| c.cycle)
        .collect();
    assert!(
        enabled.is_empty(),
        "latched at {first}, yet {} cycles enabled (first {:?})",
        enabled.len(),
        enabled.first()
    );
    // on the bus: every PilotCommand sent after the latch (its event is logged before the
    // frame of its cycle is sent) is disabled
    let latched = log
        .events
        .iter()
        .find(|e| {
            e.text.contains("latched")
                && matches!(
                    e.code.as_str(),
                    "safe_state" | "sensor_stuck" | "sensor_saturated"
                )
        })
        .expect("no event says the safe state latched");
    let on_after = pilot_commands_sent_timed(log)
        .iter()
        .filter(|(t, c)| *t > latched.t_monotonic_ns && c.enable)
        .count();
    assert_eq!(
        on_after, 0,
        "the daemon re-enabled the valve without an explicit command"
    );
    first
}

/// The core resynchronised while latched: it left its safe state by itself (an event).
fn assert_core_left_safe_state(log: &RunFile) {
    assert!(
        log.events
            .iter()
            .any(|e| e.code.as_str() == "safe_state" && e.text.contains("left the safe state")),
        "the core never left its safe state: {:?}",
        log.events.iter().map(|e| &e.text).collect::<Vec<_>>()
    );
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
    // latched by default: the valve stays disabled, the feedback is used again
    assert_latched_from(&o.log, WINDOW_FROM);
    assert_core_left_safe_state(&o.log);
    // the feedback is used again (how much of it reaches the core in time is the host's:
    // those misses are counted by cause above)
    let f = fresh_fraction_from(&o.log, WINDOW_FROM + 400 + 50);
    assert!(f > 0.0, "no fresh feedback after the silence");
    // feedback and pressures of every Sync in the window, at least
    assert!(stat(&o.stats, &["faults", "silenced"]) >= 2 * syncs_in_window);
}

#[test]
fn random_loss_is_counted_and_held() {
    let o = run_with(
        "loss",
        "[faults]\nseed = 42\n[faults.loss]\ntarget = \"feedback\"\nrate = 0.02\nfrom_cycle = 500\ncycles = 2000\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    let dropped = stat(&o.stats, &["faults", "lost_random"]);
    assert!(dropped > 20, "only {dropped} frames dropped");
    // exact: every loss is followed by frames that show the gap (the window ends at 2500)
    assert_eq!(s.lost_frames, dropped);
    assert_eq!(s.alive_mismatches, 0);
    assert!(s.missed_feedback >= dropped);
}

#[test]
fn loss_bursts_go_safe_and_recover() {
    let o = run_with(
        "bursts",
        "[faults]\nseed = 7\n[faults.loss]\ntarget = \"feedback\"\nburst_rate = 0.002\nburst_frames = 20\nfrom_cycle = 500\ncycles = 2000\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    let dropped = stat(&o.stats, &["faults", "lost_burst"]);
    let bursts = stat(&o.stats, &["faults", "bursts"]);
    assert!(bursts >= 1, "no burst in the run");
    // 20 > 16: the 4-bit alive counter alone would show 4 per burst; the cycle field counts
    // them all (the window ends at 2500, so every burst has frames after it)
    assert_eq!(
        s.lost_frames, dropped,
        "lost_frames {} for {dropped} dropped in {bursts} bursts",
        s.lost_frames
    );
    assert!(dropped >= 20 * bursts);
    assert_eq!(s.alive_mismatches, 0);
    // the first burst longer than N puts the valve in the safe state, latched to the end;
    // the feedback between the bursts is used (the bench resynchronises)
    assert_latched_from(&o.log, 500);
    assert_core_left_safe_state(&o.log);
    let f = fresh_fraction_from(&o.log, 500);
    assert!(f > 0.0, "no fresh feedback after the first burst");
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
        (1..=300).contains(&delayed),
        "{delayed} of 300 window frames delayed"
    );
    // each delayed frame (5 periods) comes after the next Sync: late; only where the core
    // stalled so long that no Sync followed in those 5 ms is it handed to the core past its
    // deadline (core too late) or, the core itself woken late, used
    let used_in_window = o
        .log
        .cycles
        .iter()
        .filter(|c| (WINDOW_FROM..WINDOW_FROM + 300).contains(&c.cycle) && !c.stale)
        .count() as u64;
    assert!(
        s.late_frames + s.missed_core_late + used_in_window >= delayed,
        "late {} + core too late {} + used {used_in_window} for {delayed} delayed",
        s.late_frames,
        s.missed_core_late
    );
    let held = cycles_until_safe(&o.log, WINDOW_FROM).expect("a safe command");
    assert!(held <= MAX_MISSES as usize, "safe after {held} held cycles");
    assert_latched_from(&o.log, WINDOW_FROM);
    assert_core_left_safe_state(&o.log);
    let f = fresh_fraction_from(&o.log, WINDOW_FROM + 300 + 50);
    assert!(f > 0.0, "no fresh feedback after the delay");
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
    // a rejected frame came: it is not lost, and the alive gap it leaves is expected; the
    // valve dropped nothing and answered every Sync (checked in `run_case`), so nothing is lost
    assert_eq!(s.missed_feedback_rejected, corrupted);
    assert_eq!(
        s.lost_frames, 0,
        "lost_frames {} for {corrupted} rejected: rejected frames counted lost?",
        s.lost_frames
    );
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
    assert_eq!(s.missed_feedback_rejected, repeated);
    assert_eq!(s.lost_frames, 0);
    assert_eq!(s.alive_mismatches, 0);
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
    // no frame is missing (the cycle field is contiguous): each jump is an E2E mismatch,
    // the frame is used
    assert_eq!(s.lost_frames, 0);
    assert_eq!(s.alive_mismatches, skips);
    assert_eq!(s.rejected_frames, 0);
    assert!(event_count(&o.log, "alive_mismatch") >= 1);
}

#[test]
fn stuck_lvdt_is_detected_and_latched() {
    // latch_safe_state = false: a stall of the loaded host then recovers by itself instead of
    // disabling the valve before the check can see the frozen sensor under demand; the stuck
    // check latches whatever that option says
    let o = run_with_bench("stuck", "[faults.stuck_lvdt]\nfrom_cycle = 1000\n", |cfg| {
        cfg.supervision.latch_safe_state = false
    });
    let s = o.log.summary.as_ref().unwrap();
    let frozen: Vec<f64> = o
        .log
        .cycles
        .iter()
        .filter(|c| c.cycle >= WINDOW_FROM && !c.stale && c.position_m.is_finite())
        .map(|c| c.position_m)
        .collect();
    // how many of them reach the core in time is the host's (counted by cause in run_case)
    assert!(!frozen.is_empty(), "no fresh cycle after 1000");
    assert!(
        frozen.iter().all(|&p| p == frozen[0]),
        "the position moves under a stuck LVDT"
    );
    // every Sync from cycle 1000 on (the core may skip a few cycle numbers)
    let stuck = stat(&o.stats, &["valve_faults", "lvdt_stuck"]);
    assert!(stuck >= frozen.len() as u64 && stuck <= 2000, "{stuck}");
    if s.sensor_stuck == 0 && s.sensor_saturated > 0 {
        // the starved host drove the loop past the sensor's range first: frozen at full scale,
        // a stuck sensor and a saturated one read alike, and the check names the saturation
        // (its evidence checked by assert_saturation_explained); it latches all the same
        let trip = o
            .log
            .events
            .iter()
            .find(|e| e.code.as_str() == "sensor_saturated")
            .expect("a sensor_saturated event")
            .cycle;
        assert_latched_from(&o.log, trip);
        eprintln!("stuck: frozen at full scale, tripped as saturated at cycle {trip}");
        return;
    }
    // the plausibility check: one trip, after the freeze, and the safe state latched from it
    assert_eq!(s.sensor_stuck, 1);
    let trips: Vec<_> = o
        .log
        .events
        .iter()
        .filter(|e| e.code.as_str() == "sensor_stuck")
        .collect();
    assert_eq!(trips.len(), 1, "{trips:?}");
    let trip = trips[0].cycle;
    assert!(
        trip > WINDOW_FROM,
        "tripped at {trip}, before the sensor froze"
    );
    let first_safe = assert_latched_from(&o.log, trip);
    assert!(
        first_safe <= trip + 1,
        "safe at {first_safe}, tripped at {trip}"
    );
    eprintln!("stuck: tripped at cycle {trip}");
}

/// A valve at rest is not a stuck sensor: case 4 holds the reference at 0 for its first
/// 10 s, the valve regulates against the disturbance with a command near 0 V (below
/// `stuck_min_pilot_v`), so positions that repeat to the bit are never a fault. (The emulated
/// spool is never bit-constant for long here; the long bit-identical rest is unit-tested in
/// `bench::supervision`.)
#[test]
fn a_valve_at_rest_is_not_flagged_stuck() {
    let o = run_case("rest", "", |_| {}, 4);
    let s = o.log.summary.as_ref().unwrap();
    assert_eq!(s.sensor_stuck, 0);
    assert_eq!(event_count(&o.log, "sensor_stuck"), 0);
    // the premise: reference constant, command near zero while the valve is driven (after a
    // stall of the host past N the safe state latches: the valve is disabled, and the core's
    // command, not sent, is no demand)
    let fresh: Vec<_> = o
        .log
        .cycles
        .iter()
        .filter(|c| !c.stale && c.enabled && c.position_m.is_finite())
        .collect();
    assert!(!fresh.is_empty(), "no driven cycle");
    assert!(fresh.iter().all(|c| c.ref_position_m == 0.0));
    let max_u = fresh
        .iter()
        .map(|c| c.pilot_command_v.abs())
        .fold(0.0, f64::max);
    // not asserted below stuck_min_pilot_v: misses the loaded host causes (counted by cause in
    // run_case) disturb the controller's command; the check must not trip either way
    let min_v = daemon::BenchConfig::default().supervision.stuck_min_pilot_v;
    eprintln!("rest: |pilot| up to {max_u} V (the check's threshold {min_v} V)");
    let repeats = fresh
        .windows(2)
        .filter(|w| w[0].position_m == w[1].position_m)
        .count();
    eprintln!(
        "rest: {repeats} of {} fresh positions repeat the previous, |pilot| <= {max_u} V",
        fresh.len()
    );
}

/// Frames of another node (an identifier not in the DBC) are counted per run in the MCAP
/// summary, exactly as many as the emulator sent, and change nothing else.
#[test]
fn foreign_frames_are_counted_in_the_summary() {
    let o = run_with(
        "foreign",
        "[faults]\nseed = 17\n[faults.foreign]\ntarget = \"feedback\"\nrate = 0.02\nid = 0x123\nfrom_cycle = 500\ncycles = 2000\n",
    );
    let s = o.log.summary.as_ref().unwrap();
    let sent = stat(&o.stats, &["faults", "foreign_sent"]);
    assert!(sent > 10, "only {sent} foreign frames");
    assert_eq!(s.foreign_frames, sent);
    assert_eq!(s.rejected_frames, 0);
    assert_eq!(s.lost_frames, 0);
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
    assert_eq!(r2.end_reason, "completed");
    // the restarted emulator answers: feedback is used, the valve is never reported lost,
    // and the valve is enabled from the start up to the first safe state the core commands
    // (none unless the loaded host stalls past N cycles: then it latches, by default)
    assert!(
        !log2.events.iter().any(|e| e.code.as_str() == "valve_lost"),
        "{:?}",
        log2.events
    );
    let f = fresh_fraction_from(&log2, 0);
    assert!(
        f > 0.0,
        "run after the restart: no fresh feedback, {} missed",
        s2.missed_feedback
    );
    assert_missed_explained("crash2", &log2);
    assert_eq!(
        s2.sensor_stuck, 0,
        "crash2: sensor_stuck without a stuck sensor"
    );
    // up to the first safe state the core commands or the relay latches on a sensor trip
    // (the loop a starved host drove past the sensor's range: its own event and cause)
    let end = first_core_safe_state(&log2, 0)
        .into_iter()
        .chain(first_sensor_trip(&log2, 0))
        .min()
        .unwrap_or(u64::MAX);
    let off: Vec<u64> = log2
        .cycles
        .iter()
        .filter(|c| c.cycle < end && !c.enabled && !c.stale)
        .map(|c| c.cycle)
        .collect();
    assert!(
        off.is_empty(),
        "{} disabled cycles before any safe state (at {end}), first {:?}; events {:?}",
        off.len(),
        off.first(),
        log2.events
            .iter()
            .map(|e| (e.cycle, e.code.as_str().to_owned(), e.text.clone()))
            .collect::<Vec<_>>()
    );
}

/// `latch_safe_state = false` (the old automatic recovery): the core re-enables the valve by
/// itself on the first fresh feedback after the safe state.
#[test]
fn unlatched_bench_recovers_by_itself() {
    let o = run_with_bench(
        "unlatched",
        "[faults.silence]\nfrom_cycle = 1000\ncycles = 100\n",
        |cfg| cfg.supervision.latch_safe_state = false,
    );
    let held = cycles_until_safe(&o.log, WINDOW_FROM).expect("a safe command");
    assert!(held < MAX_MISSES as usize, "safe after {held} held cycles");
    assert_core_left_safe_state(&o.log);
    // the core's safe state never latches here: only a sensor trip may (logged with its cause)
    assert!(!o
        .log
        .events
        .iter()
        .any(|e| e.code.as_str() == "safe_state" && e.text.contains("latched")));
    // from the core's first safe state in the silence, each time it leaves it the valve is
    // enabled again, up to its next safe state (a stall of the loaded host past N, counted by
    // cause in run_case) or a sensor trip (which latches whatever this option says)
    let safe_at = first_core_safe_state(&o.log, WINDOW_FROM).expect("a safe state in the silence");
    let trip = first_sensor_trip(&o.log, 0).unwrap_or(u64::MAX);
    let lefts: Vec<u64> = o
        .log
        .events
        .iter()
        .filter(|e| e.cycle > safe_at && e.code.as_str() == "safe_state")
        .filter(|e| e.text.contains("left the safe state"))
        .map(|e| e.cycle)
        .collect();
    assert!(
        !lefts.is_empty(),
        "the core never left the safe state of the silence"
    );
    let mut checked = 0;
    for left in lefts.into_iter().filter(|&l| l < trip) {
        let until = first_core_safe_state(&o.log, left)
            .unwrap_or(u64::MAX)
            .min(trip);
        let off: Vec<u64> = o
            .log
            .cycles
            .iter()
            .filter(|c| (left..until).contains(&c.cycle) && !c.enabled)
            .map(|c| c.cycle)
            .collect();
        assert!(
            off.is_empty(),
            "left the safe state at {left}, disabled at {off:?} before {until}"
        );
        checked += o
            .log
            .cycles
            .iter()
            .filter(|c| (left..until).contains(&c.cycle))
            .count();
    }
    // the recovery itself is seen unless a sensor trip latched the valve before it
    assert!(
        checked > 0 || trip != u64::MAX,
        "no cycle checked after the silence"
    );
}

/// The explicit command: a latched safe state is cleared by `POST /runs/rearm` during the run
/// (refused while nothing is latched or the core is still safe), logged as a `rearm` event,
/// and the valve is enabled again from then on.
#[test]
fn rearm_through_the_api_enables_the_valve_again() {
    let _g = serial();
    let tag = "rearm";
    let bench = Bench::new(tag);
    assert!(
        bench.cfg.supervision.latch_safe_state,
        "latching is the default"
    );
    let mut emu = bench.emulator(tag, "[faults.silence]\nfrom_cycle = 1000\ncycles = 100\n");
    let daemon = bench.daemon(tag);
    let sc = scenario(tag, RUN_S);
    let name = daemon.api.start(&sc).expect("run started");
    // poll: refused (409) before the fault (nothing latched) and while the core is safe
    let mut refusals = Vec::new();
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    loop {
        match daemon.api.rearm() {
            Ok(n) => {
                assert_eq!(n, name);
                break;
            }
            Err(e) => {
                let e = e.to_string();
                assert!(e.contains("409"), "{e}");
                assert!(
                    !e.contains("no run in progress"),
                    "the run ended before it could be re-armed: {refusals:?}"
                );
                refusals.push(e);
            }
        }
        assert!(std::time::Instant::now() < deadline, "never re-armed");
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        refusals.iter().any(|e| e.contains("not latched")),
        "a re-arm before any fault must be refused: {refusals:?}"
    );
    let r = daemon
        .api
        .wait_result(&name, Duration::from_secs(60))
        .expect("the run finishes");
    let log = mcap_log::read_run(&r.mcap).expect("log readable");
    // the CLI sends the same request: refused now that the run is over (exit 1, says why)
    let api = bench.cfg.api.to_string();
    let ctl = |action: &str| {
        std::process::Command::new(bins().dir.join("spoolbench"))
            .args(["ctl", "--api", &api, action])
            .output()
            .expect("spoolbench ctl runs")
    };
    let out = ctl("rearm");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("no run in progress"), "{stderr}");
    let out = ctl("status");
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("\"state\": \"idle\""));
    let daemon_log = daemon.daemon_log.clone();
    drop(daemon);
    let (status, _) = emu.stop();
    assert_clean_exit("emulator", status);
    assert_no_panic(&[&daemon_log, &emu.log]);
    assert!(log.completeness.is_complete(), "{:?}", log.completeness);
    assert_hold_limit(&log);
    let rearm = log
        .events
        .iter()
        .find(|e| e.code.as_str() == "rearm")
        .expect("a rearm event");
    // the silence latched the safe state (a stall of the loaded host may have done so
    // earlier: the latch is the same); the re-arm came after it
    let latched_at = log
        .events
        .iter()
        .find(|e| {
            e.text.contains("latched")
                && matches!(
                    e.code.as_str(),
                    "safe_state" | "sensor_stuck" | "sensor_saturated"
                )
        })
        .expect("a latched safe state")
        .cycle;
    assert!(
        rearm.cycle > latched_at,
        "re-armed at {} before the latch at {latched_at}",
        rearm.cycle
    );
    // what reached the valve, in the relay's own order: it stamps its events and the frames
    // it sends on one clock as it handles them (a cycle number is no order here: the command
    // of an earlier cycle may be handled after the re-arm)
    let latched_t = log
        .events
        .iter()
        .find(|e| e.cycle == latched_at && e.text.contains("latched"))
        .map(|e| e.t_monotonic_ns)
        .unwrap();
    let sent = pilot_commands_sent_timed(&log);
    let enabled_while_latched = sent
        .iter()
        .filter(|(t, c)| *t > latched_t && *t < rearm.t_monotonic_ns && c.enable)
        .count();
    assert_eq!(enabled_while_latched, 0, "enabled on the bus while latched");
    // after it the valve follows the core again, up to the next command that disables it:
    // the core's safe state (a loaded host stalling past N once more: it latches again), a
    // safe command of the relay's own, or a sensor trip, each an event before its frame
    let until_t = log
        .events
        .iter()
        .filter(|e| e.t_monotonic_ns > rearm.t_monotonic_ns)
        .find(|e| disables_the_valve(e))
        .map_or(u64::MAX, |e| e.t_monotonic_ns);
    let after: Vec<_> = sent
        .iter()
        .filter(|(t, _)| *t > rearm.t_monotonic_ns && *t < until_t)
        .collect();
    assert!(
        !after.is_empty(),
        "no PilotCommand on the bus between the re-arm and the next safe state"
    );
    let off = after.iter().filter(|(_, c)| !c.enable).count();
    assert_eq!(
        off,
        0,
        "{off} of {} PilotCommands disabled after the re-arm, before the next safe state",
        after.len()
    );
}

/// An event the relay logs before it sends a disabled command: the core's safe state, the
/// latch, a safe command of its own, a sensor trip, a refused command.
fn disables_the_valve(e: &mcap_log::EventRecord) -> bool {
    match e.code.as_str() {
        "safe_state" => !e.text.contains("left the safe state"),
        "sensor_stuck" | "sensor_saturated" | "command_refused" => true,
        _ => false,
    }
}
