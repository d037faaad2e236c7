//! End-to-end with both spools (issue 18): the plant emulator with two spools, the daemon on our
//! profile's 2-axis frames (ValveFeedback2 / PilotCommand2) and the core with one controller per
//! axis, over CAN-over-UDP on loopback, 1 kHz, one period of delay. The HP spool runs C1-pred on
//! case 3, the LP spool C1-qs on case 2 (both stable offline at that rate and delay). The whole
//! run of each axis, disturbed by the host or not, is reproduced bit for bit from the log:
//! `spoolbench replay` (every pilot command of both axes) and `spoolbench sim --timing-from`
//! (the closed loop of both spools offline with the run's recorded timing, every measurement
//! and command; a ValveFeedback2 late past the next Sync is counted late by its cycle field,
//! never taken for the next cycle's). Each axis's `/control` also equals the plain offline
//! simulation of that axis alone up to the first cycle the host disturbed (which knows nothing
//! of the host's timing); the log says which axis is which.

use std::path::Path;
use std::time::Duration;

use can_protocol::codec::{decode_unchecked, Message};
use can_protocol::{CanFrame, CanId};
use controllers::ControllerKind;
use daemon::axes_settings::BenchAxis;
use daemon::orchestrate::{loopback_bench, BenchProcesses};
use daemon::scenario::ScenarioAxis;
use daemon::Scenario;
use mcap_log::{read_run, Direction, RunFile};
use reference::Case;
use sim::{SimConfig, Simulation};

const RATE_HZ: f64 = 1000.0;
const DELAY_PERIODS: f64 = 1.0;
const DURATION_S: f64 = 3.0;

/// The two axes: name, controller, case (as the bench TOML and the API name them).
const AXES: [(&str, ControllerKind, Case); 2] = [
    ("hp", ControllerKind::C1Pred, Case::Three),
    ("lp", ControllerKind::C1Qs, Case::Two),
];

fn release_bins() -> &'static Path {
    daemon::launch::test_release_bins()
}

fn tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(30)..].join("\n")
}

/// The first cycle whose commands did not reach the valve in time or were not computed from
/// Feedback(k) on every axis: a gap, a stale or disabled record on either axis, or a
/// PilotCommand2(k) sent after Sync(k+1).
fn first_disturbed_cycle(run: &RunFile) -> Option<u64> {
    let mut first = tests::first_disturbed_record(run, 2);
    let mut note = |k: u64| first = Some(first.map_or(k, |f: u64| f.min(k)));
    let mut sync_high: Option<u64> = None;
    for f in run.frames.iter().filter(|f| f.direction == Direction::Tx) {
        let Some(frame) = u16::try_from(f.id)
            .ok()
            .and_then(|id| CanId::standard(id).ok())
            .and_then(|id| CanFrame::new_data(id, f.data()).ok())
        else {
            continue;
        };
        match decode_unchecked(&frame).ok().map(|(m, _)| m) {
            Some(Message::Sync(s)) => sync_high = Some(u64::from(s.cycle)),
            Some(Message::PilotCommand2(p)) if p.enable => {
                if let Some(s) = sync_high {
                    let k = can_protocol::unwrap_cycle64_mod8(s, p.cycle_mod8);
                    if k < s {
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
fn both_spools_over_udp_each_match_their_offline_simulation() {
    let bins = release_bins();
    let dir = std::env::temp_dir().join(format!("spoolbench-e2e-2ax-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut cfg = loopback_bench(&format!("e2e-2ax-{}", std::process::id()), &dir).unwrap();
    cfg.supervision.latch_safe_state = false;
    cfg.axes = AXES
        .iter()
        .enumerate()
        .map(|(slot, (name, ..))| BenchAxis {
            name: (*name).into(),
            slot,
        })
        .collect();
    let scenario = Scenario {
        case: 3,
        controller: "C1-pred".into(),
        rate_hz: RATE_HZ,
        delay_periods: DELAY_PERIODS,
        duration_s: Some(DURATION_S),
        name: Some("two-spools".into()),
        stimulus: None,
        // given in the other order than the bench's slots: the bench puts them in slot order
        axes: AXES
            .iter()
            .rev()
            .map(|(name, controller, case)| ScenarioAxis {
                name: Some((*name).into()),
                controller: Some(controller.name().into()),
                case: Some(case.number()),
                ..ScenarioAxis::default()
            })
            .collect(),
    };
    let bench = BenchProcesses::start_from(&cfg, "two-spools", RATE_HZ, DELAY_PERIODS, Some(bins))
        .unwrap_or_else(|e| panic!("bench did not start: {e:#}"));
    let result = bench.api.run(&scenario, Duration::from_secs(60));
    let daemon_log = bench.daemon_log.clone();
    let emu = bench.stop().expect("the emulator's exit stats");
    let result = result.unwrap_or_else(|e| panic!("run failed: {e:#}\n{}", tail(&daemon_log)));
    assert_eq!(result.end_reason, "completed", "{}", tail(&daemon_log));
    assert_eq!(emu["axes"], 2, "the emulator ran two spools: {emu}");
    assert_eq!(emu["commands_wrong_axes"], 0, "{emu}");

    let run = read_run(&result.mcap).expect("the MCAP reads back");
    assert!(run.completeness.is_complete(), "{:?}", run.completeness);
    let meta = run.metadata.as_ref().expect("spoolbench.run");
    assert_eq!(meta.run.axes, 2, "RunInfo.axes");
    // the 2-axis frames only, both ways
    let ids: std::collections::BTreeSet<u32> = run.frames.iter().map(|f| f.id).collect();
    use can_protocol::spec::{
        PILOT_COMMAND2_ID, PILOT_COMMAND_ID, VALVE_FEEDBACK2_ID, VALVE_FEEDBACK_ID,
    };
    let has = |id: u16| ids.contains(&u32::from(id));
    assert!(
        has(VALVE_FEEDBACK2_ID) && has(PILOT_COMMAND2_ID),
        "{ids:x?}"
    );
    assert!(
        !has(VALVE_FEEDBACK_ID) && !has(PILOT_COMMAND_ID),
        "{ids:x?}"
    );

    // the whole run of both axes, from the log alone and with its recorded timing
    for args in [&["replay"][..], &["sim", "--timing-from"][..]] {
        let out = std::process::Command::new(bins.join("spoolbench"))
            .args(args)
            .arg(&result.mcap)
            .output()
            .expect("spoolbench starts");
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        // no cause is let through: ValveFeedback2 carries its cycle (k mod 8), so a late one
        // is counted late, never taken for the next Sync's
        assert!(
            out.status.success(),
            "spoolbench {} {}: {text}",
            args.join(" "),
            result.mcap.display()
        );
        // every record of each axis compared, none left out
        for (axis, (name, ..)) in AXES.iter().enumerate() {
            let records = run.axis_cycles(axis as u8).count();
            let counted = format!("axis {name}: {records} cycles");
            assert!(text.contains(&counted), "{counted:?} in {text}");
        }
        eprintln!("e2e 2 axes: spoolbench {}: {}", args.join(" "), text.trim());
    }

    let disturbed = first_disturbed_cycle(&run);
    let until = disturbed.unwrap_or(u64::MAX);
    for (axis, (name, controller, case)) in AXES.iter().enumerate() {
        let sim_cfg = SimConfig {
            case: *case,
            controller: *controller,
            rate_hz: RATE_HZ,
            delay_periods: DELAY_PERIODS,
            duration_s: Some(DURATION_S),
            ..SimConfig::default()
        };
        let sim = Simulation::new(&sim_cfg, sim_cfg.build_controller().unwrap(), 1)
            .unwrap()
            .run();
        let mut compared = 0usize;
        for c in run
            .axis_cycles(axis as u8)
            .filter(|c| c.cycle <= until && !c.position_m.is_nan())
        {
            let s = &sim.trace[c.cycle as usize];
            assert_eq!(
                c.position_m.to_bits(),
                s.position_m.to_bits(),
                "axis {name}, cycle {}: bench y = {} m, offline y = {} m (first disturbed: {disturbed:?})",
                c.cycle,
                c.position_m,
                s.position_m
            );
            if c.cycle < until {
                assert_eq!(
                    c.ref_position_m.to_bits(),
                    s.ref_position_m.to_bits(),
                    "axis {name}, cycle {}: its reference is its own case's",
                    c.cycle
                );
                assert_eq!(
                    can_protocol::scale::quantise_pilot(c.pilot_command_v.clamp(-10.0, 10.0))
                        .to_bits(),
                    can_protocol::scale::quantise_pilot(s.pilot_v.clamp(-10.0, 10.0)).to_bits(),
                    "axis {name}, cycle {}: pilot command differs",
                    c.cycle
                );
            }
            compared += 1;
        }
        eprintln!(
            "e2e 2 axes: axis {name} ({controller:?}, case {}): {compared} cycles bit-identical \
             to its offline run; first disturbed cycle {disturbed:?}",
            case.number()
        );
        assert!(
            compared > 0 || disturbed == Some(0),
            "axis {name}: undisturbed from cycle 0, yet nothing compared"
        );
        if disturbed.is_none() {
            let m = run.axis_metrics(axis as u8);
            assert_eq!(m.max_err_pct.to_bits(), sim.metrics.max_err_pct.to_bits());
            assert_eq!(m.rms_err_pct.to_bits(), sim.metrics.rms_err_pct.to_bits());
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
