//! The fault matrix's CANopen rows: each device fault the plant emulator injects as a CiA 408
//! valve and as a CiA 401 module (its TOML's `[faults]`), on a real three-process bench (CAN
//! over UDP on loopback; case 3, C1-pred, 1 kHz, delta = T, 3 s), and the reaction read back
//! from the run's MCAP and the emulator's exit counters. Counts and events only, no timings.
//!
//! | Fault (emulator TOML)            | Expected reaction                                         | Evidence asserted |
//! |----------------------------------|-----------------------------------------------------------|-------------------|
//! | `no_boot`                        | bring-up fails by name, no cycle runs                     | the API's refusal and `device_not_ready` name the missing boot-up; nothing enabled; log complete |
//! | `sdo_abort` on the 0x1006 write  | bring-up fails naming the object and the abort            | the API's refusal and event name 0x1006; the emulator counted the abort |
//! | `device_reset` at cycle 1000     | `device_lost` (unexpected boot-up), safe state latched    | the event; the latch by the device's supervision; nothing enabled after it |
//! | `heartbeat_stop` from cycle 1000 | `device_lost` (heartbeat lost), safe state latched        | as above |
//! | `emcy` at cycle 1000             | `fault` (the EMCY decoded), safe state latched            | as above |
//! | `status_fault` (CiA 408 only)    | `fault` (status word FAULT_...), safe state latched       | as above |
//! | `tpdo_stop` 50 cycles from 1000  | the core holds <= N, then its safe state                  | missed feedback >= the TPDOs suppressed; hold limit; a `safe_state` event |
//! | `sdo_silent` on the 0x1006 write | bring-up fails naming the object and the SDO timeout      | the API's refusal names 0x1006 and "no answer"; the emulator counted it |
//! | two CiA 408 valves, `emcy` on node 33 | `fault` naming node 33, the whole valve safe         | the event; the latch; neither spool enabled after it |
//!
//! Every run also checks: no process panicked, the emulator exits cleanly, the log is complete.

mod faults_support;

use can_protocol::profile::Profile;
use faults_support::*;
use mcap_log::{EventCode, RunFile};

const RUN_S: f64 = 3.0;

struct Outcome {
    end_reason: String,
    safe_commands: u64,
    log: RunFile,
    stats: serde_json::Value,
}

/// One run of `profile` against the emulator with `faults` (its `[faults]` tables, complete).
fn run_canopen(profile: Profile, tag: &str, faults: &str) -> Outcome {
    run_canopen_axes(profile, tag, faults, 1)
}

/// [`run_canopen`] of `axes` spools (2: `hp` and `lp`; CiA 408: a valve each).
fn run_canopen_axes(profile: Profile, tag: &str, faults: &str, axes: usize) -> Outcome {
    let _g = serial();
    let tag = format!("co-{profile}-{tag}");
    let mut bench = Bench::new(&tag);
    bench.cfg.device.profile = profile;
    let mut sc = scenario(&tag, RUN_S);
    if axes > 1 {
        bench.cfg.axes = spool_axes();
        sc.axes = spool_scenario_axes();
    }
    let toml = format!("axes = {axes}\n[device]\nprofile = \"{profile}\"\n{faults}");
    // no --rate: a CANopen device takes its period from 0x1006 as the master writes it
    let mut emu = bench.emulator_at(&tag, &toml, None);
    let daemon = bench.daemon(&tag);
    let (end_reason, safe_commands, log) =
        match daemon.api.run(&sc, std::time::Duration::from_secs(60)) {
            Ok(r) => {
                let log = mcap_log::read_run(&r.mcap).expect("the run log is readable");
                (r.end_reason, r.safe_commands, log)
            }
            // a start that failed (the bring-up): the API answers why, and the attempt's log
            // stays, with the reason
            Err(e) => {
                let mcap = bench.cfg.log_dir.join(format!("{tag}.mcap"));
                let log = mcap_log::read_run(&mcap)
                    .unwrap_or_else(|l| panic!("{tag}: the failed start's log {mcap:?}: {l:#}"));
                (format!("{e:#}"), 0, log)
            }
        };
    let stats = stop_bench(daemon, &mut emu);
    assert!(
        log.completeness.is_complete(),
        "{tag}: log incomplete: {:?}",
        log.completeness
    );
    eprintln!(
        "{tag}: end {end_reason}; events {:?}",
        log.events
            .iter()
            .filter(|e| e.code.as_str() != "device")
            .map(|e| format!("{}: {}", e.code.as_str(), e.text))
            .collect::<Vec<_>>()
    );
    if std::env::var_os("SPOOLBENCH_FAULTS_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&bench.dir);
    }
    Outcome {
        end_reason,
        safe_commands,
        log,
        stats,
    }
}

fn event_texts(log: &RunFile, code: &str) -> Vec<String> {
    log.events
        .iter()
        .filter(|e| e.code.as_str() == code)
        .map(|e| e.text.clone())
        .collect()
}

/// A bring-up that failed: the API's refusal of the run and the `device_not_ready` event in the
/// attempt's log both say `why`, and no cycle was commanded enabled.
fn assert_not_ready(o: &Outcome, why: &str) {
    assert!(
        o.end_reason.contains("the device is not ready") && o.end_reason.contains(why),
        "{}",
        o.end_reason
    );
    let ev = event_texts(&o.log, "device_not_ready");
    assert!(ev.iter().any(|t| t.contains(why)), "{ev:?}");
    assert!(o.log.cycles.iter().all(|c| !c.enabled));
}

/// A device event `code` with `text`, then the safe state latched by the device's supervision,
/// and no cycle enabled after the latch.
fn assert_device_event_latches(o: &Outcome, code: &str, text: &str) {
    let ev = event_texts(&o.log, code);
    assert!(
        ev.iter().any(|t| t.contains(text)),
        "no {code} {text:?}: {ev:?}"
    );
    let latch = o
        .log
        .events
        .iter()
        .find(|e| e.code == EventCode::SafeState && e.text.contains("device's supervision"))
        .unwrap_or_else(|| panic!("no latch by the device's supervision: {:?}", o.log.events));
    let after: Vec<u64> = o
        .log
        .cycles
        .iter()
        .filter(|c| c.cycle > latch.cycle + 1 && c.enabled)
        .map(|c| c.cycle)
        .take(5)
        .collect();
    assert!(
        after.is_empty(),
        "enabled after the latch at {}: {after:?}",
        latch.cycle
    );
    // a valve of two spools is made safe whole: no further axis enabled either
    assert!(
        !o.log
            .other_axes
            .iter()
            .any(|c| c.cycle > latch.cycle + 1 && c.enabled),
        "a further axis enabled after the latch at {}",
        latch.cycle
    );
    assert!(o.safe_commands > 0);
}

const PROFILES: [Profile; 2] = [Profile::Cia408, Profile::Cia401];

#[test]
fn a_node_that_never_boots_fails_the_bring_up_by_name() {
    for p in PROFILES {
        let o = run_canopen(p, "noboot", "[faults]\nno_boot = {}\n");
        assert_not_ready(&o, "sent no boot-up within 2000 ms");
    }
}

#[test]
fn an_sdo_abort_during_configuration_fails_the_bring_up_naming_the_object() {
    for p in PROFILES {
        let o = run_canopen(
            p,
            "sdoabort",
            "[faults.sdo_abort]\nindex = 0x1006\naccess = \"write\"\ncode = 0x06090030\n",
        );
        assert_not_ready(&o, "0x1006");
        assert!(
            stat(&o.stats, &["canopen_faults", "sdo_aborts"]) >= 1,
            "{}",
            o.stats
        );
    }
}

#[test]
fn an_sdo_timeout_during_configuration_fails_the_bring_up_naming_the_object() {
    for p in PROFILES {
        let o = run_canopen(
            p,
            "sdosilent",
            "[faults.sdo_silent]\nindex = 0x1006\naccess = \"write\"\n",
        );
        assert_not_ready(&o, "0x1006");
        assert!(
            o.end_reason.contains("no answer within 1000 ms"),
            "the SDO timeout named: {}",
            o.end_reason
        );
        assert!(
            stat(&o.stats, &["canopen_faults", "sdo_silenced"]) >= 1,
            "{}",
            o.stats
        );
    }
}

#[test]
fn an_emcy_of_the_second_valve_puts_the_whole_two_spool_valve_safe() {
    let o = run_canopen_axes(
        Profile::Cia408,
        "2valves-emcy",
        "[faults]\nnode = 33\nemcy = { at_cycle = 1000, code = 0x4210, register = 9 }\n",
        2,
    );
    assert_device_event_latches(&o, "fault", "node 33: EMCY 0x4210");
    assert!(
        !event_texts(&o.log, "fault")
            .iter()
            .any(|t| t.contains("node 32")),
        "only the second valve faulted"
    );
    assert!(
        o.log.other_axes.iter().any(|c| c.enabled),
        "the second spool ran before its valve's fault"
    );
    let nodes = o.stats["nodes"].as_array().expect("the emulator's nodes");
    let emcys: Vec<_> = nodes
        .iter()
        .map(|n| n["canopen_faults"]["emcys_injected"].as_u64())
        .collect();
    assert_eq!(emcys, [Some(0), Some(1)], "{}", o.stats);
}

#[test]
fn a_device_reset_mid_run_is_device_lost_and_latches_the_safe_state() {
    for p in PROFILES {
        let o = run_canopen(p, "reset", "[faults.device_reset]\nat_cycle = 1000\n");
        assert_device_event_latches(&o, "device_lost", "unexpected boot-up of node 32");
        assert_eq!(stat(&o.stats, &["canopen_faults", "device_resets"]), 1);
    }
}

#[test]
fn heartbeat_loss_is_device_lost_and_latches_the_safe_state() {
    for p in PROFILES {
        let o = run_canopen(p, "hb", "[faults.heartbeat_stop]\nfrom_cycle = 1000\n");
        assert_device_event_latches(&o, "device_lost", "heartbeat of node 32 lost");
    }
}

#[test]
fn an_emcy_is_a_fault_and_latches_the_safe_state() {
    for p in PROFILES {
        let o = run_canopen(
            p,
            "emcy",
            "[faults.emcy]\nat_cycle = 1000\ncode = 0x4210\nregister = 9\n",
        );
        assert_device_event_latches(&o, "fault", "EMCY 0x4210");
        assert_eq!(stat(&o.stats, &["canopen_faults", "emcys_injected"]), 1);
    }
}

#[test]
fn a_status_word_in_fault_is_a_fault_and_latches_the_safe_state() {
    let o = run_canopen(
        Profile::Cia408,
        "status",
        "[faults.status_fault]\nat_cycle = 1000\n",
    );
    assert_device_event_latches(&o, "fault", "(FAULT_");
}

#[test]
fn a_tpdo_that_stops_is_missed_feedback_held_then_safe() {
    for p in PROFILES {
        let o = run_canopen(
            p,
            "tpdostop",
            "[faults.tpdo_stop]\nfrom_cycle = 1000\ncycles = 50\n",
        );
        let suppressed = stat(&o.stats, &["canopen_faults", "tpdos_suppressed"]);
        assert!(suppressed > u64::from(MAX_MISSES), "{}", o.stats);
        let s = o.log.summary.as_ref().expect("summary");
        assert!(
            s.missed_feedback >= suppressed,
            "missed {} of {suppressed} suppressed",
            s.missed_feedback
        );
        assert_hold_limit(&o.log);
        assert!(event_count(&o.log, "safe_state") >= 1);
    }
}
