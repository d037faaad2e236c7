//! Bus-load budget of the frame set: bits per frame with worst-case bit stuffing, the load a
//! control rate puts on a bitrate, the highest rate within a load limit, and the check that
//! refuses a planned load above 50 % on a real bus (and only warns on vcan / UDP).
//!
//! Bits per classic frame including the 3-bit inter-frame space, worst-case stuffing:
//! 55 + 10 n for 11-bit identifiers and 80 + 10 n for 29-bit ones (n data bytes): Eq. (1) of
//! Davis et al., "Controller Area Network (CAN) schedulability analysis", Real-Time Systems 35
//! (2007), g + 8n + 13 + floor((g + 8n - 1) / 4) with g = 34 or 54.

use crate::frame::{CanFrame, FrameKind, CLASSIC_MAX_LEN};
use crate::spec::{self, MessageSpec};
use thiserror::Error;

/// The planned load a real bus may carry without `--force`: 50 %, the usual margin that keeps
/// worst-case queueing latency of the lowest-priority frame well below one control period.
pub const MAX_PLANNED_LOAD: f64 = 0.5;

/// Default heartbeat (ValveStatus) rate, Hz: the DBC's `GenMsgCycleTime` of 100 ms.
pub const DEFAULT_HEARTBEAT_HZ: f64 = 1000.0 / spec::VALVE_STATUS.cycle_time_ms as f64;

/// Worst-case bits of a classic frame with `data_len` bytes, inter-frame space included.
pub fn frame_bits(extended_id: bool, data_len: usize) -> u32 {
    let n = data_len.min(CLASSIC_MAX_LEN) as u32;
    if extended_id {
        80 + 10 * n
    } else {
        55 + 10 * n
    }
}

/// Worst-case bits of a frame on the wire; `None` for FD frames (their two bit rates need a
/// different model) and error frames (not scheduled traffic).
pub fn bits_of(frame: &CanFrame) -> Option<u32> {
    match frame.kind() {
        FrameKind::Data => Some(frame_bits(frame.id().is_extended(), frame.len())),
        // A remote frame has a DLC but no data field.
        FrameKind::Remote => Some(frame_bits(frame.id().is_extended(), 0)),
        FrameKind::Fd { .. } | FrameKind::Error => None,
    }
}

/// The traffic plan of a bench run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrafficPlan {
    /// Control rate, Hz: one Sync, ValveFeedback and PilotCommand per cycle.
    pub rate_hz: f64,
    /// Bus bitrate, bit/s.
    pub bitrate: u32,
    /// ValveStatus rate, Hz (at most one per cycle).
    pub heartbeat_hz: f64,
    /// ValvePressures every this many cycles (1 = every cycle).
    pub pressures_every: u32,
}

impl TrafficPlan {
    /// The default plan at a rate: 1 Mbit/s, 10 Hz heartbeat, pressures every cycle.
    pub fn at_rate(rate_hz: f64) -> Self {
        Self {
            rate_hz,
            bitrate: spec::DEFAULT_BITRATE,
            heartbeat_hz: DEFAULT_HEARTBEAT_HZ,
            pressures_every: 1,
        }
    }

    fn frames_per_s(&self, m: &MessageSpec) -> f64 {
        if !spec::is_periodic(m) {
            // once per run (the run's configuration): no share of the cyclic load
            return 0.0;
        }
        match m.id {
            spec::VALVE_STATUS_ID => self.heartbeat_hz.min(self.rate_hz),
            spec::VALVE_PRESSURES_ID => self.rate_hz / f64::from(self.pressures_every),
            _ => self.rate_hz,
        }
    }
}

/// One row of the budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BudgetLine {
    /// The message.
    pub message: &'static MessageSpec,
    /// Worst-case bits per frame.
    pub bits: u32,
    /// Frames per second.
    pub frames_per_s: f64,
    /// Bits per second.
    pub bits_per_s: f64,
    /// Fraction of the bitrate (0.1 = 10 %).
    pub share: f64,
}

/// The budget of a plan.
#[derive(Debug, Clone, PartialEq)]
pub struct BusBudget {
    /// The plan.
    pub plan: TrafficPlan,
    /// One row per message, in identifier order.
    pub lines: Vec<BudgetLine>,
    /// Total load, fraction of the bitrate.
    pub load: f64,
}

/// A plan that makes no sense.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PlanError {
    /// Rate not finite and positive.
    #[error("control rate {0} Hz must be finite and > 0")]
    Rate(f64),
    /// Bitrate zero or above CAN FD's 8 Mbit/s data phase (classic CAN tops out at 1 Mbit/s).
    #[error("bitrate {0} bit/s must be in 1..=1000000 for classic CAN")]
    Bitrate(u32),
    /// Heartbeat rate negative or not finite.
    #[error("heartbeat rate {0} Hz must be finite and >= 0")]
    Heartbeat(f64),
    /// `pressures_every` is 0.
    #[error("ValvePressures divider must be >= 1")]
    PressuresEvery,
}

impl BusBudget {
    /// Computes the budget of a plan.
    pub fn of(plan: TrafficPlan) -> Result<Self, PlanError> {
        if !(plan.rate_hz.is_finite() && plan.rate_hz > 0.0) {
            return Err(PlanError::Rate(plan.rate_hz));
        }
        if plan.bitrate == 0 || plan.bitrate > 1_000_000 {
            return Err(PlanError::Bitrate(plan.bitrate));
        }
        if !(plan.heartbeat_hz.is_finite() && plan.heartbeat_hz >= 0.0) {
            return Err(PlanError::Heartbeat(plan.heartbeat_hz));
        }
        if plan.pressures_every == 0 {
            return Err(PlanError::PressuresEvery);
        }
        let bitrate = f64::from(plan.bitrate);
        let lines: Vec<BudgetLine> = spec::MESSAGES
            .iter()
            .map(|&m| {
                let bits = frame_bits(false, usize::from(m.dlc));
                let frames_per_s = plan.frames_per_s(m);
                let bits_per_s = f64::from(bits) * frames_per_s;
                BudgetLine {
                    message: m,
                    bits,
                    frames_per_s,
                    bits_per_s,
                    share: bits_per_s / bitrate,
                }
            })
            .collect();
        let load = lines.iter().map(|l| l.share).sum();
        Ok(Self { plan, lines, load })
    }

    /// Bits per second in total.
    pub fn bits_per_s(&self) -> f64 {
        self.lines.iter().map(|l| l.bits_per_s).sum()
    }

    /// The highest control rate whose load stays within `limit` (fraction) at this plan's
    /// bitrate, heartbeat and pressure divider. The heartbeat is taken at its own rate (which
    /// is below any rate this returns for sensible limits).
    pub fn max_rate_hz(&self, limit: f64) -> f64 {
        let per_cycle: f64 = self
            .lines
            .iter()
            .filter(|l| l.message.id != spec::VALVE_STATUS_ID)
            .map(|l| f64::from(l.bits) * l.frames_per_s / self.plan.rate_hz)
            .sum();
        let heartbeat: f64 = self
            .lines
            .iter()
            .filter(|l| l.message.id == spec::VALVE_STATUS_ID)
            .map(|l| f64::from(l.bits) * self.plan.heartbeat_hz)
            .sum();
        ((limit * f64::from(self.plan.bitrate) - heartbeat) / per_cycle).max(0.0)
    }
}

/// A planned load the bench will not run on a real bus without being forced.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error(
    "planned CAN bus load {:.1} % at {rate_hz} Hz on {bitrate} bit/s exceeds the {:.0} % limit; \
     the highest control rate within it is {:.0} Hz (lower the rate, raise the bitrate, or \
     force)",
    load * 100.0,
    limit * 100.0,
    max_rate_hz.floor()
)]
pub struct LoadError {
    /// Planned load, fraction.
    pub load: f64,
    /// The limit, fraction.
    pub limit: f64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Bitrate, bit/s.
    pub bitrate: u32,
    /// Highest rate within the limit, Hz.
    pub max_rate_hz: f64,
}

/// The outcome of [`check_planned_load`] when the run may go ahead.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoadVerdict {
    /// Within the limit on a real bus.
    Ok,
    /// Run, but tell the user: the medium has no bit timing (vcan, UDP), so the budget is
    /// advisory and the same plan may not fit a real bus.
    WarnNoBitTiming {
        /// Planned load, fraction.
        load: f64,
        /// Whether it would exceed the limit on a real bus.
        over_limit: bool,
    },
    /// Over the limit on a real bus, run anyway because forced.
    Forced(LoadError),
}

/// Refuses a planned load above [`MAX_PLANNED_LOAD`] on a medium with bit timing unless
/// `force`; on media without bit timing it only warns.
pub fn check_planned_load(
    budget: &BusBudget,
    has_bit_timing: bool,
    force: bool,
) -> Result<LoadVerdict, LoadError> {
    let over = budget.load > MAX_PLANNED_LOAD;
    if !has_bit_timing {
        return Ok(LoadVerdict::WarnNoBitTiming {
            load: budget.load,
            over_limit: over,
        });
    }
    if !over {
        return Ok(LoadVerdict::Ok);
    }
    let error = LoadError {
        load: budget.load,
        limit: MAX_PLANNED_LOAD,
        rate_hz: budget.plan.rate_hz,
        bitrate: budget.plan.bitrate,
        max_rate_hz: budget.max_rate_hz(MAX_PLANNED_LOAD),
    };
    if force {
        Ok(LoadVerdict::Forced(error))
    } else {
        Err(error)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CanId;

    #[test]
    fn frame_bits_follow_the_formula() {
        assert_eq!(frame_bits(false, 0), 55);
        assert_eq!(frame_bits(false, 8), 135);
        assert_eq!(frame_bits(true, 8), 160);
        let f = CanFrame::new_data(CanId::Extended(1), &[0; 3]).unwrap();
        assert_eq!(bits_of(&f), Some(110));
        let r = CanFrame::new_remote(CanId::Standard(1), 8).unwrap();
        assert_eq!(bits_of(&r), Some(55));
        let fd = CanFrame::new_fd(CanId::Standard(1), &[0; 12], false, false).unwrap();
        assert_eq!(bits_of(&fd), None);
    }

    #[test]
    fn load_sums_the_frames_of_a_cycle() {
        let b = BusBudget::of(TrafficPlan::at_rate(1000.0)).unwrap();
        let per_cycle: u32 = spec::MESSAGES
            .iter()
            .filter(|m| m.id != spec::VALVE_STATUS_ID && spec::is_periodic(m))
            .map(|m| 55 + 10 * u32::from(m.dlc))
            .sum();
        let heartbeat = 55 + 10 * u32::from(spec::VALVE_STATUS.dlc);
        let expected = (f64::from(per_cycle) * 1000.0 + f64::from(heartbeat) * 10.0) / 1e6;
        assert!(
            (b.load - expected).abs() < 1e-12,
            "{} vs {expected}",
            b.load
        );
        assert!((b.bits_per_s() / 1e6 - b.load).abs() < 1e-12);
        // At the max rate the load is exactly the limit.
        let max = b.max_rate_hz(MAX_PLANNED_LOAD);
        let at_max = BusBudget::of(TrafficPlan::at_rate(max)).unwrap();
        assert!((at_max.load - MAX_PLANNED_LOAD).abs() < 1e-9);
        // Sending pressures less often raises the max rate.
        let mut sparse = TrafficPlan::at_rate(1000.0);
        sparse.pressures_every = 10;
        assert!(BusBudget::of(sparse).unwrap().max_rate_hz(0.5) > max);
    }

    #[test]
    fn refusal_and_warnings() {
        let high = BusBudget::of(TrafficPlan::at_rate(5000.0)).unwrap();
        assert!(high.load > MAX_PLANNED_LOAD);
        let err = check_planned_load(&high, true, false).unwrap_err();
        assert_eq!(err.rate_hz, 5000.0);
        assert_eq!(err.max_rate_hz, high.max_rate_hz(0.5));
        let text = err.to_string();
        assert!(text.contains("exceeds the 50 % limit"), "{text}");
        assert!(matches!(
            check_planned_load(&high, true, true),
            Ok(LoadVerdict::Forced(_))
        ));
        assert_eq!(
            check_planned_load(&high, false, false),
            Ok(LoadVerdict::WarnNoBitTiming {
                load: high.load,
                over_limit: true
            })
        );
        let low = BusBudget::of(TrafficPlan::at_rate(100.0)).unwrap();
        assert_eq!(check_planned_load(&low, true, false), Ok(LoadVerdict::Ok));
    }

    #[test]
    fn bad_plans_are_rejected() {
        assert_eq!(
            BusBudget::of(TrafficPlan::at_rate(0.0)),
            Err(PlanError::Rate(0.0))
        );
        let mut p = TrafficPlan::at_rate(1000.0);
        p.bitrate = 0;
        assert_eq!(BusBudget::of(p), Err(PlanError::Bitrate(0)));
        p.bitrate = 500_000;
        p.pressures_every = 0;
        assert_eq!(BusBudget::of(p), Err(PlanError::PressuresEvery));
    }
}
