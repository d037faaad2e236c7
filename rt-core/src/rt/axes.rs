//! One cycle of the core's decision over its axes, without I/O: each axis's controller stepped
//! on its measurement (or its miss handled), then the valve's one enable over all of them.
//!
//! Per axis (each its own miss counter, safe state and controller), the policies of
//! `super::core_loop` apply as they did to the one axis: a measured axis steps its controller
//! (reset first and flagged `RECOVERED` after its safe state or on `RESET_CONTROLLER`); a missed
//! axis is flagged `STALE` and sends its controller's prediction or holds its last command;
//! after `max_consecutive_misses` misses in a row it commands its safe state; a non-finite output
//! is its safe command flagged `CONTROLLER_FAULT`.
//!
//! The valve: the axes are spools of one valve with one enable, so when any axis commands its
//! safe state the whole valve is disabled, every other axis's pilot is 0 V (flagged
//! `SAFE_STATE`), and each of those controllers, which then ran against a disabled valve, is
//! reset on its next measurement. With one axis this is exactly the single-axis loop.

use controllers::Controller;
use ipc_contract::MAX_AXES;
use ipc_contract::{command_flags, feedback_flags, AxisCommand, Command, Feedback, LoopStats};

use super::core_loop::Reference;

/// One axis of the core: its controller, its reference and its miss/safe state.
pub struct AxisLoop<C, R> {
    pub controller: C,
    pub reference: R,
    consecutive: u32,
    /// In its own safe state (too many misses in a row).
    in_safe: bool,
    /// Its controller must be reset before its next step: the valve was disabled by another
    /// axis, or the daemon asked for it (`RESET_CONTROLLER`).
    reset_pending: bool,
    missed_total: u64,
    last: AxisCommand,
    last_enable: bool,
}

impl<C: Controller, R: Reference> AxisLoop<C, R> {
    /// An axis before the first cycle (its last command the safe one).
    pub fn new(controller: C, reference: R) -> Self {
        Self {
            controller,
            reference,
            consecutive: 0,
            in_safe: false,
            reset_pending: false,
            missed_total: 0,
            last: AxisCommand::SAFE,
            last_enable: false,
        }
    }

    /// The axis's command for a cycle with measurement `position_m`, and whether it enables.
    fn measured(
        &mut self,
        position_m: f64,
        r: &reference::RefSample,
        st: &mut LoopStats,
    ) -> (AxisCommand, bool) {
        self.consecutive = 0;
        let mut flags = 0;
        if self.in_safe || std::mem::take(&mut self.reset_pending) {
            self.controller.reset();
            self.in_safe = false;
            flags |= command_flags::RECOVERED;
        }
        let pilot_v = self.controller.step(position_m, r);
        let est = self.controller.estimates();
        if !pilot_v.is_finite() {
            // a NaN/inf must never reach the valve; the observer state is poisoned
            st.controller_faults += 1;
            self.controller.reset();
            let cmd = AxisCommand {
                flags: command_flags::SAFE_STATE | command_flags::CONTROLLER_FAULT,
                position_m,
                err_m: r.position_m - position_m,
                ..AxisCommand::SAFE
            };
            return (cmd, false);
        }
        let cmd = AxisCommand {
            pilot_v,
            flags,
            position_m,
            err_m: r.position_m - position_m,
            est_vel_m_s: est.vel_m_s,
            est_acc_m_s2: est.acc_m_s2,
            est_dist_m_s3: est.dist_m_s3,
            ..self.last
        };
        (cmd, true)
    }

    /// The axis's command for a cycle without its measurement, whether it enables, and whether
    /// it is its safe state after too many misses.
    fn missed(
        &mut self,
        r: &reference::RefSample,
        max_misses: u32,
        st: &mut LoopStats,
    ) -> (AxisCommand, bool, bool) {
        self.missed_total += 1;
        self.consecutive = self.consecutive.saturating_add(1);
        if self.consecutive >= max_misses {
            if !self.in_safe {
                self.in_safe = true;
                st.safe_state_entries += 1;
            }
            return (AxisCommand::SAFE, false, true);
        }
        // a latched safe command is held, never replaced by a prediction
        let predicted = (self.last.flags & command_flags::SAFE_STATE == 0)
            .then(|| self.controller.step_missed(r))
            .flatten()
            .filter(|u| u.is_finite());
        let held = AxisCommand {
            flags: command_flags::STALE | (self.last.flags & command_flags::SAFE_STATE),
            position_m: f64::NAN,
            err_m: f64::NAN,
            ..self.last
        };
        let cmd = match predicted {
            Some(pilot_v) => {
                let est = self.controller.estimates();
                AxisCommand {
                    pilot_v,
                    est_vel_m_s: est.vel_m_s,
                    est_acc_m_s2: est.acc_m_s2,
                    est_dist_m_s3: est.dist_m_s3,
                    ..held
                }
            }
            None => held,
        };
        (cmd, self.last_enable, false)
    }
}

/// Advances every axis's controller over a grid point skipped after an overrun.
pub fn skip_cycle<C: Controller, R: Reference>(axes: &mut [AxisLoop<C, R>]) {
    for a in axes {
        a.controller.skip_cycle();
    }
}

/// Cycle `k`'s command over `axes` (1..=`MAX_AXES` of them) from `fb`, its feedback (None: it
/// did not arrive in time), `last` the command of the cycle before. Fills the run id, the
/// cycle, the enable, the flags, the feedback cycle, the axes and the miss counts; the loop
/// adds the stamps and totals. Counts misses, safe-state entries and controller faults in `st`.
pub fn decide<C: Controller, R: Reference>(
    axes: &mut [AxisLoop<C, R>],
    k: u64,
    fb: Option<&Feedback>,
    max_misses: u32,
    last: &Command,
    st: &mut LoopStats,
) -> Command {
    let n = axes.len().min(MAX_AXES);
    let reset = fb.is_some_and(|f| f.flags & feedback_flags::RESET_CONTROLLER != 0);
    let mut axis = [AxisCommand::SAFE; MAX_AXES];
    let mut enable = [false; MAX_AXES];
    let mut any_missed = false;
    let mut safe_by_misses = false;
    for (i, a) in axes.iter_mut().take(n).enumerate() {
        let r = a.reference.sample(k);
        let (mut cmd, en) = match fb.and_then(|f| f.position_of(i)) {
            Some(position_m) => {
                a.reset_pending |= reset;
                a.measured(position_m, &r, st)
            }
            None => {
                any_missed = true;
                let (cmd, en, safe) = a.missed(&r, max_misses, st);
                safe_by_misses |= safe;
                (cmd, en)
            }
        };
        cmd.ref_position_m = r.position_m;
        cmd.ref_vel_m_s = r.vel_m_s;
        cmd.ref_acc_m_s2 = r.acc_m_s2;
        cmd.consecutive_missed = a.consecutive;
        cmd.missed_total = a.missed_total;
        axis[i] = cmd;
        enable[i] = en;
    }
    if any_missed {
        st.missed_feedback += 1;
    }
    // one valve, one enable: an axis in its safe state disables them all
    let valve_enable = enable[..n].iter().all(|&e| e);
    let mut flags = 0;
    for (a, (cmd, en)) in axes.iter_mut().zip(axis.iter_mut().zip(enable)) {
        if !valve_enable && en {
            cmd.pilot_v = 0.0;
            cmd.flags |= command_flags::SAFE_STATE;
            // its controller ran as if its command acted: start it afresh when the valve does
            a.reset_pending = true;
        }
        a.last = *cmd;
        a.last_enable = en && valve_enable;
        flags |= cmd.flags;
    }
    let feedback_cycle = match fb {
        Some(f) => f.cycle,
        None if safe_by_misses => u64::MAX,
        None => last.feedback_cycle,
    };
    Command {
        run_id: last.run_id,
        cycle: k,
        enable: valve_enable,
        flags,
        axes: n as u32,
        feedback_cycle,
        axis,
        t_feedback_rx_ns: 0,
        consecutive_missed: axis[..n]
            .iter()
            .map(|a| a.consecutive_missed)
            .max()
            .unwrap_or(0),
        ..*last
    }
}

#[cfg(test)]
#[path = "axes_tests.rs"]
mod tests;
