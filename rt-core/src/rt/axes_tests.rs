//! The per-cycle decision over N axes driven with plain values: N axes give, axis by axis, the
//! commands of N one-axis runs; a miss or a safe state on one axis is handled as specified.

use controllers::{AnyController, ControllerKind, Estimates};
use ipc_contract::{command_flags as cf, feedback_flags, Axes, CoreArgs, Feedback};
use reference::{Case, RefSample, Trajectory};
use timing::RunTiming;

use super::*;

/// A case's reference sampled at t_k of `timing`, as the core samples it.
struct CaseRef(Trajectory, RunTiming);

impl Reference for CaseRef {
    fn sample(&mut self, cycle: u64) -> RefSample {
        self.0.sample(self.1.t_s(cycle))
    }
}

fn args(kind: ControllerKind, case: Case) -> CoreArgs {
    CoreArgs {
        controller: kind,
        case,
        ..CoreArgs::new("test")
    }
}

fn real_axis(kind: ControllerKind, case: Case) -> AxisLoop<AnyController, CaseRef> {
    let a = args(kind, case);
    let plan = a.run_plan().unwrap();
    let controller = plan.design.build().unwrap();
    AxisLoop::new(controller, CaseRef(a.trajectory().unwrap(), plan.timing))
}

/// A stand-in valve per axis: the spool integrates the pilot (quantised to 0.1 um, like an
/// LVDT), enough to close a deterministic loop.
fn plant_step(position_m: f64, pilot_v: f64, enable: bool) -> f64 {
    let v = if enable { pilot_v * 2e-3 } else { 0.0 };
    ((position_m + v * 1e-3) * 1e7).round() / 1e7
}

fn bits(a: &AxisCommand) -> [u64; 12] {
    [
        a.pilot_v.to_bits(),
        a.ref_position_m.to_bits(),
        a.ref_vel_m_s.to_bits(),
        a.ref_acc_m_s2.to_bits(),
        a.position_m.to_bits(),
        a.err_m.to_bits(),
        a.est_vel_m_s.to_bits(),
        a.est_acc_m_s2.to_bits(),
        a.est_dist_m_s3.to_bits(),
        u64::from(a.flags),
        u64::from(a.consecutive_missed),
        a.missed_total,
    ]
}

/// Cycles whose whole feedback sample is lost (fewer in a row than the safe state needs).
fn lost(k: u64) -> bool {
    (500..503).contains(&k) || k == 1200
}

/// Runs `axes` closed on the stand-in valves for `cycles`; returns every cycle's command.
fn closed_loop<C: Controller, R: Reference>(
    axes: &mut [AxisLoop<C, R>],
    cycles: u64,
) -> Vec<Command> {
    let mut st = LoopStats::new();
    let mut positions = [0.0; MAX_AXES];
    let mut last = Command {
        axes: axes.len() as u32,
        ..Command::SAFE
    };
    let mut out = Vec::new();
    for k in 0..cycles {
        let fb = Feedback::measured(k, &Axes::from_slice(&positions[..axes.len()]).unwrap());
        let fb = (!lost(k)).then_some(fb);
        let cmd = decide(axes, k, fb.as_ref(), 10, &last, &mut st);
        for (p, a) in positions.iter_mut().zip(cmd.axes()) {
            *p = plant_step(*p, a.pilot_v, cmd.enable);
        }
        out.push(cmd);
        last = cmd;
    }
    out
}

#[test]
fn two_axes_give_axis_by_axis_the_commands_of_two_one_axis_runs() {
    let cycles = 2000;
    let hp = || real_axis(ControllerKind::C1, Case::Three);
    let lp = || real_axis(ControllerKind::C3, Case::Four);
    let both = closed_loop(&mut [hp(), lp()], cycles);
    let only_hp = closed_loop(&mut [hp()], cycles);
    let only_lp = closed_loop(&mut [lp()], cycles);
    let mut moved = false;
    for (k, c) in both.iter().enumerate() {
        assert_eq!(c.axes, 2);
        assert_eq!(
            bits(&c.axis[0]),
            bits(&only_hp[k].axis[0]),
            "HP axis, cycle {k}"
        );
        assert_eq!(
            bits(&c.axis[1]),
            bits(&only_lp[k].axis[0]),
            "LP axis, cycle {k}"
        );
        assert_eq!(
            c.enable,
            only_hp[k].enable && only_lp[k].enable,
            "cycle {k}"
        );
        assert_eq!(c.flags, only_hp[k].flags | only_lp[k].flags, "cycle {k}");
        moved |= c.axis[0].pilot_v != c.axis[1].pilot_v;
    }
    // the two axes really ran different loops (finite throughout), and the lost samples were
    // misses of both
    assert!(moved);
    assert!(both
        .iter()
        .all(|c| c.axes().iter().all(|a| a.pilot_v.is_finite())));
    let stale = |c: &Command| c.axes().iter().all(|a| a.flags & cf::STALE != 0);
    assert!(stale(&both[500]) && stale(&both[1200]) && !stale(&both[499]));
    assert_eq!(both[502].consecutive_missed, 3);
}

#[test]
fn the_core_builds_each_axis_from_its_own_axis_spec() {
    // what the core binary builds: axis i from `axis_design(i)` and `axis_trajectory(i)`
    let mut a = args(ControllerKind::C1, Case::Three);
    a.axes = 2;
    a.axis_specs = vec![ipc_contract::AxisArgs {
        controller: ControllerKind::C3,
        case: Case::Four,
        stimulus: None,
        params: None,
    }];
    let timing = a.run_plan().unwrap().timing;
    let axis = |i| {
        let c = a.axis_design(i).unwrap().build().unwrap();
        AxisLoop::new(c, CaseRef(a.axis_trajectory(i).unwrap(), timing))
    };
    let cycles = 1500;
    let both = closed_loop(&mut [axis(0), axis(1)], cycles);
    let only_hp = closed_loop(&mut [real_axis(ControllerKind::C1, Case::Three)], cycles);
    let only_lp = closed_loop(&mut [real_axis(ControllerKind::C3, Case::Four)], cycles);
    for (k, c) in both.iter().enumerate() {
        assert_eq!(
            bits(&c.axis[0]),
            bits(&only_hp[k].axis[0]),
            "axis 0, cycle {k}"
        );
        assert_eq!(
            bits(&c.axis[1]),
            bits(&only_lp[k].axis[0]),
            "axis 1, cycle {k}"
        );
    }
}

/// u = gain * (r - y); NaN in, NaN out; counts its resets.
struct Gain {
    gain: f64,
    resets: u32,
}

impl Controller for Gain {
    fn name(&self) -> &'static str {
        "gain"
    }
    fn step(&mut self, position_m: f64, r: &RefSample) -> f64 {
        self.gain * (r.position_m - position_m)
    }
    fn estimates(&self) -> Estimates {
        Estimates::NONE
    }
    fn reset(&mut self) {
        self.resets += 1;
    }
}

fn fixed_ref(position_m: f64) -> impl FnMut(u64) -> RefSample {
    move |k| RefSample {
        t_s: k as f64 * 1e-3,
        position_m,
        vel_m_s: 0.0,
        acc_m_s2: 0.0,
        jerk_m_s3: 0.0,
    }
}

fn gain_axes() -> [AxisLoop<Gain, impl FnMut(u64) -> RefSample>; 2] {
    let g = |gain| Gain { gain, resets: 0 };
    [
        AxisLoop::new(g(1000.0), fixed_ref(1e-3)),
        AxisLoop::new(g(2000.0), fixed_ref(1e-3)),
    ]
}

fn feedback(k: u64, measured: u32) -> Feedback {
    Feedback {
        measured,
        ..Feedback::measured(k, &Axes::from_slice(&[0.0, 0.0]).unwrap())
    }
}

#[test]
fn a_miss_on_one_axis_is_that_axis_only() {
    let mut axes = gain_axes();
    let mut st = LoopStats::new();
    let c0 = decide(
        &mut axes,
        0,
        Some(&feedback(0, 0b11)),
        10,
        &Command::SAFE,
        &mut st,
    );
    assert!(c0.enable && c0.flags == 0 && c0.axis[1].pilot_v == 2.0);
    // axis 1 not measured in cycle 1: it holds its command, axis 0 steps on its measurement
    let c1 = decide(&mut axes, 1, Some(&feedback(1, 0b01)), 10, &c0, &mut st);
    assert!(c1.enable);
    assert_eq!((c1.axis[0].flags, c1.axis[1].flags), (0, cf::STALE));
    assert_eq!((c1.axis[0].pilot_v, c1.axis[1].pilot_v), (1.0, 2.0));
    assert!(c1.axis[1].position_m.is_nan() && c1.axis[0].position_m == 0.0);
    assert_eq!((c1.axis[0].missed_total, c1.axis[1].missed_total), (0, 1));
    assert_eq!((c1.consecutive_missed, c1.feedback_cycle), (1, 1));
    assert_eq!((st.missed_feedback, st.safe_state_entries), (1, 0));
    // back: no reset, no recovery (the valve never went safe)
    let c2 = decide(&mut axes, 2, Some(&feedback(2, 0b11)), 10, &c1, &mut st);
    assert_eq!((c2.flags, c2.consecutive_missed), (0, 0));
    assert_eq!(axes.iter().map(|a| a.controller.resets).sum::<u32>(), 0);
}

#[test]
fn a_safe_state_on_one_axis_makes_the_valve_safe() {
    let mut axes = gain_axes();
    let mut st = LoopStats::new();
    let max = 3;
    let mut last = decide(
        &mut axes,
        0,
        Some(&feedback(0, 0b11)),
        max,
        &Command::SAFE,
        &mut st,
    );
    for k in 1..=max as u64 {
        last = decide(&mut axes, k, Some(&feedback(k, 0b01)), max, &last, &mut st);
    }
    // axis 1 missed `max` in a row: its safe state; axis 0 measured, yet held at 0 V, disabled
    assert!(!last.enable);
    assert_eq!(last.axis[1].flags, cf::SAFE_STATE);
    assert_eq!(last.axis[0].flags & cf::SAFE_STATE, cf::SAFE_STATE);
    assert_eq!((last.axis[0].pilot_v, last.axis[1].pilot_v), (0.0, 0.0));
    assert_eq!(st.safe_state_entries, 1);
    // axis 1 answers again: both controllers start afresh, the valve is enabled
    let k = max as u64 + 1;
    let back = decide(&mut axes, k, Some(&feedback(k, 0b11)), max, &last, &mut st);
    assert!(back.enable);
    assert!(back.axes().iter().all(|a| a.flags == cf::RECOVERED));
    assert_eq!((back.axis[0].pilot_v, back.axis[1].pilot_v), (1.0, 2.0));
    assert_eq!(
        (axes[0].controller.resets, axes[1].controller.resets),
        (1, 1)
    );
}

#[test]
fn a_controller_fault_on_one_axis_makes_the_valve_safe_for_that_cycle() {
    let mut axes = gain_axes();
    let mut st = LoopStats::new();
    let mut bad = feedback(0, 0b11);
    bad.position_m[0] = f64::NAN;
    let c = decide(&mut axes, 0, Some(&bad), 10, &Command::SAFE, &mut st);
    assert!(!c.enable);
    assert_eq!(c.axis[0].flags, cf::SAFE_STATE | cf::CONTROLLER_FAULT);
    assert_eq!((c.axis[1].flags, c.axis[1].pilot_v), (cf::SAFE_STATE, 0.0));
    assert_eq!(st.controller_faults, 1);
    let c = decide(&mut axes, 1, Some(&feedback(1, 0b11)), 10, &c, &mut st);
    assert!(c.enable);
    // the faulted axis was reset when it faulted; the other one on its next measurement
    assert_eq!((c.axis[0].flags, c.axis[1].flags), (0, cf::RECOVERED));
    assert_eq!(
        (axes[0].controller.resets, axes[1].controller.resets),
        (1, 1)
    );
}

#[test]
fn the_daemons_reset_request_resets_every_axis() {
    let mut axes = gain_axes();
    let mut st = LoopStats::new();
    let f = Feedback {
        flags: feedback_flags::RESET_CONTROLLER,
        ..feedback(0, 0b11)
    };
    let c = decide(&mut axes, 0, Some(&f), 10, &Command::SAFE, &mut st);
    assert!(c.axes().iter().all(|a| a.flags == cf::RECOVERED) && c.enable);
    assert_eq!(
        (axes[0].controller.resets, axes[1].controller.resets),
        (1, 1)
    );
}
