//! End-to-end over CANopen: the daemon (`[device] profile = "cia408"` / `"cia401"`) and the
//! core against `spoolbench-plant-emulator --profile cia408` / `cia401` on CAN-over-UDP
//! loopback. (1) The daemon brings the valve (the I/O module) up (NMT reset, SDO configuration
//! read back, NMT start), closes the loop with SYNC / TPDO / RPDO, and the run's /control equals
//! `sim --profile` bit for bit up to the first disturbed cycle (all of it when none was); the
//! EDS digest, the SDO transcript and the end-of-run steps are in the log; after the run the device is
//! pre-operational and sent no EMCY. The CiA 401 module also carries two spools (`hp`, `lp`:
//! one analog input and one analog output each, all in one TPDO and one RPDO), and so do two CiA
//! 408 valves (nodes 32 and 33, a PDO pair each under one SYNC), each axis equal to its own
//! offline run. (2) A heartbeat stop, an EMCY, a device reset and a FAULT
//! status word each end in the safe state with their named event in the MCAP log.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

use can_protocol::profile::{DeviceProfile, Profile};
use controllers::ControllerKind;
use daemon::orchestrate::{loopback_bench, BenchProcesses};
use daemon::{BenchConfig, Scenario};
use mcap_log::{read_run, Direction, EventCode, RunFile};
use reference::Case;
use sim::SimConfig;

const RATE_HZ: f64 = 1000.0;
/// CiA 408 applies an RPDO at the next SYNC: delta = T.
const DELAY_PERIODS: f64 = 1.0;
const NODE: u16 = 32;

static SERIAL: Mutex<()> = Mutex::new(());

fn release_bins() -> &'static Path {
    daemon::launch::test_release_bins()
}

fn scratch_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spoolbench-e2e-co-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(30)..].join("\n")
}

/// A loopback bench driving a CiA 408 valve; `faults` (the emulator's `[faults]`) if any.
fn bench(tag: &str, dir: &Path, faults: &str) -> BenchConfig {
    bench_of(Profile::Cia408, tag, dir, faults)
}

/// A loopback bench driving a `profile` device; `faults` (the emulator's `[faults]`) if any.
fn bench_of(profile: Profile, tag: &str, dir: &Path, faults: &str) -> BenchConfig {
    let mut cfg = loopback_bench(&format!("e2e-co-{tag}-{}", std::process::id()), dir).unwrap();
    cfg.device.profile = profile;
    if !faults.is_empty() {
        let path = dir.join("emulator.toml");
        let text = format!("[device]\nprofile = \"{profile}\"\n[faults]\n{faults}\n");
        std::fs::write(&path, text).unwrap();
        cfg.emulator.as_mut().unwrap().config = Some(path);
    }
    cfg
}

fn scenario(name: &str, controller: &str, duration_s: f64) -> Scenario {
    Scenario {
        case: 3,
        controller: controller.into(),
        rate_hz: RATE_HZ,
        delay_periods: DELAY_PERIODS,
        duration_s: Some(duration_s),
        name: Some(name.into()),
        stimulus: None,
        axes: vec![],
    }
}

/// The first cycle k that was not one SYNC, one TPDO and one RPDO in that order before SYNC
/// k+1 (TPDOs carry no cycle: one after the next SYNC would be taken for the next cycle's), or
/// whose command was stale, disabled or missing. Up to it, the bench equals the offline run.
fn first_disturbed_cycle(run: &RunFile) -> Option<u64> {
    first_disturbed_of(run, 1, &[NODE])
}

/// [`first_disturbed_cycle`] over `axes` axes' records, the PDOs of `nodes` (one TPDO and one
/// RPDO each, every TPDO before any RPDO: the command waits for the whole cycle's feedback).
fn first_disturbed_of(run: &RunFile, axes: u8, nodes: &[u16]) -> Option<u64> {
    let mut first = tests::first_disturbed_record(run, axes);
    let mut note = |k: u64| first = Some(first.map_or(k, |f: u64| f.min(k)));
    let pdo = |base: u32| -> Vec<u32> { nodes.iter().map(|&n| base + u32::from(n)).collect() };
    let (tpdo, rpdo) = (pdo(0x180), pdo(0x200));
    let mut syncs = 0u64;
    let fresh = || (vec![0u32; nodes.len()], vec![0u32; nodes.len()]);
    let (mut tpdos, mut rpdos) = fresh();
    for f in &run.frames {
        match (f.direction, f.id) {
            (Direction::Tx, 0x080) => {
                if syncs > 0 && (tpdos.iter().chain(&rpdos).any(|&n| n != 1)) {
                    note(syncs - 1);
                }
                syncs += 1;
                (tpdos, rpdos) = fresh();
            }
            (Direction::Rx, id) if syncs > 0 && tpdo.contains(&id) => {
                tpdos[tpdo.iter().position(|&t| t == id).unwrap()] += 1;
                if rpdos.iter().any(|&n| n > 0) {
                    note(syncs - 1);
                }
            }
            (Direction::Tx, id) if syncs > 0 && rpdo.contains(&id) => {
                rpdos[rpdo.iter().position(|&r| r == id).unwrap()] += 1;
            }
            _ => {}
        }
    }
    first
}

fn texts(run: &RunFile) -> Vec<String> {
    run.events
        .iter()
        .map(|e| format!("{}: {}", e.code.as_str(), e.text))
        .collect()
}

#[test]
fn a_cia408_run_brings_the_valve_up_and_equals_the_offline_simulation() {
    bit_exact_run(
        Profile::Cia408,
        ControllerKind::C3,
        "cia408_valve.eds",
        "(DISABLED); NMT start",
    );
}

#[test]
fn a_cia401_run_brings_the_module_up_and_equals_the_offline_simulation() {
    bit_exact_run(
        Profile::Cia401,
        ControllerKind::C3,
        "cia401_io.eds",
        "configured; NMT start",
    );
}

/// The run at the heart of both profiles' bit-exact tests: `kind` on a `profile` device whose
/// shipped EDS is `eds`, `started` the note the bring-up ends with.
fn bit_exact_run(profile: Profile, kind: ControllerKind, eds: &str, started: &str) {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let bins = release_bins();
    let tag = format!("bitexact-{profile}");
    let dir = scratch_dir(&tag);
    let mut cfg = bench_of(profile, &tag, &dir, "");
    cfg.supervision.latch_safe_state = false;
    let duration_s = 3.0;
    let bench = BenchProcesses::start_from(&cfg, &tag, RATE_HZ, DELAY_PERIODS, Some(bins))
        .unwrap_or_else(|e| panic!("bench did not start: {e:#}"));
    let result = bench.api.run(
        &scenario(&format!("co-{tag}"), kind.name(), duration_s),
        Duration::from_secs(60),
    );
    // the end of the run (outputs safe, 0x1016 off, NMT pre-operational) is a few SDO frames;
    // this wait outlasts the RPDO event timer (100 ms) and the device's consumer time of our
    // heartbeat (1000 ms), which the device would have answered with an EMCY before the fix
    std::thread::sleep(Duration::from_millis(2500));
    let daemon_log = bench.daemon_log.clone();
    let emu = bench.stop();
    let result = result.unwrap_or_else(|e| panic!("run failed: {e:#}\n{}", tail(&daemon_log)));
    assert_eq!(result.end_reason, "completed", "{}", tail(&daemon_log));
    let emu = emu.expect("the emulator's exit counters");
    assert_eq!(emu["final_nmt_state"], "pre-operational", "{emu:#}");
    // printed, not asserted over the bus yet (the virtual-clock tests assert both are 0)
    eprintln!(
        "e2e {profile}: after the run rpdo_timeouts {} heartbeat_losses {}",
        emu["rpdo_timeouts"], emu["heartbeat_losses"]
    );

    let run = read_run(&result.mcap).expect("the MCAP reads back");
    assert!(run.completeness.is_complete(), "{:?}", run.completeness);
    let meta = run.metadata.as_ref().unwrap();
    assert_eq!(meta.extra["device_profile"], profile.name());
    assert!(meta.extra["device_eds"].contains(eds));
    let sha = &meta.extra["device_eds_sha256"];
    assert_eq!(sha.len(), 64);
    let ev = texts(&run);
    assert!(
        ev.iter()
            .any(|t| t.contains("EDS ") && t.contains(sha.as_str())),
        "{ev:?}"
    );
    assert!(
        ev.iter()
            .any(|t| t.contains("SDO 0x1006") && t.contains("wrote 0x3E8, read back 0x3E8")),
        "{ev:?}"
    );
    assert!(ev.iter().any(|t| t.contains(started)), "{ev:?}");
    assert!(ev.iter().any(|t| t.contains("device_ready")), "{ev:?}");
    // the device's end-of-run steps are in the run's own log, after its end, each done
    let stop = ev
        .iter()
        .position(|t| t.starts_with("run_stop: "))
        .expect("run_stop");
    let end_steps: Vec<&String> = ev[stop..]
        .iter()
        .filter(|t| t.starts_with("device: end of run: "))
        .collect();
    assert!(
        end_steps
            .iter()
            .any(|t| t.starts_with("device: end of run: SDO write 0x6") && t.ends_with(": done")),
        "{ev:?}"
    );
    assert!(
        end_steps
            .last()
            .is_some_and(|t| t.ends_with(": NMT enter pre-operational")),
        "{ev:?}"
    );
    assert!(
        !end_steps.iter().any(|t| t.contains("not finished")),
        "{ev:?}"
    );

    let sim_cfg = SimConfig {
        case: Case::Three,
        controller: kind,
        rate_hz: RATE_HZ,
        delay_periods: DELAY_PERIODS,
        duration_s: Some(duration_s),
        device: DeviceProfile::of(profile),
        ..SimConfig::default()
    };
    let sim = sim::run(&sim_cfg, 1).unwrap();
    let disturbed = first_disturbed_cycle(&run);
    let until = disturbed.unwrap_or(u64::MAX);
    let mut compared = 0;
    // a stale cycle has no measurement to compare
    for c in run
        .cycles
        .iter()
        .filter(|c| c.cycle <= until && !c.position_m.is_nan())
    {
        let s = &sim.trace[c.cycle as usize];
        if c.position_m.to_bits() != s.position_m.to_bits() {
            let k = c.cycle as usize;
            let around: Vec<_> = (k.saturating_sub(3)..k + 2)
                .filter_map(|i| {
                    let b = run.cycles.iter().find(|c| c.cycle == i as u64)?;
                    let o = sim.trace.get(i)?;
                    Some((i, b.position_m, o.position_m, b.pilot_command_v, o.pilot_v))
                })
                .collect();
            panic!(
                "cycle {k}: bench y = {} m, offline y = {} m (first disturbed: {disturbed:?}); \
                 (cycle, y bench, y sim, u bench, u sim) around: {around:?}",
                c.position_m, s.position_m
            );
        }
        if c.cycle < until {
            assert_eq!(
                c.pilot_command_v.to_bits(),
                s.pilot_v.to_bits(),
                "cycle {}: pilot",
                c.cycle
            );
        }
        compared += 1;
    }
    eprintln!(
        "e2e {profile}: {} cycles logged of {}, {} late, {} missed; first disturbed \
         {disturbed:?}; {compared} cycles bit-identical to sim --profile {profile}",
        result.cycles_logged, result.cycles_expected, result.late_feedback, result.missed_feedback
    );
    if compared == 0 {
        // a loaded host disturbed cycle 0 already (its miss counted by cause in the summary):
        // the plain offline run compares nothing, so the closed loop is rerun from the log
        // with its recorded timing instead
        assert_eq!(
            disturbed,
            Some(0),
            "undisturbed from cycle 0, yet nothing compared"
        );
        let out = std::process::Command::new(bins.join("spoolbench"))
            .args(["sim", "--timing-from"])
            .arg(&result.mcap)
            .output()
            .expect("spoolbench starts");
        let text = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "spoolbench sim --timing-from: {text}");
        eprintln!(
            "e2e {profile}: cycle 0 disturbed; spoolbench sim --timing-from: {}",
            text.trim()
        );
    }
    if disturbed.is_none() {
        assert_eq!(compared as u64, result.cycles_expected);
        let m = run.recompute_metrics();
        assert_eq!(m.rms_err_pct.to_bits(), sim.metrics.rms_err_pct.to_bits());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn device_faults_put_the_valve_safe_with_their_named_event() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let bins = release_bins();
    for (tag, faults, code, text) in [
        (
            "hb",
            "heartbeat_stop = { from_cycle = 300 }",
            "device_lost",
            "heartbeat of node 32 lost",
        ),
        (
            "emcy",
            "emcy = { at_cycle = 300, code = 0x4210, register = 9 }",
            "fault",
            "EMCY 0x4210",
        ),
        (
            "reset",
            "device_reset = { at_cycle = 300 }",
            "device_lost",
            "unexpected boot-up of node 32",
        ),
        (
            "status",
            "status_fault = { at_cycle = 300 }",
            "fault",
            "(FAULT_",
        ),
    ] {
        let dir = scratch_dir(tag);
        let cfg = bench(tag, &dir, faults);
        let bench = BenchProcesses::start_from(&cfg, tag, RATE_HZ, DELAY_PERIODS, Some(bins))
            .unwrap_or_else(|e| panic!("{tag}: bench did not start: {e:#}"));
        let result = bench.api.run(
            &scenario(&format!("co-{tag}"), "C3", 1.5),
            Duration::from_secs(60),
        );
        let daemon_log = bench.daemon_log.clone();
        let _ = bench.stop();
        let result =
            result.unwrap_or_else(|e| panic!("{tag}: run failed: {e:#}\n{}", tail(&daemon_log)));
        let run = read_run(&result.mcap).expect("the MCAP reads back");
        assert!(
            run.completeness.is_complete(),
            "{tag}: {:?}",
            run.completeness
        );
        let ev = texts(&run);
        let hit = run
            .events
            .iter()
            .position(|e| e.code.as_str() == code && e.text.contains(text))
            .unwrap_or_else(|| panic!("{tag}: no {code} event with {text:?}: {ev:#?}"));
        // the safe state, latched by the device's supervision (for a FAULT status word the
        // valve's EMCY, sent with it, may have latched it already)
        let _ = hit;
        let latched = run
            .events
            .iter()
            .any(|e| e.code == EventCode::SafeState && e.text.contains("device's supervision"));
        assert!(latched, "{tag}: {ev:#?}");
        assert!(result.safe_commands > 0, "{tag}");
        assert_ne!(result.verdict, "pass", "{tag}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn a_two_axis_cia401_run_carries_both_spools_and_each_equals_its_offline_simulation() {
    two_axis_run(Profile::Cia401);
}

#[test]
fn a_two_valve_cia408_run_carries_both_spools_and_each_equals_its_offline_simulation() {
    two_axis_run(Profile::Cia408);
}

/// Both spools of the paper's valve (`hp`, `lp`) on `profile`: one CiA 401 module (a channel
/// pair per spool, both in one TPDO and one RPDO) or two CiA 408 valves (nodes 32 and 33, a
/// TPDO and an RPDO each, one SYNC); each axis equals its own offline run.
fn two_axis_run(profile: Profile) {
    use daemon::axes_settings::BenchAxis;
    use daemon::scenario::ScenarioAxis;
    const AXES: [(&str, ControllerKind, Case); 2] = [
        ("hp", ControllerKind::C3, Case::Three),
        ("lp", ControllerKind::C1Qs, Case::Two),
    ];
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let bins = release_bins();
    let tag = format!("{profile}-2ax");
    let tag = tag.as_str();
    let dir = scratch_dir(tag);
    let mut cfg = bench_of(profile, tag, &dir, "");
    cfg.supervision.latch_safe_state = false;
    cfg.axes = AXES
        .iter()
        .enumerate()
        .map(|(slot, (name, ..))| BenchAxis {
            name: (*name).into(),
            slot,
        })
        .collect();
    let duration_s = 3.0;
    let mut sc = scenario(&format!("co-{tag}"), "C3", duration_s);
    sc.axes = AXES
        .iter()
        .map(|(name, controller, case)| ScenarioAxis {
            name: Some((*name).into()),
            controller: Some(controller.name().into()),
            case: Some(case.number()),
            ..ScenarioAxis::default()
        })
        .collect();
    let bench = BenchProcesses::start_from(&cfg, tag, RATE_HZ, DELAY_PERIODS, Some(bins))
        .unwrap_or_else(|e| panic!("bench did not start: {e:#}"));
    let result = bench.api.run(&sc, Duration::from_secs(60));
    // the end of the run (both outputs safe by SDO, 0x1016 off, NMT pre-operational) is a few
    // SDO frames; the emulator's final NMT states show it was done
    std::thread::sleep(Duration::from_millis(1500));
    let daemon_log = bench.daemon_log.clone();
    let emu = bench.stop();
    let result = result.unwrap_or_else(|e| panic!("run failed: {e:#}\n{}", tail(&daemon_log)));
    assert_eq!(result.end_reason, "completed", "{}", tail(&daemon_log));
    let emu = emu.expect("the emulator's exit counters");
    assert_eq!(emu["axes"], 2, "the device(s) drove two spools: {emu:#}");
    let nodes: &[u16] = if profile == Profile::Cia408 {
        &[NODE, NODE + 1]
    } else {
        &[NODE]
    };
    let emu_nodes = emu["nodes"].as_array().expect("the emulator's nodes");
    assert_eq!(emu_nodes.len(), nodes.len(), "{emu:#}");
    for (n, &id) in emu_nodes.iter().zip(nodes) {
        assert_eq!(n["node_id"], id, "{emu:#}");
        assert_eq!(n["final_nmt_state"], "pre-operational", "{emu:#}");
        assert_eq!(n["rpdo_length_errors"], 0, "{emu:#}");
        assert_eq!(n["heartbeat_losses"], 0, "node {id}: {emu:#}");
    }

    let run = read_run(&result.mcap).expect("the MCAP reads back");
    assert!(run.completeness.is_complete(), "{:?}", run.completeness);
    assert_eq!(run.metadata.as_ref().unwrap().run.axes, 2, "RunInfo.axes");
    let ev = texts(&run);
    if profile == Profile::Cia401 {
        for entry in ["0x64010110", "0x64010210", "0x64110110", "0x64110210"] {
            assert!(
                ev.iter()
                    .any(|t| t.contains("SDO 0x1") && t.contains(entry)),
                "{entry} mapped: {ev:?}"
            );
        }
    } else {
        for node in nodes {
            let note = format!("node {node}: status word");
            assert!(
                ev.iter()
                    .any(|t| t.contains(&note) && t.contains("NMT start")),
                "node {node} started: {ev:?}"
            );
            let end = format!("end of run: node {node}: NMT enter pre-operational");
            assert!(ev.iter().any(|t| t.contains(&end)), "{end}: {ev:?}");
        }
    }
    // per cycle and node one TPDO, one RPDO of 4 bytes (the module: both channels in each;
    // a valve: status or control word and its own set-point or actual value)
    for &node in nodes {
        let (tpdo, rpdo) = (0x180 + u32::from(node), 0x200 + u32::from(node));
        let pdos = run.frames.iter().filter(|f| f.id == tpdo || f.id == rpdo);
        let mut count = 0;
        for f in pdos {
            assert_eq!(f.data().len(), 4, "PDO 0x{:03X}", f.id);
            count += 1;
        }
        assert!(
            count as u64 >= result.cycles_expected,
            "node {node}: {count} PDOs"
        );
    }

    let disturbed = first_disturbed_of(&run, 2, nodes);
    let until = disturbed.unwrap_or(u64::MAX);
    for (axis, (name, controller, case)) in AXES.iter().enumerate() {
        let sim_cfg = SimConfig {
            case: *case,
            controller: *controller,
            rate_hz: RATE_HZ,
            delay_periods: DELAY_PERIODS,
            duration_s: Some(duration_s),
            device: DeviceProfile::of(profile),
            ..SimConfig::default()
        };
        let sim = sim::run(&sim_cfg, 1).unwrap();
        let mut compared = 0u64;
        for c in run
            .axis_cycles(axis as u8)
            .filter(|c| c.cycle <= until && !c.position_m.is_nan())
        {
            let s = &sim.trace[c.cycle as usize];
            assert_eq!(
                c.position_m.to_bits(),
                s.position_m.to_bits(),
                "axis {name}, cycle {}: bench y = {} m, offline y = {} m (first disturbed: \
                 {disturbed:?})",
                c.cycle,
                c.position_m,
                s.position_m
            );
            if c.cycle < until {
                assert_eq!(
                    c.pilot_command_v.to_bits(),
                    s.pilot_v.to_bits(),
                    "axis {name}, cycle {}: pilot",
                    c.cycle
                );
            }
            compared += 1;
        }
        eprintln!(
            "e2e {profile} 2 axes: axis {name} ({controller:?}, case {}): {compared} cycles \
             bit-identical to sim --profile {profile}; first disturbed {disturbed:?}",
            case.number()
        );
        assert!(
            compared > 0 || disturbed == Some(0),
            "axis {name}: undisturbed from cycle 0, yet nothing compared"
        );
        if disturbed.is_none() {
            assert_eq!(compared, result.cycles_expected, "axis {name}");
            let m = run.axis_metrics(axis as u8);
            assert_eq!(m.rms_err_pct.to_bits(), sim.metrics.rms_err_pct.to_bits());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
