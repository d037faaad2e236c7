//! Replay on synthetic logs: a log made by a controller as the core drives it replays
//! exactly, and a log with one altered command or a lost record names that cycle.

use super::*;
use controllers::{build, ControllerKind};
use reference::{Case, Limits, Trajectory, DEFAULT_CORNER_WIDTH_S};
use timing::RunTiming;
use valve_model::ValveParams;

const RATE_HZ: f64 = 1000.0;
const MAX_MISSES: u32 = 4;

fn controller() -> controllers::AnyController {
    let timing = RunTiming::new(RATE_HZ).unwrap();
    build(
        ControllerKind::C1Pred,
        &ValveParams::TABLE_2,
        &crate::bus_actuator(),
        &timing,
        1.0,
    )
    .unwrap()
}

fn reference() -> impl FnMut(u64) -> RefSample {
    let timing = RunTiming::new(RATE_HZ).unwrap();
    let limits = Limits {
        stroke_m: ValveParams::TABLE_2.stroke_m,
        rate_hz: RATE_HZ,
    };
    let traj = Trajectory::new(Case::Three, DEFAULT_CORNER_WIDTH_S, None, &limits).unwrap();
    move |k| traj.sample(timing.t_s(k))
}

/// A log as the core would write it: cycles 0..n with a miss where `missed(k)`, grid points
/// `skipped` never run; the "measurement" follows the reference with a small lag so that the
/// controller's commands vary. Misses stay below `MAX_MISSES` in a row.
fn synthetic_log(n: u64, missed: impl Fn(u64) -> bool, skipped: &[u64]) -> Vec<LoggedCycle> {
    let mut c = controller();
    let mut r = reference();
    let mut log = Vec::new();
    let mut last_pilot_v = 0.0;
    let mut have_sample = false;
    let mut skipped_total = 0;
    let mut consecutive = 0;
    for k in 0..n {
        if skipped.contains(&k) {
            skipped_total += 1;
            c.skip_cycle();
            continue;
        }
        let rk = r(k);
        let (position_m, pilot_v, flags) = if missed(k) {
            consecutive += 1;
            let predicted = have_sample.then(|| c.step_missed(&rk)).flatten();
            let u = predicted.unwrap_or(last_pilot_v);
            let flags = CycleFlags {
                stale: true,
                safe_state: !have_sample,
                ..CycleFlags::default()
            };
            (None, u, flags)
        } else {
            consecutive = 0;
            have_sample = true;
            let y = 0.9 * rk.position_m;
            (Some(y), c.step(y, &rk), CycleFlags::default())
        };
        last_pilot_v = pilot_v;
        log.push(LoggedCycle {
            cycle: k,
            position_m,
            skipped_total,
            ref_position_m: rk.position_m,
            ref_velocity_m_s: rk.vel_m_s,
            pilot_v,
            flags,
            consecutive_missed: consecutive,
        });
    }
    log
}

fn run(log: &[LoggedCycle]) -> ReplayOutcome {
    replay(&mut controller(), &mut reference(), MAX_MISSES, log)
}

#[test]
fn a_log_with_misses_and_skipped_cycles_replays_bit_for_bit() {
    let log = synthetic_log(
        600,
        |k| k % 37 == 5 || (200..203).contains(&k),
        &[100, 101, 450],
    );
    let out = run(&log);
    assert!(out.reproduced(), "{:?}", out.first_difference);
    assert_eq!(out.cycles_matched, log.len() as u64);
    assert_eq!(out.skipped, 3);
    let misses = log.iter().filter(|c| c.position_m.is_none()).count() as u64;
    assert!(misses > 10);
    assert_eq!(out.missed, misses);
}

#[test]
fn an_altered_command_is_named_by_its_cycle() {
    let mut log = synthetic_log(400, |k| k % 50 == 7, &[]);
    let i = 300;
    let k = log[i].cycle;
    log[i].pilot_v = f64::from_bits(log[i].pilot_v.to_bits() ^ 1);
    let d = run(&log).first_difference.expect("an altered command");
    assert_eq!(d.cycle, k);
    assert!(d.why.contains("pilot command"), "{}", d.why);
}

#[test]
fn an_altered_command_in_a_missed_cycle_is_named() {
    let mut log = synthetic_log(400, |k| k % 50 == 7, &[]);
    let i = log
        .iter()
        .rposition(|c| c.position_m.is_none())
        .expect("a miss");
    log[i].pilot_v += 1e-5;
    let d = run(&log).first_difference.expect("an altered command");
    assert_eq!(d.cycle, log[i].cycle);
    assert!(d.why.contains("without a measurement"), "{}", d.why);
}

#[test]
fn a_record_missing_from_the_log_is_not_taken_for_a_skipped_cycle() {
    let mut log = synthetic_log(300, |_| false, &[]);
    log.remove(120);
    let d = run(&log).first_difference.expect("a missing record");
    assert_eq!(d.cycle, 121);
    assert!(d.why.contains("records missing"), "{}", d.why);
}

#[test]
fn misses_up_to_the_limit_send_the_safe_command_and_recovery_resets() {
    // MAX_MISSES misses in a row from cycle 50: the last is the safe command, the next good
    // cycle a reset; the synthetic log has the core's flags for them
    let mut c = controller();
    let mut r = reference();
    let mut log = Vec::new();
    let mut consecutive = 0;
    let mut last = 0.0;
    for k in 0..120u64 {
        let rk = r(k);
        let miss = (50..50 + u64::from(MAX_MISSES)).contains(&k);
        let (position_m, pilot_v, flags) = if miss {
            consecutive += 1;
            if consecutive >= MAX_MISSES {
                (None, 0.0, CycleFlags::SAFE)
            } else {
                let flags = CycleFlags {
                    stale: true,
                    ..CycleFlags::default()
                };
                (None, c.step_missed(&rk).unwrap_or(last), flags)
            }
        } else {
            let recovered = consecutive >= MAX_MISSES;
            if recovered {
                c.reset();
            }
            consecutive = 0;
            let y = 0.9 * rk.position_m;
            let flags = CycleFlags {
                recovered,
                ..CycleFlags::default()
            };
            (Some(y), c.step(y, &rk), flags)
        };
        last = pilot_v;
        log.push(LoggedCycle {
            cycle: k,
            position_m,
            skipped_total: 0,
            ref_position_m: rk.position_m,
            ref_velocity_m_s: rk.vel_m_s,
            pilot_v,
            flags,
            consecutive_missed: consecutive,
        });
    }
    let out = run(&log);
    assert!(out.reproduced(), "{:?}", out.first_difference);
    assert_eq!(out.safe_cycles, 1);
    assert_eq!(out.resets, 1);
    // without the reset the replay parts at the recovery
    let k = 50 + u64::from(MAX_MISSES);
    let i = log.iter().position(|c| c.cycle == k).unwrap();
    log[i].flags.recovered = false;
    let d = run(&log).first_difference.expect("a missing reset");
    assert_eq!(d.cycle, k);
    assert!(d.why.contains("RECOVERED"), "{}", d.why);
}

#[test]
fn two_axes_without_a_safe_state_replay_each_as_alone_and_name_the_axis_that_differs() {
    let hp = synthetic_log(300, |k| k % 41 == 3, &[120]);
    let lp = synthetic_log(300, |k| k % 29 == 11, &[120]);
    let run_both = |logs: &[Vec<LoggedCycle>]| {
        let mut controllers = [controller(), controller()];
        let mut refs = [reference(), reference()];
        replay_axes(&mut controllers, &mut |i, k| refs[i](k), MAX_MISSES, logs)
    };
    let both = run_both(&[hp.clone(), lp.clone()]);
    for (out, alone) in both.iter().zip([run(&hp), run(&lp)]) {
        assert!(out.reproduced(), "{:?}", out.first_difference);
        assert_eq!(*out, alone);
    }
    assert_ne!(both[0].missed, both[1].missed, "two different logs");
    // an altered command of axis 1 is named there; axis 0 (checked first) matched that cycle
    let mut altered = lp.clone();
    altered[200].pilot_v = f64::from_bits(altered[200].pilot_v.to_bits() ^ 1);
    let out = run_both(&[hp.clone(), altered]);
    assert!(out[0].reproduced());
    let d = out[1].first_difference.as_ref().expect("axis 1 differs");
    assert_eq!(d.cycle, lp[200].cycle);
    assert_eq!(out[0].cycles_matched, 201);
    // a record missing on one axis only is named by that axis
    let mut short = hp.clone();
    short.pop();
    let out = run_both(&[short, lp]);
    let d = out[0]
        .first_difference
        .as_ref()
        .expect("axis 0 lacks a record");
    assert!(d.why.contains("no record of this axis"), "{}", d.why);
}
