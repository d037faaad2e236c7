//! Deterministic replay of the core's controller from a run's logged cycles: the logged
//! measurements, misses, skipped grid points and resets fed to a controller rebuilt from the
//! log, every logged pilot command checked bit for bit (`spoolbench replay`).
//!
//! The core's per-cycle rules (`rt-core/src/rt/core_loop.rs`) are followed here as they stand:
//! a cycle with Feedback(k) steps the controller (resetting it first when leaving the safe state
//! or when the daemon asked for it, which the log shows as `recovered`); a miss predicts
//! (`Controller::step_missed`) unless the last command was a safe one, else holds; the
//! `max_misses`-th miss in a row sends the safe command; a skipped grid point is
//! `Controller::skip_cycle`; a non-finite output is the safe command with a reset.

use controllers::Controller;
use reference::RefSample;

/// What the core's command of one cycle said about itself (its flags).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CycleFlags {
    /// No fresh measurement: the command was predicted or held.
    pub stale: bool,
    /// The safe command (0 V, disabled).
    pub safe_state: bool,
    /// The controller was reset before this cycle's step.
    pub recovered: bool,
    /// The controller returned a non-finite voltage (the safe command was sent instead).
    pub controller_fault: bool,
}

impl CycleFlags {
    const SAFE: CycleFlags = CycleFlags {
        stale: false,
        safe_state: true,
        recovered: false,
        controller_fault: false,
    };
}

/// One cycle as the run log has it: the core's inputs (its measurement, if it had one in time;
/// the grid points it skipped) and what it sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoggedCycle {
    pub cycle: u64,
    /// Feedback(k) as the core used it; `None`: it had none by its deadline (lost or late).
    pub position_m: Option<f64>,
    /// Grid points skipped after overruns since the start of the run, as of this cycle.
    pub skipped_total: u64,
    /// The reference the core sampled (checked against the rebuilt reference).
    pub ref_position_m: f64,
    pub ref_velocity_m_s: f64,
    /// The command the core computed.
    pub pilot_v: f64,
    pub flags: CycleFlags,
    /// Misses in a row at the end of the cycle.
    pub consecutive_missed: u32,
}

/// The first cycle where the replay and the log part, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    pub cycle: u64,
    pub why: String,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cycle {}: {}", self.cycle, self.why)
    }
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOutcome {
    /// Cycles replayed and found equal (up to the divergence, if any).
    pub cycles_matched: u64,
    /// Logged cycles in which the controller had no fresh measurement.
    pub missed: u64,
    /// Grid points skipped (advanced with `skip_cycle`).
    pub skipped: u64,
    /// Controller resets replayed (recoveries from the safe state, re-arms, faults).
    pub resets: u64,
    /// Cycles that sent the safe command.
    pub safe_cycles: u64,
    pub first_difference: Option<Divergence>,
}

impl ReplayOutcome {
    pub fn reproduced(&self) -> bool {
        self.first_difference.is_none()
    }
}

/// The core's state between cycles that decides what a cycle does.
struct CoreState {
    consecutive: u32,
    in_safe: bool,
    last_pilot_v: f64,
    last_flags: CycleFlags,
}

/// The core's rules, one logged cycle at a time: what [`replay`] runs, and what an offline
/// closed loop with the bench's timing (`sim --timing-from`) drives its controller with.
pub struct CoreReplay {
    max_misses: u32,
    st: CoreState,
    /// The previous logged cycle and its skipped-cycle counter.
    prev: Option<(u64, u64)>,
    out: ReplayOutcome,
}

impl CoreReplay {
    /// The core before its first cycle, `max_misses` misses in a row before the safe command.
    pub fn new(max_misses: u32) -> Self {
        Self {
            max_misses,
            // the core starts from its safe command (a miss before a first sample holds it)
            st: CoreState {
                consecutive: 0,
                in_safe: false,
                last_pilot_v: 0.0,
                last_flags: CycleFlags::SAFE,
            },
            prev: None,
            out: ReplayOutcome {
                cycles_matched: 0,
                missed: 0,
                skipped: 0,
                resets: 0,
                safe_cycles: 0,
                first_difference: None,
            },
        }
    }

    /// Cycle `c` as the core ran it (the grid points skipped before it, then the cycle),
    /// checked against the log; returns the cycle's pilot command, or why it differs.
    pub fn cycle<C: Controller>(
        &mut self,
        controller: &mut C,
        reference: &mut dyn FnMut(u64) -> RefSample,
        c: &LoggedCycle,
    ) -> Result<f64, Divergence> {
        let at = |why| Divergence {
            cycle: c.cycle,
            why,
        };
        advance_over_gap(controller, self.prev, c, &mut self.out).map_err(at)?;
        let max = self.max_misses;
        let u =
            replay_cycle(controller, reference, max, c, &mut self.st, &mut self.out).map_err(at)?;
        self.out.cycles_matched += 1;
        self.prev = Some((c.cycle, c.skipped_total));
        Ok(u)
    }

    /// The counts so far, with `first_difference` if one was found.
    pub fn outcome(&self, first_difference: Option<Divergence>) -> ReplayOutcome {
        ReplayOutcome {
            first_difference,
            ..self.out.clone()
        }
    }
}

/// Replays `cycles` (in log order) through `controller`, sampling `reference` per cycle, with
/// the core's `max_misses` (misses in a row before the safe command).
pub fn replay<C: Controller>(
    controller: &mut C,
    reference: &mut dyn FnMut(u64) -> RefSample,
    max_misses: u32,
    cycles: &[LoggedCycle],
) -> ReplayOutcome {
    let mut core = CoreReplay::new(max_misses);
    for c in cycles {
        if let Err(d) = core.cycle(controller, reference, c) {
            return core.outcome(Some(d));
        }
    }
    core.outcome(None)
}

/// The grid points between the previous logged cycle and this one: each must be one the core
/// skipped (its counter says so), else the log lacks cycles and the replay cannot go on.
fn advance_over_gap<C: Controller>(
    controller: &mut C,
    prev: Option<(u64, u64)>,
    c: &LoggedCycle,
    out: &mut ReplayOutcome,
) -> Result<(), String> {
    let (prev_cycle, prev_skipped) = match prev {
        Some((p, _)) if c.cycle <= p => {
            return Err(format!(
                "logged after cycle {p} (the log's cycles are out of order)"
            ))
        }
        Some((p, skipped)) => (Some(p), skipped),
        None => (None, 0),
    };
    let gap = prev_cycle.map_or(c.cycle, |p| c.cycle - p - 1);
    let skipped = c.skipped_total.saturating_sub(prev_skipped);
    if gap != skipped {
        let from = prev_cycle.map_or(0, |p| p + 1);
        return Err(format!(
            "the log has no record of {gap} cycle(s) from cycle {from}, of which the core skipped \
             {skipped}: records missing from the log, the replay cannot go on"
        ));
    }
    // the core's first cycle has no predecessor to advance from
    if prev_cycle.is_some() {
        for _ in 0..gap {
            controller.skip_cycle();
        }
    }
    out.skipped += gap;
    Ok(())
}

fn replay_cycle<C: Controller>(
    controller: &mut C,
    reference: &mut dyn FnMut(u64) -> RefSample,
    max_misses: u32,
    c: &LoggedCycle,
    st: &mut CoreState,
    out: &mut ReplayOutcome,
) -> Result<f64, String> {
    let r = reference(c.cycle);
    if r.position_m.to_bits() != c.ref_position_m.to_bits()
        || r.vel_m_s.to_bits() != c.ref_velocity_m_s.to_bits()
    {
        return Err(format!(
            "the rebuilt reference is ({:e} m, {:e} m/s), the log's ({:e} m, {:e} m/s)",
            r.position_m, r.vel_m_s, c.ref_position_m, c.ref_velocity_m_s
        ));
    }
    let (pilot_v, flags) = match c.position_m {
        Some(position_m) => {
            st.consecutive = 0;
            let mut flags = CycleFlags::default();
            // a reset the core did not decide itself was the daemon's (a re-armed safe state)
            if st.in_safe || c.flags.recovered {
                controller.reset();
                out.resets += 1;
                st.in_safe = false;
                flags.recovered = true;
            }
            let u = controller.step(position_m, &r);
            if u.is_finite() {
                (u, flags)
            } else {
                controller.reset();
                out.resets += 1;
                let fault = CycleFlags {
                    controller_fault: true,
                    ..CycleFlags::SAFE
                };
                (0.0, fault)
            }
        }
        None => {
            out.missed += 1;
            st.consecutive = st.consecutive.saturating_add(1);
            if st.consecutive >= max_misses {
                st.in_safe = true;
                (0.0, CycleFlags::SAFE)
            } else {
                let predicted = (!st.last_flags.safe_state)
                    .then(|| controller.step_missed(&r))
                    .flatten()
                    .filter(|u| u.is_finite());
                let flags = CycleFlags {
                    stale: true,
                    safe_state: st.last_flags.safe_state,
                    ..CycleFlags::default()
                };
                (predicted.unwrap_or(st.last_pilot_v), flags)
            }
        }
    };
    out.safe_cycles += u64::from(flags.safe_state);
    if flags != c.flags {
        return Err(format!(
            "the replayed command is flagged {}, the logged one {}",
            describe(flags),
            describe(c.flags)
        ));
    }
    if st.consecutive != c.consecutive_missed {
        return Err(format!(
            "the replay counts {} miss(es) in a row, the log {}",
            st.consecutive, c.consecutive_missed
        ));
    }
    if pilot_v.to_bits() != c.pilot_v.to_bits() {
        let input = match c.position_m {
            Some(p) => format!("from the measured position {p:e} m"),
            None => "without a measurement (predicted or held)".to_owned(),
        };
        return Err(format!(
            "the replayed pilot command {pilot_v:e} V {input} differs from the logged {:e} V",
            c.pilot_v
        ));
    }
    st.last_pilot_v = pilot_v;
    st.last_flags = flags;
    Ok(pilot_v)
}

/// The flags by name ("none" without any), for messages.
fn describe(f: CycleFlags) -> String {
    let names: Vec<&str> = [
        (f.stale, "STALE"),
        (f.safe_state, "SAFE_STATE"),
        (f.recovered, "RECOVERED"),
        (f.controller_fault, "CONTROLLER_FAULT"),
    ]
    .into_iter()
    .filter_map(|(on, name)| on.then_some(name))
    .collect();
    if names.is_empty() {
        "none".to_owned()
    } else {
        names.join("|")
    }
}

#[cfg(test)]
#[path = "replay_tests.rs"]
mod tests;
