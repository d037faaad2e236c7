//! One safe state for the whole valve: on a real 2-axis bench (emulator with two spools,
//! daemon, core; our 2-axis frames over UDP loopback; case 3 on both, C1-pred on `hp`, C1-qs on
//! `lp`, 1 kHz, 3 s) the emulator freezes the LVDT of `lp` (axis 1) only, from cycle 300. Read back
//! from the run's MCAP (events, counts, /control of both axes, the frames sent) and the
//! emulator's exit counters: the stuck-sensor check trips once, on axis 1, and from then on
//! BOTH spools are disabled, in the log and on the bus, while `hp`'s sensor never froze.
//!
//! Why one safe state: the spools are cores of one valve with one enable (one Enable bit in
//! `PilotCommand2`), metering one load port; a valve with one loop lost cannot meter the port
//! the other is closing on, so the bench disables the valve (rt-core/src/rt/axes.rs for the
//! core's safe state after misses, daemon/src/relay/forward.rs for the latch).
//!
//! Then both LVDTs frozen (an array of two `stuck_lvdt`, one per spool, in windows of their own):
//! each spool reads one position from its freeze on, and the valve is put safe all the same.

mod faults_support;

use faults_support::*;
use mcap_log::{CycleRecord, RunFile};

const RUN_S: f64 = 3.0;
/// On the rising slope of case 3's sine, away from the reference's peak: a frozen sensor then
/// trips the check within ~55 ms (at the peak it took 650 cycles: docs/faults.md).
const FREEZE_FROM: u64 = 300;
/// Runs tried: a loaded host may starve a loop past the sensor's range first (a
/// `sensor_saturated` trip, which latches the valve before the stuck sensor can be seen).
const ATTEMPTS: usize = 3;

/// The `PilotCommand2` frames the daemon sent, with their send times.
fn pilot_commands2_sent(log: &RunFile) -> Vec<(u64, can_protocol::PilotCommand2)> {
    use can_protocol::{decode_unchecked, CanFrame, CanId, Message};
    log.frames
        .iter()
        .filter(|f| f.direction == mcap_log::Direction::Tx && !f.extended)
        .filter(|f| f.id == u32::from(can_protocol::spec::PILOT_COMMAND2_ID))
        .filter_map(|f| {
            let frame = CanFrame::new_data(CanId::Standard(f.id as u16), f.data()).ok()?;
            match decode_unchecked(&frame) {
                Ok((Message::PilotCommand2(c), _)) => Some((f.t_monotonic_ns, c)),
                _ => None,
            }
        })
        .collect()
}

/// The fresh (measured) positions of `recs` from cycle `from` up to (not including) `to`.
fn fresh_positions(recs: &[CycleRecord], from: u64, to: u64) -> Vec<f64> {
    recs.iter()
        .filter(|c| (from..to).contains(&c.cycle) && !c.stale && c.position_m.is_finite())
        .map(|c| c.position_m)
        .collect()
}

#[test]
fn a_stuck_lvdt_on_lp_only_puts_both_spools_safe() {
    for attempt in 1..=ATTEMPTS {
        if one_run(&format!("lp-stuck-{attempt}"), attempt == ATTEMPTS) {
            return;
        }
    }
}

/// One run; false (when not `last`) if the host starved a loop past the sensor's range before
/// the frozen sensor tripped the check: that trip's cause is confirmed by the valve's own count
/// of saturated readings, and the run proves nothing about `lp`'s fault.
fn one_run(tag: &str, last: bool) -> bool {
    let _g = serial();
    let bench = two_spool_bench(tag);
    let toml = format!("axes = 2\n[faults.stuck_lvdt]\nfrom_cycle = {FREEZE_FROM}\naxis = 1\n");
    let (log, stats) = two_spool_run(&bench, tag, &toml);
    let s = log.summary.as_ref().unwrap();
    let (hp, lp) = (&log.cycles, &log.other_axes);

    // the valve froze lp's sensor only: its counters per spool say so
    let on = |axis: usize| stuck_frames(&stats, axis);
    assert_eq!(on(0), 0, "hp's LVDT was frozen");
    assert_eq!(on(1), stat(&stats, &["valve_faults", "lvdt_stuck"]));
    assert!(on(1) > 0);

    if s.sensor_saturated > 0 && !last {
        return saturated_first(tag, &bench, &stats);
    }
    // one trip, of axis 1, after the freeze
    assert_eq!(
        (s.sensor_stuck, s.sensor_saturated),
        (1, 0),
        "{:?}",
        log.events
    );
    let trips: Vec<_> = log
        .events
        .iter()
        .filter(|e| e.code.as_str() == "sensor_stuck")
        .collect();
    assert_eq!(trips.len(), 1, "{trips:?}");
    let trip = trips[0];
    assert!(trip.text.starts_with("axis 1: "), "{}", trip.text);
    assert!(trip.text.contains("latched"), "{}", trip.text);
    assert!(trip.cycle > FREEZE_FROM, "tripped at {}", trip.cycle);

    // lp read the same position from the freeze on; hp's sensor went on measuring
    // from the cycle after the freeze's: the record of cycle 300 was seen to carry either the
    // frozen reading or the one before it (not explained yet; see the branch's report)
    let lp_frozen = fresh_positions(lp, FREEZE_FROM + 1, u64::MAX);
    assert!(
        !lp_frozen.is_empty(),
        "no fresh lp cycle after {FREEZE_FROM}"
    );
    let moved: Vec<(u64, f64)> = lp
        .iter()
        .filter(|c| c.cycle > FREEZE_FROM && !c.stale && c.position_m.is_finite())
        .filter(|c| c.position_m != lp_frozen[0])
        .map(|c| (c.cycle, c.position_m))
        .collect();
    assert!(
        moved.is_empty(),
        "lp moves from {}: {moved:?}",
        lp_frozen[0]
    );
    let hp_live = fresh_positions(hp, FREEZE_FROM, trip.cycle);
    assert!(
        hp_live.windows(2).any(|w| w[0] != w[1]),
        "hp's position did not move between the freeze and the trip: {hp_live:?}"
    );

    // both spools safe from the trip on: every record of either axis disabled (the command of
    // the trip's cycle may have gone out before the check saw it)...
    for (name, recs) in [("hp", hp), ("lp", lp)] {
        let enabled: Vec<u64> = recs
            .iter()
            .filter(|c| c.cycle > trip.cycle && c.enabled)
            .map(|c| c.cycle)
            .collect();
        assert!(
            enabled.is_empty(),
            "{name} enabled after lp's trip at {}: {} cycles, first {:?}",
            trip.cycle,
            enabled.len(),
            enabled.first()
        );
        assert!(
            recs.iter().any(|c| c.cycle > trip.cycle),
            "{name}: no cycle after the trip"
        );
    }
    // ...and on the bus: every PilotCommand2 sent after the trip's event disables the valve
    // with both pilots at 0 V
    let sent = pilot_commands2_sent(&log);
    let after: Vec<_> = sent
        .iter()
        .filter(|(t, _)| *t > trip.t_monotonic_ns)
        .collect();
    assert!(!after.is_empty(), "no command sent after the trip");
    let live: Vec<_> = after
        .iter()
        .filter(|(_, c)| c.enable || c.pilot_raw != [0, 0])
        .collect();
    assert!(live.is_empty(), "commands after the trip: {live:?}");
    // before the freeze the valve was driven on both spools
    assert!(sent
        .iter()
        .any(|(_, c)| c.enable && c.pilot_raw[0] != 0 && c.pilot_raw[1] != 0));
    eprintln!(
        "{tag}: lp tripped at cycle {}; {} commands after it, all disabled at 0 V",
        trip.cycle,
        after.len()
    );
    if std::env::var_os("SPOOLBENCH_FAULTS_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&bench.dir);
    }
    true
}

/// A loopback bench with two axes, `hp` (slot 0) and `lp` (slot 1).
fn two_spool_bench(tag: &str) -> Bench {
    let mut bench = Bench::new(tag);
    bench.cfg.axes = spool_axes();
    // as faults_matrix's stuck test: a stall of the loaded host then recovers by itself
    // instead of disabling the valve before the check sees the frozen sensor under demand;
    // the stuck check latches whatever this option says
    bench.cfg.supervision.latch_safe_state = false;
    bench
}

/// One run of the 2-spool emulator of `emulator_toml` (C1-pred on `hp`, C1-qs on `lp`): its
/// complete log and the emulator's exit counters, once nothing panicked and the run ended.
fn two_spool_run(bench: &Bench, tag: &str, emulator_toml: &str) -> (RunFile, serde_json::Value) {
    let mut emu = bench.emulator(tag, emulator_toml);
    let daemon = bench.daemon(tag);
    let mut sc = scenario(tag, RUN_S);
    sc.axes = spool_scenario_axes();
    let (r, log) = run(&daemon, &sc);
    let stats = stop_bench(daemon, &mut emu);
    assert!(
        log.summary.is_some() && log.completeness.is_complete(),
        "log incomplete: {:?}",
        log.completeness
    );
    assert!(!r.end_reason.starts_with("error"), "{}", r.end_reason);
    assert_missed_explained(tag, &log);
    let (hp, lp) = (&log.cycles, &log.other_axes);
    assert!(hp.iter().all(|c| c.axis == 0) && lp.iter().all(|c| c.axis == 1));
    assert_eq!(hp.len(), lp.len(), "one record per axis per cycle");
    (log, stats)
}

/// Feedback frames the emulator sent with spool `axis`'s position frozen.
fn stuck_frames(stats: &serde_json::Value, axis: usize) -> u64 {
    stats["valve_faults"]["by_axis"][axis]["lvdt_stuck"]
        .as_u64()
        .unwrap_or_else(|| panic!("no per-spool counters: {stats}"))
}

/// A full-scale trip came first (the host starved a loop): checked against the valve's own
/// count of saturated readings; false, to run again.
fn saturated_first(tag: &str, bench: &Bench, stats: &serde_json::Value) -> bool {
    let by_axis = &stats["position_saturated_by_axis"];
    assert!(
        by_axis
            .as_array()
            .is_some_and(|a| a.iter().any(|n| n.as_u64() > Some(0))),
        "{tag}: a full-scale trip, yet the valve sent no saturated reading: {stats}"
    );
    eprintln!("{tag}: a loop left the sensor's range first (host starved it): run again");
    let _ = std::fs::remove_dir_all(&bench.dir);
    false
}

/// `lp`'s LVDT freezes this many cycles after `hp`'s: two windows, not one.
const LP_LATER_CYCLES: u64 = 20;

#[test]
fn both_lvdts_stuck_freeze_both_spools_and_put_the_valve_safe() {
    for attempt in 1..=ATTEMPTS {
        if both_stuck_run(&format!("both-stuck-{attempt}"), attempt == ATTEMPTS) {
            return;
        }
    }
}

fn both_stuck_run(tag: &str, last: bool) -> bool {
    let _g = serial();
    let bench = two_spool_bench(tag);
    let lp_from = FREEZE_FROM + LP_LATER_CYCLES;
    let toml = format!(
        "axes = 2\n[[faults.stuck_lvdt]]\nfrom_cycle = {FREEZE_FROM}\naxis = 0\n\
         [[faults.stuck_lvdt]]\nfrom_cycle = {lp_from}\naxis = 1\n"
    );
    let (log, stats) = two_spool_run(&bench, tag, &toml);
    let s = log.summary.as_ref().unwrap();

    // both sensors frozen, hp's first: every frame with a frozen spool has hp's frozen
    let (hp_stuck, lp_stuck) = (stuck_frames(&stats, 0), stuck_frames(&stats, 1));
    assert_eq!(hp_stuck, stat(&stats, &["valve_faults", "lvdt_stuck"]));
    assert!(0 < lp_stuck && lp_stuck < hp_stuck, "{hp_stuck} {lp_stuck}");
    if s.sensor_saturated > 0 && !last {
        return saturated_first(tag, &bench, &stats);
    }
    let trip = log
        .events
        .iter()
        .find(|e| e.code.as_str() == "sensor_stuck")
        .unwrap_or_else(|| panic!("no sensor_stuck trip: {:?}", log.events));
    assert!(trip.cycle > FREEZE_FROM, "tripped at {}", trip.cycle);
    assert!(trip.text.contains("latched"), "{}", trip.text);
    // each spool read one position from the cycle after its freeze on (see one_run)
    for (name, recs, from) in [
        ("hp", &log.cycles, FREEZE_FROM),
        ("lp", &log.other_axes, lp_from),
    ] {
        let frozen = fresh_positions(recs, from + 1, u64::MAX);
        assert!(!frozen.is_empty(), "{name}: no fresh cycle after {from}");
        assert!(
            frozen.iter().all(|&p| p == frozen[0]),
            "{name} moved: {frozen:?}"
        );
        let enabled = recs.iter().filter(|c| c.cycle > trip.cycle && c.enabled);
        assert_eq!(
            enabled.count(),
            0,
            "{name} enabled after the trip at {}",
            trip.cycle
        );
    }
    // hp's freeze is visible in lp's window: lp still moved in between
    let lp_between = fresh_positions(&log.other_axes, FREEZE_FROM, lp_from);
    assert!(
        lp_between.windows(2).any(|w| w[0] != w[1]),
        "{lp_between:?}"
    );
    eprintln!("{tag}: tripped at cycle {} ({})", trip.cycle, trip.text);
    if std::env::var_os("SPOOLBENCH_FAULTS_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&bench.dir);
    }
    true
}
