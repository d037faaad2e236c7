//! The replay of a two-axis run against the core itself: `rt-core`'s per-cycle decision over
//! two axes (`rt::axes::decide`) closed on stand-in valves, with whole feedback losses, one
//! axis missing until its safe state disables the valve, a controller reset the daemon asked
//! for and skipped grid points; its commands logged as the daemon logs them
//! (`CycleRecord::from_command_axis`) and read as `spoolbench replay` reads them. Every axis's
//! every command replays bit for bit; replayed one axis at a time (without the valve's one
//! enable) the HP axis parts where the LP axis disabled the valve.

use controllers::{AnyController, ControllerKind};
use ipc_contract::{feedback_flags, Axes, AxisArgs, Command, CoreArgs};
use ipc_contract::{Feedback, LoopStats};
use mcap_log::CycleRecord;
use reference::{Case, RefSample, Trajectory};
use rt_core::rt::axes::{decide, skip_cycle, AxisLoop};
use sim::replay::{replay, replay_axes, LoggedCycle};
use timing::RunTiming;

const MAX_MISSES: u32 = 10;
const CYCLES: u64 = 1500;
/// LP's feedback missing from here for more cycles than its hold allows.
const LP_OUT_FROM: u64 = 600;
const LP_OUT_CYCLES: u64 = 12;
const RESET_AT: u64 = 900;
const SKIPPED: [u64; 2] = [1000, 1001];

fn whole_loss(k: u64) -> bool {
    (300..303).contains(&k) || k == 1200
}

/// The core's arguments of the run: HP C1-pred on case 3, LP C1-qs on case 2.
fn core_args() -> CoreArgs {
    CoreArgs {
        controller: ControllerKind::C1Pred,
        case: Case::Three,
        axes: 2,
        axis_specs: vec![AxisArgs {
            controller: ControllerKind::C1Qs,
            case: Case::Two,
            stimulus: None,
            params: None,
        }],
        max_misses: MAX_MISSES,
        ..CoreArgs::new("replay-axes")
    }
}

/// Axis i's controller and reference as the core builds them.
fn axis(args: &CoreArgs, i: usize) -> (AnyController, Trajectory) {
    (
        args.axis_design(i).unwrap().build().unwrap(),
        args.axis_trajectory(i).unwrap(),
    )
}

/// A stand-in spool: integrates the pilot, read as an LVDT at 0.1 um.
fn plant_step(position_m: f64, pilot_v: f64, enable: bool) -> f64 {
    let v = if enable { pilot_v * 2e-3 } else { 0.0 };
    ((position_m + v * 1e-3) * 1e7).round() / 1e7
}

/// The run as the daemon logs it: each axis's `/control` records, read back for replay.
fn logged_run() -> Vec<Vec<LoggedCycle>> {
    let args = core_args();
    let timing: RunTiming = args.run_plan().unwrap().timing;
    let mut axes: Vec<_> = (0..2)
        .map(|i| {
            let (c, traj) = axis(&args, i);
            AxisLoop::new(c, move |k: u64| traj.sample(timing.t_s(k)))
        })
        .collect();
    let mut st = LoopStats::new();
    let mut positions = [0.0; 2];
    let mut last = Command {
        axes: 2,
        ..Command::SAFE
    };
    let mut logs = vec![vec![], vec![]];
    let mut skipped_total = 0;
    for k in 0..CYCLES {
        if SKIPPED.contains(&k) {
            skipped_total += 1;
            skip_cycle(&mut axes);
            continue;
        }
        let mut fb = Feedback::measured(k, &Axes::from_slice(&positions).unwrap());
        if (LP_OUT_FROM..LP_OUT_FROM + LP_OUT_CYCLES).contains(&k) {
            fb.measured = 0b01;
        }
        if k == RESET_AT {
            fb.flags |= feedback_flags::RESET_CONTROLLER;
        }
        let fb = (!whole_loss(k)).then_some(fb);
        let mut cmd = decide(&mut axes, k, fb.as_ref(), MAX_MISSES, &last, &mut st);
        cmd.skipped_total = skipped_total;
        for (p, a) in positions.iter_mut().zip(cmd.axes()) {
            *p = plant_step(*p, a.pilot_v, cmd.enable);
        }
        for (i, log) in logs.iter_mut().enumerate() {
            let rec = CycleRecord::from_command_axis(&cmd, i, &timing);
            log.push(cli::replay::logged_cycle(&rec).unwrap());
        }
        last = cmd;
    }
    logs
}

fn replay_both(logs: &[Vec<LoggedCycle>]) -> Vec<sim::replay::ReplayOutcome> {
    let args = core_args();
    let timing = args.run_timing().unwrap();
    let (hp, hp_ref) = axis(&args, 0);
    let (lp, lp_ref) = axis(&args, 1);
    let refs = [hp_ref, lp_ref];
    let mut reference = |i: usize, k: u64| -> RefSample { refs[i].sample(timing.t_s(k)) };
    replay_axes(&mut [hp, lp], &mut reference, MAX_MISSES, logs)
}

#[test]
fn a_two_axis_core_run_replays_axis_by_axis_bit_for_bit() {
    let logs = logged_run();
    // the run has what the test is about: LP's safe state disabled the valve, so HP sent the
    // safe command while measured, and both were reset afterwards
    let lp_safe = LP_OUT_FROM + u64::from(MAX_MISSES) - 1;
    let at = |i: usize, k: u64| logs[i].iter().find(|c| c.cycle == k).unwrap();
    assert!(at(1, lp_safe).flags.safe_state && at(1, lp_safe).position_m.is_none());
    assert!(at(0, lp_safe).flags.safe_state && at(0, lp_safe).position_m.is_some());
    let back = LP_OUT_FROM + LP_OUT_CYCLES;
    assert!(at(0, back).flags.recovered && at(1, back).flags.recovered);
    assert!(at(0, RESET_AT).flags.recovered);

    let out = replay_both(&logs);
    for (name, o) in ["hp", "lp"].iter().zip(&out) {
        assert!(o.reproduced(), "axis {name}: {:?}", o.first_difference);
        assert_eq!(o.cycles_matched, CYCLES - SKIPPED.len() as u64);
        assert_eq!(o.skipped, SKIPPED.len() as u64);
    }
    let lost = (0..CYCLES).filter(|&k| whole_loss(k)).count() as u64;
    assert_eq!(out[0].missed, lost);
    assert_eq!(out[1].missed, lost + LP_OUT_CYCLES);
    // HP: safe while LP was (the cycles of LP's safe command), reset at its next measurement
    // after each of them (the valve was disabled under it) and at RESET_AT
    let hp_safe = LP_OUT_CYCLES - u64::from(MAX_MISSES) + 1;
    assert_eq!(out[0].safe_cycles, hp_safe);
    assert_eq!(out[0].resets, hp_safe + 1);
    assert_eq!(
        out[1].resets, 2,
        "LP: leaving its safe state, and at RESET_AT"
    );

    // an altered LP command names LP and its cycle
    let mut altered = logs.clone();
    let i = altered[1].iter().position(|c| c.cycle == 1300).unwrap();
    altered[1][i].pilot_v = f64::from_bits(altered[1][i].pilot_v.to_bits() ^ 1);
    let out = replay_both(&altered);
    assert!(out[0].reproduced());
    assert_eq!(
        out[1].first_difference.as_ref().map(|d| d.cycle),
        Some(1300)
    );

    // without the valve's one enable, HP alone parts where LP disabled the valve
    let args = core_args();
    let timing = args.run_timing().unwrap();
    let (mut hp, hp_ref) = axis(&args, 0);
    let alone = replay(
        &mut hp,
        &mut |k| hp_ref.sample(timing.t_s(k)),
        MAX_MISSES,
        &logs[0],
    );
    assert_eq!(alone.first_difference.map(|d| d.cycle), Some(lp_safe));
}
