//! The control loop of the core: at t_k publish CycleStart(k), wait (until a deadline inside the
//! cycle) for Feedback(k), step each axis's controller, publish Command(k); hold or go safe on
//! misses. One wake-up, one CycleStart and one Feedback/Command pair per cycle for all axes; the
//! per-axis decision (and the valve's one enable) is `super::axes`.
//!
//! Policies, per axis (an axis's miss is a Feedback(k) that did not arrive, or did not measure
//! it):
//! - Feedback(k) is the only feedback used in cycle k. Older samples are drained and counted as
//!   stale; samples for a later cycle are counted and dropped.
//! - No Feedback(k) by `t_k + feedback_deadline_fraction * T`: the cycle counts a miss, flagged
//!   `STALE` (no fresh measurement), and asks the controller (`Controller::step_missed`): one
//!   with a model (C1, C2, C1-pred, C1-qs) runs its observer's time update alone and its law on
//!   the predicted state, and that command is published; one without (C3), or an observer
//!   before its first sample, makes the cycle publish the previous command again. A
//!   Feedback(k) that arrives after its cycle is never used: the next cycle drains it as stale.
//!   After `max_consecutive_misses` misses in a row it publishes the safe command (0 V,
//!   disabled, `SAFE_STATE`) until feedback returns; the first good cycle after that resets the
//!   controller (its observer state is stale) and is flagged `RECOVERED`; so is a feedback the
//!   daemon flags `feedback_flags::RESET_CONTROLLER` (it re-armed a latched safe state).
//! - Grid points skipped after an overrun: the controller advances over each
//!   (`Controller::skip_cycle`, the last command having gone on acting) before the next cycle.
//! - A non-finite controller output is never sent: that cycle publishes the safe command
//!   flagged `CONTROLLER_FAULT` and resets the controller.
//! - Any axis in its safe state (misses or fault) makes the whole valve safe (one valve, one
//!   enable): every axis 0 V, disabled, until it has left it (see `super::axes`).
//! - Overruns: see `rt::timer` (skip to the next future grid point, count, never catch up).
//! - At the end (duration reached or stop flag) the core publishes a final safe command flagged
//!   `FINAL` and a final `CoreStats` with `final_sample = true`.

use core::sync::atomic::{AtomicBool, Ordering};
use core::time::Duration;

use controllers::Controller;
use ipc_contract::{
    command_flags, default_run_id, monotonic_ns, Command, CoreStats, CycleStart, Feedback,
    LoopStats, StopReason, MAX_AXES,
};
use reference::RefSample;
use timing::RunTiming;

use crate::ports::CorePorts;
use crate::rt::axes::{self, AxisLoop};
use crate::rt::timer::PeriodicTimer;

/// A reference trajectory sampled by cycle index; any `FnMut(u64) -> RefSample` is one.
pub trait Reference {
    fn sample(&mut self, cycle: u64) -> RefSample;
}

impl<F: FnMut(u64) -> RefSample> Reference for F {
    fn sample(&mut self, cycle: u64) -> RefSample {
        self(cycle)
    }
}

/// Parameters of one run of the loop.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopConfig {
    /// Identifies the run in every sample (so a receiver tells a restarted core apart).
    pub run_id: u64,
    /// The run's timing (the period the timer runs on), built once by the caller.
    pub timing: RunTiming,
    /// The feedback wait ends at t_k + fraction * T; in (0, 1).
    pub feedback_deadline_fraction: f64,
    /// Misses in a row after which the safe command is sent; >= 1.
    pub max_consecutive_misses: u32,
    /// The run ends before grid index `total_cycles` (None: until the stop flag).
    pub total_cycles: Option<u64>,
    /// A `CoreStats` sample every this many cycles (0: only the final one).
    pub stats_every: u64,
    /// Cycle 0 starts this long after `run` is called (lets the daemon see the ports first).
    pub start_lead: Duration,
    /// After CycleStart(k) the loop polls for Feedback(k) this long, then blocks as with
    /// `Duration::ZERO` (no polling); never past the feedback deadline. Worth it only when the
    /// core has a CPU of its own (README, "The hot path without wake-ups").
    pub feedback_spin: Duration,
}

impl LoopConfig {
    /// Defaults for a run at `timing`: deadline 0.8 T, safe after 10 misses, stats every 1000
    /// cycles.
    pub fn new(timing: RunTiming) -> Self {
        Self {
            run_id: default_run_id(),
            timing,
            feedback_deadline_fraction: 0.8,
            max_consecutive_misses: 10,
            total_cycles: None,
            stats_every: 1000,
            start_lead: Duration::from_millis(10),
            feedback_spin: Duration::ZERO,
        }
    }

    pub fn validate(&self) -> Result<(), LoopError> {
        let f = self.feedback_deadline_fraction;
        if !(f.is_finite() && f > 0.0 && f < 1.0) {
            return Err(LoopError::Config {
                field: "feedback_deadline_fraction",
                why: format!("{f} is not in (0, 1)"),
            });
        }
        if self.max_consecutive_misses == 0 {
            return Err(LoopError::Config {
                field: "max_consecutive_misses",
                why: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error("loop configuration: {field}: {why}")]
    Config { field: &'static str, why: String },
}

/// What the loop returns at the end.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub run_id: u64,
    pub period_ns: u64,
    pub reason: StopReason,
    /// Last cycle that ran (None: none).
    pub last_cycle: Option<u64>,
    /// Boxed: the histograms are ~16 KiB.
    pub stats: Box<LoopStats>,
}

/// Outcome of the feedback wait of one cycle.
enum Wait {
    Got(Feedback, u64),
    Missed,
}

/// Takes pending feedback until Feedback(k) (older ones counted stale, later ones dropped);
/// None when nothing more is pending.
#[inline]
fn take_feedback(ports: &CorePorts, k: u64, st: &mut LoopStats) -> Option<Feedback> {
    loop {
        match ports.try_recv_feedback() {
            Ok(Some(f)) if f.cycle == k => return Some(f),
            Ok(Some(f)) if f.cycle < k => st.stale_feedback += 1,
            Ok(Some(_)) => st.future_feedback += 1,
            Ok(None) => return None,
            Err(_) => {
                st.ipc_errors += 1;
                return None;
            }
        }
    }
}

/// Waits for Feedback(k): polls the subscriber (a non-blocking receive) until `spin_end_ns`,
/// then blocks on the daemon's notifications until `deadline_ns`. `spin_end_ns` = 0: no poll.
#[inline]
fn await_feedback(
    ports: &CorePorts,
    k: u64,
    spin_end_ns: u64,
    deadline_ns: u64,
    st: &mut LoopStats,
) -> Wait {
    let spin_end_ns = spin_end_ns.min(deadline_ns);
    if spin_end_ns > 0 {
        loop {
            if let Some(f) = take_feedback(ports, k, st) {
                st.feedback_spun += 1;
                return Wait::Got(f, monotonic_ns());
            }
            if monotonic_ns() >= spin_end_ns {
                break;
            }
            core::hint::spin_loop();
        }
    }
    loop {
        if let Some(f) = take_feedback(ports, k, st) {
            st.feedback_blocked += 1;
            return Wait::Got(f, monotonic_ns());
        }
        let now = monotonic_ns();
        if now >= deadline_ns {
            return Wait::Missed;
        }
        if ports
            .wait_daemon(Duration::from_nanos(deadline_ns - now))
            .is_err()
        {
            // a broken wait would otherwise spin until the deadline
            st.ipc_errors += 1;
            return Wait::Missed;
        }
    }
}

/// Runs the loop on the calling thread until `cfg.total_cycles` or until `stop` is set.
///
/// `rt_bits` goes into every `CoreStats` (`RtReport::bits()`). Call `rt_setup::apply` before,
/// on the same thread.
pub fn run<C: Controller, R: Reference>(
    ports: &CorePorts,
    axes: &mut [AxisLoop<C, R>],
    cfg: &LoopConfig,
    rt_bits: u32,
    stop: &AtomicBool,
) -> Result<RunReport, LoopError> {
    cfg.validate()?;
    if axes.is_empty() || axes.len() > MAX_AXES {
        return Err(LoopError::Config {
            field: "axes",
            why: format!("{} axes, the loop runs 1..={MAX_AXES}", axes.len()),
        });
    }
    let period_ns = cfg.timing.period_ns();
    let deadline_offset_ns = (cfg.feedback_deadline_fraction * period_ns as f64) as u64;
    let spin_ns = cfg.feedback_spin.as_nanos() as u64;

    // everything the loop touches exists before the first cycle
    let mut snapshot = Box::new(CoreStats {
        run_id: cfg.run_id,
        cycle: 0,
        period_ns,
        rt_bits,
        final_sample: false,
        stats: LoopStats::new(),
    });
    let mut last_cmd = Command {
        run_id: cfg.run_id,
        axes: axes.len() as u32,
        ..Command::SAFE
    };
    let mut last_cycle: Option<u64> = None;
    let mut since_stats: u64 = 0;
    let mut skipped_past_end: u64 = 0;
    // the report's copy too: nothing is allocated once the first cycle has run
    let mut report_stats = Box::new(LoopStats::new());

    // samples from before this run must not be taken for cycle 0
    while let Ok(Some(_)) = ports.try_recv_feedback() {}
    let _ = ports.drain_daemon_events();

    let mut timer = PeriodicTimer::starting_in(cfg.start_lead.as_nanos() as u64, period_ns);
    let reason = loop {
        if stop.load(Ordering::Relaxed) {
            break StopReason::Stopped;
        }
        let tick = timer.wait_next(stop);
        if stop.load(Ordering::Relaxed) {
            break StopReason::Stopped;
        }
        if let Some(n) = cfg.total_cycles.filter(|&n| tick.cycle >= n) {
            // grid points n.. are past the run: not skipped cycles of it
            skipped_past_end = tick.cycle - n;
            break StopReason::Completed;
        }
        let k = tick.cycle;
        // grid points skipped since the last cycle: nothing was sent, the last command acted
        if let Some(prev) = last_cycle {
            for _ in prev + 1..k {
                axes::skip_cycle(axes);
            }
        }
        let st = &mut snapshot.stats;
        st.cycles_run += 1;
        st.skipped_cycles = timer.skipped_total();
        st.overruns = timer.overruns();
        let wake_latency_ns = tick.wake_latency_ns();
        st.wake_latency.record(wake_latency_ns);

        let cs = CycleStart {
            run_id: cfg.run_id,
            cycle: k,
            period_ns,
            t_sched_ns: tick.t_sched_ns,
            t_wake_ns: tick.t_wake_ns,
            t_tx_ns: 0,
        };
        let t_cs_tx = match ports.send_cycle_start(cs) {
            Ok(t) => t,
            Err(_) => {
                st.ipc_errors += 1;
                monotonic_ns()
            }
        };

        let spin_end_ns = if spin_ns > 0 { t_cs_tx + spin_ns } else { 0 };
        let deadline_ns = tick.t_sched_ns + deadline_offset_ns;
        let wait = await_feedback(ports, k, spin_end_ns, deadline_ns, st);
        let (fb, t_feedback_rx_ns) = match wait {
            Wait::Got(f, t_rx) => {
                st.feedback_rtt.record(t_rx.saturating_sub(t_cs_tx));
                (Some(f), t_rx)
            }
            Wait::Missed => (None, 0),
        };
        let mut cmd = axes::decide(
            axes,
            k,
            fb.as_ref(),
            cfg.max_consecutive_misses,
            &last_cmd,
            st,
        );
        cmd.t_feedback_rx_ns = t_feedback_rx_ns;
        cmd.t_sched_ns = tick.t_sched_ns;
        cmd.t_wake_ns = tick.t_wake_ns;
        cmd.wake_latency_ns = wake_latency_ns;
        cmd.overruns_total = st.overruns;
        cmd.skipped_total = st.skipped_cycles;
        cmd.missed_feedback_total = st.missed_feedback;
        cmd.stale_feedback_total = st.stale_feedback;
        cmd.exec_ns = monotonic_ns().saturating_sub(tick.t_wake_ns);
        match ports.send_command(cmd) {
            Ok(sent) => last_cmd = sent,
            Err(_) => {
                st.ipc_errors += 1;
                last_cmd = cmd;
            }
        }

        last_cycle = Some(k);
        since_stats += 1;
        if cfg.stats_every > 0 && since_stats >= cfg.stats_every {
            since_stats = 0;
            snapshot.cycle = k;
            if ports.send_stats(&snapshot).is_err() {
                snapshot.stats.ipc_errors += 1;
            }
        }
        let st = &mut snapshot.stats;
        st.exec
            .record(monotonic_ns().saturating_sub(tick.t_wake_ns));
    };

    // the end of the run: the daemon must put the valve in its safe state
    let fin = Command {
        run_id: cfg.run_id,
        axes: axes.len() as u32,
        cycle: last_cycle.map_or(0, |c| c + 1),
        flags: command_flags::SAFE_STATE | command_flags::FINAL,
        overruns_total: timer.overruns(),
        skipped_total: timer.skipped_total() - skipped_past_end,
        missed_feedback_total: snapshot.stats.missed_feedback,
        stale_feedback_total: snapshot.stats.stale_feedback,
        ..Command::SAFE
    };
    if ports.send_command(fin).is_err() {
        snapshot.stats.ipc_errors += 1;
    }
    snapshot.stats.overruns = timer.overruns();
    snapshot.stats.skipped_cycles = timer.skipped_total() - skipped_past_end;
    snapshot.cycle = last_cycle.unwrap_or(0);
    snapshot.final_sample = true;
    if ports.send_stats(&snapshot).is_err() {
        snapshot.stats.ipc_errors += 1;
    }
    *report_stats = snapshot.stats;
    Ok(RunReport {
        run_id: cfg.run_id,
        period_ns,
        reason,
        last_cycle,
        stats: report_stats,
    })
}
