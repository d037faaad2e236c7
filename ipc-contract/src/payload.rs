//! The `#[repr(C)]` samples the core and the daemon exchange (defined once, here) and the bits
//! of their flag words. Feedback and Command carry up to [`MAX_AXES`] axes per cycle in fixed
//! arrays (iceoryx2 payloads are fixed-size), `axes` of them used.

use iceoryx2::prelude::*;

use crate::axes::{Axes, MAX_AXES};
use crate::stats::LoopStats;

/// Bits of [`Command::flags`] (the union of the axes' [`AxisCommand::flags`], plus `FINAL`) and
/// of [`AxisCommand::flags`].
pub mod command_flags {
    /// Feedback(k) missed its deadline: this is the previous command, held.
    pub const STALE: u32 = 1 << 0;
    /// Too many consecutive misses: pilot 0 V, enable false. On an axis: this axis's safe
    /// command (its own misses or fault, or the valve's safe state forced by another axis).
    pub const SAFE_STATE: u32 = 1 << 1;
    /// First command after leaving the safe state (the controller was reset).
    pub const RECOVERED: u32 = 1 << 2;
    /// The last command of the run (the core is stopping); the daemon should go safe.
    pub const FINAL: u32 = 1 << 3;
    /// The controller returned a non-finite voltage: this is the safe command instead, and the
    /// controller was reset.
    pub const CONTROLLER_FAULT: u32 = 1 << 4;
}

/// Bits of [`Feedback::flags`] the core acts on (the daemon may set others; they pass through).
pub mod feedback_flags {
    /// Reset the controller before this cycle's step: the daemon re-armed a latched safe
    /// state, and the controller ran against a disabled valve meanwhile.
    pub const RESET_CONTROLLER: u32 = 1 << 0;
}

/// Core -> daemon at t_k: "cycle k has started, send Sync(k)".
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("spoolbench.CycleStart.v1")]
#[repr(C)]
pub struct CycleStart {
    pub run_id: u64,
    pub cycle: u64,
    pub period_ns: u64,
    /// t_k (scheduled start of the cycle).
    pub t_sched_ns: u64,
    /// When the core thread woke up.
    pub t_wake_ns: u64,
    /// Just before the sample was sent.
    pub t_tx_ns: u64,
}

/// Daemon -> core: the valve's answer to Sync(k) (decoded `ValveFeedback(k)`), every axis's
/// position sampled at the same Sync.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("spoolbench.Feedback.v2")]
#[repr(C)]
pub struct Feedback {
    /// The cycle this measurement was sampled at (the Sync it answers).
    pub cycle: u64,
    /// Axes carried, 1..=[`MAX_AXES`] (slots past it are unused).
    pub axes: u32,
    /// Bit i: axis i was measured in this cycle (a clear bit is a miss of that axis alone,
    /// e.g. one device of several answered late).
    pub measured: u32,
    /// Each axis's spool position sampled at t_k.
    pub position_m: [f64; MAX_AXES],
    pub load_pa: f64,
    pub supply_pa: f64,
    pub oil_temp_c: f64,
    /// Valve state-machine state as on the bus (see can-protocol's `ValveState`).
    pub valve_state: u32,
    /// [`feedback_flags`] bits; other bits are daemon-defined and passed through.
    pub flags: u32,
    /// Daemon sent Sync(k) on the bus.
    pub t_sync_tx_ns: u64,
    /// Daemon received ValveFeedback(k) from the bus.
    pub t_can_rx_ns: u64,
    /// Just before the daemon sent this sample.
    pub t_ipc_tx_ns: u64,
}

impl Default for Feedback {
    /// Cycle 0, one axis measured at 0 m, nothing else known (the one-axis sample a test or
    /// an echo daemon fills in).
    fn default() -> Self {
        Feedback {
            cycle: 0,
            axes: 1,
            measured: 0b1,
            position_m: [0.0; MAX_AXES],
            load_pa: 0.0,
            supply_pa: 0.0,
            oil_temp_c: 0.0,
            valve_state: 0,
            flags: 0,
            t_sync_tx_ns: 0,
            t_can_rx_ns: 0,
            t_ipc_tx_ns: 0,
        }
    }
}

impl Feedback {
    /// The feedback of `cycle` with every axis of `positions_m` measured (the other fields
    /// default: fill them in with struct update syntax).
    pub fn measured(cycle: u64, positions_m: &Axes<f64>) -> Feedback {
        Feedback {
            cycle,
            axes: positions_m.len() as u32,
            measured: (1u32 << positions_m.len()) - 1,
            position_m: positions_m.to_array(),
            ..Feedback::default()
        }
    }

    /// Axis `axis`'s position, if this sample measured it.
    pub fn position_of(&self, axis: usize) -> Option<f64> {
        let carried = axis < MAX_AXES && axis < self.axes as usize;
        (carried && self.measured & (1 << axis) != 0).then(|| self.position_m[axis])
    }
}

/// One axis's part of a [`Command`]: its pilot voltage and what its controller computed it from.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("spoolbench.AxisCommand.v1")]
#[repr(C)]
pub struct AxisCommand {
    /// Pilot voltage to apply from t_k + delta.
    pub pilot_v: f64,
    pub ref_position_m: f64,
    pub ref_vel_m_s: f64,
    pub ref_acc_m_s2: f64,
    /// Measured position used (NaN when this axis's feedback was missed).
    pub position_m: f64,
    /// ref_position_m - position_m.
    pub err_m: f64,
    /// Observer estimates x2 hat, x3 hat, x4 hat (NaN where the controller has none).
    pub est_vel_m_s: f64,
    pub est_acc_m_s2: f64,
    pub est_dist_m_s3: f64,
    /// [`command_flags`] bits of this axis (`STALE`, `SAFE_STATE`, `RECOVERED`,
    /// `CONTROLLER_FAULT`).
    pub flags: u32,
    /// This axis's feedback misses in a row.
    pub consecutive_missed: u32,
    /// This axis's feedback misses since the start of the run.
    pub missed_total: u64,
}

impl AxisCommand {
    /// An axis's safe command: pilot 0 V, nothing measured.
    pub const SAFE: AxisCommand = AxisCommand {
        pilot_v: 0.0,
        ref_position_m: f64::NAN,
        ref_vel_m_s: f64::NAN,
        ref_acc_m_s2: f64::NAN,
        position_m: f64::NAN,
        err_m: f64::NAN,
        est_vel_m_s: f64::NAN,
        est_acc_m_s2: f64::NAN,
        est_dist_m_s3: f64::NAN,
        flags: command_flags::SAFE_STATE,
        consecutive_missed: 0,
        missed_total: 0,
    };
}

/// Core -> daemon: the commands computed in cycle k, one per axis (the daemon sends them as the
/// device's command of cycle k), with the cycle's stamps and the loop's totals.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("spoolbench.Command.v2")]
#[repr(C)]
pub struct Command {
    pub run_id: u64,
    pub cycle: u64,
    /// The valve's one enable: false whenever any axis commands its safe state.
    pub enable: bool,
    /// [`command_flags`] bits: the union of the axes' flags, and `FINAL`.
    pub flags: u32,
    /// Axes carried, 1..=[`MAX_AXES`] (slots past it are unused).
    pub axes: u32,
    /// The cycle of the feedback the command was computed from (`u64::MAX` if none yet).
    pub feedback_cycle: u64,
    /// Each axis's command.
    pub axis: [AxisCommand; MAX_AXES],
    pub t_sched_ns: u64,
    pub t_wake_ns: u64,
    /// When Feedback(k) was taken from the subscriber (0 when missed).
    pub t_feedback_rx_ns: u64,
    /// Just before this sample was sent.
    pub t_cmd_tx_ns: u64,
    pub wake_latency_ns: u64,
    /// Wake-up to just before sending this command.
    pub exec_ns: u64,
    pub overruns_total: u64,
    pub skipped_total: u64,
    /// Cycles in which some axis missed its feedback, since the start of the run.
    pub missed_feedback_total: u64,
    pub stale_feedback_total: u64,
    /// The most feedback misses in a row of any axis.
    pub consecutive_missed: u32,
}

impl Command {
    /// The safe command: pilot 0 V on one axis, valve disabled.
    pub const SAFE: Command = Command {
        run_id: 0,
        cycle: 0,
        enable: false,
        flags: command_flags::SAFE_STATE,
        axes: 1,
        feedback_cycle: u64::MAX,
        axis: [AxisCommand::SAFE; MAX_AXES],
        t_sched_ns: 0,
        t_wake_ns: 0,
        t_feedback_rx_ns: 0,
        t_cmd_tx_ns: 0,
        wake_latency_ns: 0,
        exec_ns: 0,
        overruns_total: 0,
        skipped_total: 0,
        missed_feedback_total: 0,
        stale_feedback_total: 0,
        consecutive_missed: 0,
    };

    /// The axes carried (a corrupt count is clamped to 1..=[`MAX_AXES`]).
    pub fn axes(&self) -> &[AxisCommand] {
        &self.axis[..(self.axes as usize).clamp(1, MAX_AXES)]
    }

    /// Each carried axis's pilot voltage.
    pub fn pilots_v(&self) -> Axes<f64> {
        let mut v = [0.0; MAX_AXES];
        let axes = self.axes();
        for (out, a) in v.iter_mut().zip(axes) {
            *out = a.pilot_v;
        }
        Axes::from_slice(&v[..axes.len()]).unwrap_or_else(|| Axes::one(0.0))
    }
}

/// Core -> daemon, every `stats_every` cycles and once at the end: the loop statistics so far.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("spoolbench.CoreStats.v1")]
#[repr(C)]
pub struct CoreStats {
    pub run_id: u64,
    /// Last cycle included.
    pub cycle: u64,
    pub period_ns: u64,
    /// `RtReport::bits()`: bit 0 SCHED_FIFO, bit 1 mlockall, bit 2 affinity, bit 3 heap kept.
    pub rt_bits: u32,
    /// True for the sample published when the run ends.
    pub final_sample: bool,
    pub stats: LoopStats,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn feedback_says_which_axes_it_measured() {
        let f = Feedback::measured(7, &Axes::from_slice(&[1e-3, -2e-3]).unwrap());
        assert_eq!((f.cycle, f.axes, f.measured), (7, 2, 0b11));
        assert_eq!(
            (f.position_of(0), f.position_of(1)),
            (Some(1e-3), Some(-2e-3))
        );
        let one = Feedback {
            measured: 0b01,
            ..f
        };
        assert_eq!((one.position_of(0), one.position_of(1)), (Some(1e-3), None));
        let single = Feedback::measured(1, &Axes::one(5e-4));
        assert_eq!(Feedback::default().position_of(0), Some(0.0));
        assert_eq!(
            (single.position_of(0), single.position_of(1)),
            (Some(5e-4), None)
        );
        assert_eq!(single.position_of(MAX_AXES + 3), None);
    }

    #[test]
    fn a_command_carries_its_axes_only() {
        let mut c = Command::SAFE;
        assert_eq!(c.axes().len(), 1);
        c.axes = 2;
        c.axis[1].pilot_v = 2.5;
        assert_eq!(c.pilots_v().as_slice(), &[0.0, 2.5]);
        c.axes = 99;
        assert_eq!(c.axes().len(), MAX_AXES);
    }
}
