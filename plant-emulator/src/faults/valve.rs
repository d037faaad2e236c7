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

use super::entries::MAX_ENTRIES;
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
    /// One generator per noise entry: an entry's draws do not depend on the others.
    noise_rngs: [ChaCha8Rng; MAX_ENTRIES],
    /// Per stuck_lvdt entry, the reading it holds while active.
    stuck_raw: [Option<i32>; MAX_ENTRIES],
    stats: ValveFaultStats,
}

impl ValveFaults {
    pub fn new(plan: FaultPlan) -> Self {
        Self {
            plan,
            noise_rngs: std::array::from_fn(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(plan.seed ^ NOISE_STREAM);
                // entry 0 keeps the stream of the one-entry plans before lists, bit for bit
                if i > 0 {
                    rng.set_stream(i as u64);
                }
                rng
            }),
            stuck_raw: [None; MAX_ENTRIES],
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
    /// entry acts on the spool it names, if the valve has it, in its own window.
    pub fn apply_positions(&mut self, cycle: u64, position_raw: &mut [i32]) {
        let limit = f64::from(ValveFeedback::POSITION_RAW_MAX);
        // one spool's active entries add up before rounding and clamping, as sensor noises do
        let mut noise_raw: [Option<f64>; MAX_EMULATOR_AXES] = [None; MAX_EMULATOR_AXES];
        for (n, rng) in self.plan.noise.iter().zip(&mut self.noise_rngs) {
            let Some(sum) = noise_raw.get_mut(n.axis) else {
                continue;
            };
            if n.axis < position_raw.len() && n.window().contains(cycle) && n.std_m > 0.0 {
                let z: f64 = rng.sample(StandardNormal);
                let delta = z * n.std_m / POSITION_LSB_M;
                *sum = Some(sum.map_or(delta, |s| s + delta));
            }
        }
        for (axis, sum) in noise_raw.iter().enumerate() {
            if let (Some(delta), Some(raw)) = (sum, position_raw.get_mut(axis)) {
                *raw = (f64::from(*raw) + delta.round()).clamp(-limit, limit) as i32;
                self.stats.by_axis[axis].noisy += 1;
            }
        }
        if noise_raw.iter().any(Option::is_some) {
            self.stats.noisy += 1;
        }
        let mut stuck = [false; MAX_EMULATOR_AXES];
        for (s, held) in self.plan.stuck_lvdt.iter().zip(&mut self.stuck_raw) {
            match position_raw.get_mut(s.axis) {
                Some(raw) if s.window().contains(cycle) => {
                    // frozen at the first reading inside the window (noise included: a stuck
                    // sensor repeats its last output exactly)
                    *raw = *held.get_or_insert(*raw);
                    if let Some(frozen) = stuck.get_mut(s.axis) {
                        *frozen = true;
                    }
                }
                _ => *held = None,
            }
        }
        for (st, _) in self.stats.by_axis.iter_mut().zip(stuck).filter(|(_, s)| *s) {
            st.lvdt_stuck += 1;
        }
        if stuck.contains(&true) {
            self.stats.lvdt_stuck += 1;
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
