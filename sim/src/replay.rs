//! Deterministic replay of the core's controller from a run's logged cycles: the logged
//! measurements, misses, skipped grid points and resets fed to a controller rebuilt from the
//! log, every logged pilot command checked bit for bit (`spoolbench replay`).
//!
//! The core's per-cycle rules (`rt-core/src/rt/core_loop.rs`) are followed here as they stand:
//! a cycle with Feedback(k) steps the controller (resetting it first when leaving the safe state
//! or when the daemon asked for it, which the log shows as `recovered`); a miss predicts
//! (`Controller::step_missed`) unless the last command was a safe one, else holds; the
//! `max_misses`-th miss in a row sends the safe command; a skipped grid point is
//! `Controller::skip_cycle`; a non-finite output is the safe command with a reset. A valve of
//! several axes (`rt-core/src/rt/axes.rs`) follows them axis by axis, each with its own miss
//! count and safe state, and has one enable: an axis in its safe state disables the valve, the
//! other axes send 0 V flagged `SAFE_STATE` and reset their controllers at their next
//! measurement ([`ValveReplay`]).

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

/// One axis's core state between cycles that decides what its next cycle does.
struct CoreState {
    consecutive: u32,
    in_safe: bool,
    /// Its controller is reset before its next step: the valve was disabled by another axis.
    reset_pending: bool,
    last_pilot_v: f64,
    last_flags: CycleFlags,
    /// Whether its last command enabled the valve (after the valve's one enable).
    last_enable: bool,
}

/// One axis of the replay: its core state, the previous logged cycle (with its skipped-cycle
/// counter) and its counts.
struct AxisReplay {
    st: CoreState,
    prev: Option<(u64, u64)>,
    out: ReplayOutcome,
}

impl AxisReplay {
    fn new() -> Self {
        Self {
            // the core starts from its safe command (a miss before a first sample holds it)
            st: CoreState {
                consecutive: 0,
                in_safe: false,
                reset_pending: false,
                last_pilot_v: 0.0,
                last_flags: CycleFlags::SAFE,
                last_enable: false,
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
}

/// Where a replay of several axes parted from the log: the axis (its index) and why.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisDivergence {
    pub axis: usize,
    pub divergence: Divergence,
}

/// The core's rules over the axes of one valve (`rt-core/src/rt/axes.rs`), one logged cycle
/// of every axis at a time: each axis's own misses, safe state and controller, and the valve's
/// one enable (an axis in its safe state disables the valve: every other axis sends 0 V
/// flagged `SAFE_STATE` and is reset at its next measurement). With one axis these are the
/// single-axis rules exactly ([`CoreReplay`]).
pub struct ValveReplay {
    max_misses: u32,
    axes: Vec<AxisReplay>,
}

impl ValveReplay {
    /// The core of `axes` axes before its first cycle, `max_misses` misses in a row before an
    /// axis's safe command.
    pub fn new(axes: usize, max_misses: u32) -> Self {
        Self {
            max_misses,
            axes: (0..axes).map(|_| AxisReplay::new()).collect(),
        }
    }

    /// Cycle k as the core ran it over every axis (`cycles[i]`: axis i's logged cycle k,
    /// `controllers[i]` its controller, `reference(i, k)` its reference), checked against the
    /// log; returns each axis's pilot command, or the first axis (in axis order) that differs.
    pub fn cycle<C: Controller>(
        &mut self,
        controllers: &mut [C],
        reference: &mut dyn FnMut(usize, u64) -> RefSample,
        cycles: &[LoggedCycle],
    ) -> Result<Vec<f64>, AxisDivergence> {
        let n = self.axes.len();
        if controllers.len() != n || cycles.len() != n {
            return Err(AxisDivergence {
                axis: 0,
                divergence: Divergence {
                    cycle: cycles.first().map_or(0, |c| c.cycle),
                    why: format!(
                        "{} controller(s) and {} logged record(s) for a valve of {n} axes",
                        controllers.len(),
                        cycles.len()
                    ),
                },
            });
        }
        let at = |axis: usize, why: String| AxisDivergence {
            axis,
            divergence: Divergence {
                cycle: cycles[axis].cycle,
                why,
            },
        };
        let max = self.max_misses;
        let mut decided = Vec::with_capacity(n);
        for (i, ((a, controller), c)) in self
            .axes
            .iter_mut()
            .zip(controllers.iter_mut())
            .zip(cycles)
            .enumerate()
        {
            if c.cycle != cycles[0].cycle {
                return Err(at(
                    i,
                    format!(
                        "logged beside axis 0's cycle {} (the axes' records are not of one \
                         cycle)",
                        cycles[0].cycle
                    ),
                ));
            }
            advance_over_gap(controller, a.prev, c, &mut a.out).map_err(|w| at(i, w))?;
            let mut r = |k| reference(i, k);
            decided.push(decide_axis(controller, &mut r, max, c, a).map_err(|w| at(i, w))?);
        }
        // one valve, one enable: an axis in its safe state disables them all
        let valve_enable = decided.iter().all(|d| d.enable);
        let mut pilots = Vec::with_capacity(n);
        for (i, ((a, c), mut d)) in self.axes.iter_mut().zip(cycles).zip(decided).enumerate() {
            if !valve_enable && d.enable {
                d.pilot_v = 0.0;
                d.flags.safe_state = true;
                // its controller ran as if its command acted: started afresh when the valve is
                a.st.reset_pending = true;
            }
            check_axis(c, &d, a).map_err(|w| at(i, w))?;
            a.st.last_pilot_v = d.pilot_v;
            a.st.last_flags = d.flags;
            a.st.last_enable = d.enable && valve_enable;
            a.out.cycles_matched += 1;
            a.prev = Some((c.cycle, c.skipped_total));
            pilots.push(d.pilot_v);
        }
        Ok(pilots)
    }

    /// Each axis's counts so far; the diverging axis's with its `first_difference`.
    pub fn outcomes(&self, first_difference: Option<&AxisDivergence>) -> Vec<ReplayOutcome> {
        self.axes
            .iter()
            .enumerate()
            .map(|(i, a)| ReplayOutcome {
                first_difference: first_difference
                    .filter(|d| d.axis == i)
                    .map(|d| d.divergence.clone()),
                ..a.out.clone()
            })
            .collect()
    }
}

/// The core's rules for a one-axis run, one logged cycle at a time: what [`replay`] runs, and
/// what an offline closed loop with the bench's timing (`sim --timing-from`) drives its
/// controller with.
pub struct CoreReplay(ValveReplay);

impl CoreReplay {
    /// The core before its first cycle, `max_misses` misses in a row before the safe command.
    pub fn new(max_misses: u32) -> Self {
        Self(ValveReplay::new(1, max_misses))
    }

    /// Cycle `c` as the core ran it (the grid points skipped before it, then the cycle),
    /// checked against the log; returns the cycle's pilot command, or why it differs.
    pub fn cycle<C: Controller>(
        &mut self,
        controller: &mut C,
        reference: &mut dyn FnMut(u64) -> RefSample,
        c: &LoggedCycle,
    ) -> Result<f64, Divergence> {
        let mut r = |_: usize, k: u64| reference(k);
        self.0
            .cycle(
                std::slice::from_mut(controller),
                &mut r,
                std::slice::from_ref(c),
            )
            .map(|u| u[0])
            .map_err(|d| d.divergence)
    }

    /// The counts so far, with `first_difference` if one was found.
    pub fn outcome(&self, first_difference: Option<Divergence>) -> ReplayOutcome {
        let mut out = self.0.outcomes(None).remove(0);
        out.first_difference = first_difference;
        out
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

/// Replays the axes of a multi-axis run (`cycles[i]`: axis i's logged cycles in log order,
/// one record per axis per cycle) through their controllers: each axis's outcome, the axis
/// that differed first with its `first_difference`.
pub fn replay_axes<C: Controller>(
    controllers: &mut [C],
    reference: &mut dyn FnMut(usize, u64) -> RefSample,
    max_misses: u32,
    cycles: &[Vec<LoggedCycle>],
) -> Vec<ReplayOutcome> {
    let mut core = ValveReplay::new(cycles.len(), max_misses);
    let rows = cycles.iter().map(Vec::len).max().unwrap_or(0);
    for k in 0..rows {
        let row: Option<Vec<LoggedCycle>> = cycles.iter().map(|c| c.get(k).copied()).collect();
        let Some(row) = row else {
            let short = cycles.iter().position(|c| c.len() <= k).unwrap_or(0);
            let cycle = cycles.iter().find_map(|c| c.get(k)).map_or(0, |c| c.cycle);
            let d = AxisDivergence {
                axis: short,
                divergence: Divergence {
                    cycle,
                    why: "the log has no record of this axis for this cycle (the other axes \
                          have one)"
                        .to_owned(),
                },
            };
            return core.outcomes(Some(&d));
        };
        if let Err(d) = core.cycle(controllers, reference, &row) {
            return core.outcomes(Some(&d));
        }
    }
    core.outcomes(None)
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

/// What one axis decided in a cycle, before the valve's one enable.
struct Decided {
    pilot_v: f64,
    flags: CycleFlags,
    /// Whether the axis lets the valve be enabled.
    enable: bool,
}

/// Axis `a`'s own decision in cycle `c` (its reference checked first).
fn decide_axis<C: Controller>(
    controller: &mut C,
    reference: &mut dyn FnMut(u64) -> RefSample,
    max_misses: u32,
    c: &LoggedCycle,
    a: &mut AxisReplay,
) -> Result<Decided, String> {
    let (st, out) = (&mut a.st, &mut a.out);
    let r = reference(c.cycle);
    if r.position_m.to_bits() != c.ref_position_m.to_bits()
        || r.vel_m_s.to_bits() != c.ref_velocity_m_s.to_bits()
    {
        return Err(format!(
            "the rebuilt reference is ({:e} m, {:e} m/s), the log's ({:e} m, {:e} m/s)",
            r.position_m, r.vel_m_s, c.ref_position_m, c.ref_velocity_m_s
        ));
    }
    Ok(match c.position_m {
        Some(position_m) => {
            st.consecutive = 0;
            let mut flags = CycleFlags::default();
            // a reset the core did not decide itself was the daemon's (a re-armed safe state)
            if st.in_safe || std::mem::take(&mut st.reset_pending) || c.flags.recovered {
                controller.reset();
                out.resets += 1;
                st.in_safe = false;
                flags.recovered = true;
            }
            let u = controller.step(position_m, &r);
            if u.is_finite() {
                Decided {
                    pilot_v: u,
                    flags,
                    enable: true,
                }
            } else {
                controller.reset();
                out.resets += 1;
                let fault = CycleFlags {
                    controller_fault: true,
                    ..CycleFlags::SAFE
                };
                Decided {
                    pilot_v: 0.0,
                    flags: fault,
                    enable: false,
                }
            }
        }
        None => {
            out.missed += 1;
            st.consecutive = st.consecutive.saturating_add(1);
            if st.consecutive >= max_misses {
                st.in_safe = true;
                Decided {
                    pilot_v: 0.0,
                    flags: CycleFlags::SAFE,
                    enable: false,
                }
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
                Decided {
                    pilot_v: predicted.unwrap_or(st.last_pilot_v),
                    flags,
                    enable: st.last_enable,
                }
            }
        }
    })
}

/// Axis `a`'s command of cycle `c` (after the valve's one enable) against the log's.
fn check_axis(c: &LoggedCycle, d: &Decided, a: &mut AxisReplay) -> Result<(), String> {
    a.out.safe_cycles += u64::from(d.flags.safe_state);
    if d.flags != c.flags {
        return Err(format!(
            "the replayed command is flagged {}, the logged one {}",
            describe(d.flags),
            describe(c.flags)
        ));
    }
    if a.st.consecutive != c.consecutive_missed {
        return Err(format!(
            "the replay counts {} miss(es) in a row, the log {}",
            a.st.consecutive, c.consecutive_missed
        ));
    }
    if d.pilot_v.to_bits() != c.pilot_v.to_bits() {
        let input = match c.position_m {
            Some(p) => format!("from the measured position {p:e} m"),
            None => "without a measurement (predicted or held)".to_owned(),
        };
        return Err(format!(
            "the replayed pilot command {:e} V {input} differs from the logged {:e} V",
            d.pilot_v, c.pilot_v
        ));
    }
    Ok(())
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
