//! Valve-side faults, applied to the feedback before it is encoded: a stuck LVDT, extra sensor
//! noise, each on the spool its plan entry names; and the emulator's own crash at a given Sync
//! cycle.

use can_protocol::codec::Message;
use can_protocol::scale::POSITION_LSB_M;
use can_protocol::ValveFeedback;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use serde::Serialize;

use super::plan::{CrashFault, CrashMode, FaultPlan};
use crate::emulator::{SyncReply, MAX_EMULATOR_AXES};

/// Decorrelates the noise generator from the transport injector's (same plan seed).
const NOISE_STREAM: u64 = 0x4C56_4454_4E4F_4953;

/// Counters of the valve-side faults.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ValveFaultStats {
    /// Feedback frames with a frozen position (on any spool).
    pub lvdt_stuck: u64,
    /// Feedback frames with extra noise (on any spool).
    pub noisy: u64,
    /// The same per spool, axis 0 first (a 1-spool valve's axis 1 stays 0).
    pub by_axis: [SpoolFaultStats; MAX_EMULATOR_AXES],
}

/// One spool's valve-side fault counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SpoolFaultStats {
    /// Feedback frames whose position of this spool was frozen.
    pub lvdt_stuck: u64,
    /// Feedback frames with extra noise on this spool's position.
    pub noisy: u64,
}

/// Applies the plan's valve-side faults to each feedback.
#[derive(Debug)]
pub struct ValveFaults {
    plan: FaultPlan,
    rng: ChaCha8Rng,
    stuck_raw: Option<i32>,
    stats: ValveFaultStats,
}

impl ValveFaults {
    pub fn new(plan: FaultPlan) -> Self {
        Self {
            plan,
            rng: ChaCha8Rng::seed_from_u64(plan.seed ^ NOISE_STREAM),
            stuck_raw: None,
            stats: ValveFaultStats::default(),
        }
    }

    pub fn stats(&self) -> ValveFaultStats {
        self.stats
    }

    /// The feedback frame the valve sends for `reply` (Sync(`cycle`)'s), the valve-side faults
    /// applied: `ValveFeedback2` for two spools, else `ValveFeedback`. One place, for the
    /// emulator process and for `sim --timing-from`, which must send what it sent.
    pub fn feedback_message(&mut self, cycle: u64, reply: &SyncReply) -> Message {
        match reply.feedback2 {
            Some(mut both) => {
                self.apply_positions(cycle, &mut both.position_raw);
                Message::ValveFeedback2(both)
            }
            None => {
                let mut feedback = reply.feedback;
                self.apply_feedback(cycle, &mut feedback);
                Message::ValveFeedback(feedback)
            }
        }
    }

    /// Alters the feedback answering Sync(`cycle`) (a 1-spool valve's: axis 0).
    pub fn apply_feedback(&mut self, cycle: u64, feedback: &mut ValveFeedback) {
        let mut raw = [feedback.position_raw, 0];
        self.apply_positions(cycle, &mut raw[..1]);
        feedback.position_raw = raw[0];
    }

    /// Alters the spools' positions (bus units, axis 0 first) answering Sync(`cycle`): each
    /// fault acts on the spool its plan entry names, if the valve has it.
    pub fn apply_positions(&mut self, cycle: u64, position_raw: &mut [i32]) {
        let limit = ValveFeedback::POSITION_RAW_MAX;
        if let Some(n) = self.plan.noise {
            if let Some(raw) = position_raw.get_mut(n.axis) {
                if n.window().contains(cycle) && n.std_m > 0.0 {
                    let z: f64 = self.rng.sample(StandardNormal);
                    let delta_raw = (z * n.std_m / POSITION_LSB_M).round();
                    *raw = (f64::from(*raw) + delta_raw).clamp(f64::from(-limit), f64::from(limit))
                        as i32;
                    self.stats.noisy += 1;
                    if let Some(st) = self.stats.by_axis.get_mut(n.axis) {
                        st.noisy += 1;
                    }
                }
            }
        }
        match self.plan.stuck_lvdt {
            Some(s) if s.window().contains(cycle) && s.axis < position_raw.len() => {
                // frozen at the first reading inside the window (noise included: a stuck
                // sensor repeats its last output exactly)
                let raw = *self.stuck_raw.get_or_insert(position_raw[s.axis]);
                position_raw[s.axis] = raw;
                self.stats.lvdt_stuck += 1;
                if let Some(st) = self.stats.by_axis.get_mut(s.axis) {
                    st.lvdt_stuck += 1;
                }
            }
            _ => self.stuck_raw = None,
        }
    }

    /// The crash due on Sync(`cycle`), if any: from `at_cycle` on (a bench that skipped that
    /// cycle number after an overrun must not spare the emulator).
    pub fn crash_due(&self, cycle: u64) -> Option<CrashFault> {
        self.plan.crash.filter(|c| cycle >= c.at_cycle)
    }
}

/// Ends the process as `mode` says. Never returns.
pub fn crash_now(mode: CrashMode) -> ! {
    match mode {
        CrashMode::Kill => {
            // SAFETY: raise() on the calling process with a valid signal number.
            unsafe {
                libc::raise(libc::SIGKILL);
            }
            // SIGKILL cannot be caught; should raise fail, abort is the next best death
            std::process::abort()
        }
        CrashMode::Abort => std::process::abort(),
        CrashMode::Exit => std::process::exit(70),
    }
}
