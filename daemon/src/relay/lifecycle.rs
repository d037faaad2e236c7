//! The run's life in the relay: start and the device's bring-up, the core started, lost, hung
//! or exited, its statistics, stop and re-arm, the run's timers (its end: `ending.rs`).

use ipc_contract::{Command, CoreStats};
use mcap_log::{EventCode, EventLevel, HistogramRecord};

use super::profile::{DeviceError, DeviceEvent, DeviceProfile};
use super::run::{CorePhase, EndReason, RunRequest, RunState};
use super::{Action, CoreSignal, LogRecord, RearmError, Relay, StartError, TxKind};

/// After the core's FINAL command, how long its final statistics may take, ns.
pub const FINAL_STATS_GRACE_NS: u64 = 1_000_000_000;
/// Beyond the run's duration and the start timeout, how long a run may take before it is ended
/// as hung, ns.
pub const RUN_OVERTIME_NS: u64 = 30_000_000_000;

/// What the shell learnt about the run's core process.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CoreEvent<'a> {
    /// iceoryx2 cleaned up the remains of a dead core.
    Died,
    /// No sample from the core for `silent_for_ms`; `alive`: its process still runs (it hangs).
    Silent { silent_for_ms: u64, alive: bool },
    /// The core of run `run` exited, `how` ("exit status 0", "killed by signal 9").
    Exited { run: &'a str, how: &'a str },
}

fn ms(ns: u64) -> u64 {
    ns / 1_000_000
}

impl<P: DeviceProfile> Relay<P> {
    /// Starts a run: the device's bring-up first; [`super::Action::StartCore`] follows once the
    /// device is ready (or the run ends with the device's error).
    pub fn start_run(&mut self, now_ns: u64, req: RunRequest) -> Result<(), StartError> {
        if let Some(run) = &self.run {
            return Err(StartError::Busy(run.req.name.clone()));
        }
        self.check_axes(&req.name, req.axes)?;
        let stuck = self.supervision.stuck_params(&req.timing);
        let timing = req.timing;
        // a new core numbers its cycles afresh: what the last run forwarded or commanded for a
        // cycle number says nothing about this run's
        self.forwarded.fill(u64::MAX);
        self.commanded_without.fill(u64::MAX);
        self.run = Some(RunState::new(
            req,
            stuck,
            self.foreign_datagrams_total,
            now_ns,
        ));
        self.status_changed = true;
        self.profile.begin_bring_up(now_ns, &timing);
        self.settle(now_ns);
        Ok(())
    }

    /// Whether run `name` with `axes` axes fits the device: its profile carries exactly as many
    /// (a profile carrying fewer cannot drive the others; more would leave spools undriven).
    pub fn check_axes(&self, name: &str, axes: usize) -> Result<(), StartError> {
        let device = self.profile.axes().len();
        if axes == device {
            return Ok(());
        }
        Err(StartError::Failed(format!(
            "run {name}: {axes} axes asked, the {} profile carries {device}",
            self.profile.name()
        )))
    }

    pub(super) fn on_bring_up(&mut self, now_ns: u64, result: Result<(), DeviceError>) {
        let Some(run) = &mut self.run else { return };
        if run.core.phase != CorePhase::BringUp {
            return;
        }
        let rate_hz = run.req.timing.rate_hz();
        if let Err(e) = result {
            let why = format!("the device is not ready: {e}");
            let code = EventCode::Other("device_not_ready".into());
            self.event(now_ns, 0, EventLevel::Error, code, why.clone());
            self.end_run(now_ns, EndReason::Error(why));
            return;
        }
        run.core.phase = CorePhase::Spawning;
        let name = self.profile.name();
        let text = format!("device ready ({name} profile) for the run's {rate_hz} Hz");
        let code = EventCode::Other("device_ready".into());
        self.event(now_ns, 0, EventLevel::Info, code, text);
        // a new run is an explicit command to enable: before the core's first command, one
        // disabled 0 V command, which a valve always obeys and which acknowledges a fault it
        // latched (it leaves Fault only through Disabled), e.g. its watchdog after a daemon that
        // died; without it the core would command a valve that refuses every command
        let frames = self.profile.safe_command(self.last_trigger.unwrap_or(0));
        self.queue(&frames, TxKind::Safe);
        let valve = self.valve.map_or("unknown", |v| v.0.name());
        let text = format!(
            "run start: disabled 0 V command first (valve {valve}; acknowledges a valve fault)"
        );
        self.event(now_ns, 0, EventLevel::Info, EventCode::StateChange, text);
        self.actions.push_back(Action::StartCore);
    }

    pub(super) fn on_device_event(&mut self, now_ns: u64, ev: DeviceEvent) {
        let cycle = self.cycle_now();
        match ev {
            DeviceEvent::Note(text) => {
                let code = EventCode::Other("device".into());
                self.event(now_ns, cycle, EventLevel::Info, code, text);
            }
            DeviceEvent::Lost(text) => {
                let code = EventCode::Other("device_lost".into());
                self.event(now_ns, cycle, EventLevel::Error, code, text);
                self.latch(now_ns);
            }
            DeviceEvent::Fault(text) => {
                self.event(now_ns, cycle, EventLevel::Error, EventCode::Fault, text);
                self.latch(now_ns);
            }
        }
    }

    /// The device's own supervision found it gone or faulted: the valve stays disabled until
    /// re-armed, as after the core's safe state.
    /// A latch already in force (a stuck sensor's, the core's) is kept and said so: the log
    /// shows the device's reaction either way.
    fn latch(&mut self, now_ns: u64) {
        let Some(run) = &mut self.run else { return };
        let text = if std::mem::replace(&mut run.safe.latched, true) {
            "safe state latched by the device's supervision, as it already was: the valve stays \
             disabled until re-armed or the next run"
        } else {
            "safe state latched by the device's supervision: the valve stays disabled until \
             re-armed or the next run"
        };
        let cycle = run.cycle_now();
        self.event(
            now_ns,
            cycle,
            EventLevel::Error,
            EventCode::SafeState,
            text.to_owned(),
        );
    }

    /// The shell started the run's core at `now_ns`.
    pub fn core_started(&mut self, now_ns: u64) {
        if let Some(run) = &mut self.run {
            if run.core.phase == CorePhase::Spawning {
                run.core.phase = CorePhase::Starting { since_ns: now_ns };
                self.status_changed = true;
            }
        }
    }

    /// The shell could not start the run's core.
    pub fn core_spawn_failed(&mut self, now_ns: u64, why: &str) {
        let Some(run) = &mut self.run else { return };
        run.core.lost = true;
        self.event(
            now_ns,
            0,
            EventLevel::Error,
            EventCode::CoreLost,
            why.to_owned(),
        );
        self.end_run(now_ns, EndReason::Error(why.to_owned()));
    }

    /// What happened to the core process.
    pub fn on_core(&mut self, now_ns: u64, ev: CoreEvent<'_>) {
        match ev {
            CoreEvent::Died => self.core_lost(
                now_ns,
                "the core died (iceoryx2 cleaned up its remains)",
                false,
            ),
            CoreEvent::Silent {
                silent_for_ms,
                alive,
            } => {
                let what = if alive { "alive but hung" } else { "gone" };
                let text = format!("core silent for {silent_for_ms} ms ({what})");
                self.core_lost(now_ns, &text, alive);
            }
            CoreEvent::Exited { run, how } => self.core_exited(now_ns, run, how),
        }
        self.settle(now_ns);
    }

    fn core_exited(&mut self, now_ns: u64, name: &str, how: &str) {
        let Some(run) = self.run.as_mut().filter(|r| r.req.name == name) else {
            return;
        };
        run.core.exited = true;
        let phase = run.core.phase;
        let why = format!("the core exited before the end of its run ({how})");
        match phase {
            CorePhase::Finished { .. } => self.end_run(now_ns, EndReason::Completed),
            CorePhase::Cycling { .. } => self.core_lost(now_ns, &why, false),
            _ => {
                run.core.lost = true;
                self.event(
                    now_ns,
                    0,
                    EventLevel::Error,
                    EventCode::CoreLost,
                    why.clone(),
                );
                self.end_run(now_ns, EndReason::Error(why));
            }
        }
    }

    /// The core was lost: relevant only while it is cycling (before its first cycle it is
    /// starting, and the start timeout covers it; after its FINAL command it is finishing).
    /// `hung`: its process is alive but silent; it is killed, as it would come back at any
    /// moment with stale commands.
    fn core_lost(&mut self, now_ns: u64, why: &str, hung: bool) {
        let Some(run) = &mut self.run else { return };
        if !run.core.is_cycling() {
            return;
        }
        if hung {
            self.actions.push_back(Action::SignalCore(CoreSignal::Kill));
        }
        run.core.lost = true;
        let cycle = run.cycle_now();
        self.event(
            now_ns,
            cycle,
            EventLevel::Error,
            EventCode::CoreLost,
            why.to_owned(),
        );
        self.end_run(now_ns, EndReason::CoreLost(why.to_owned()));
    }

    /// The core's FINAL command: the valve goes safe, the final statistics are due.
    pub(super) fn on_final(&mut self, now_ns: u64, cmd: &Command) {
        self.safe_command(now_ns, "the core ended its run", TxKind::Safe);
        if let Some(run) = self.run.as_mut().filter(|r| r.req.run_id == cmd.run_id) {
            if let CorePhase::Starting { since_ns } | CorePhase::Cycling { since_ns } =
                run.core.phase
            {
                run.core.phase = CorePhase::Finished {
                    since_ns,
                    final_at_ns: now_ns,
                };
            }
            run.counts.missed_feedback = run.counts.missed_feedback.max(cmd.missed_feedback_total);
            run.counts.overruns = run.counts.overruns.max(cmd.overruns_total);
        }
        self.settle(now_ns);
    }

    /// The device's safe command, its last frame sent as `last`, counted and logged with `why`;
    /// returns how many frames it has.
    pub(super) fn safe_command(&mut self, now_ns: u64, why: &str, last: TxKind) -> usize {
        let cycle = self.last_trigger.unwrap_or(0);
        let frames = self.profile.safe_command(cycle);
        self.queue(&frames, last);
        if let Some(run) = &mut self.run {
            run.counts.safe_commands += 1;
            let text = format!("valve commanded to its safe state (disabled, 0 V): {why}");
            self.event(
                now_ns,
                cycle,
                EventLevel::Warning,
                EventCode::SafeState,
                text,
            );
        }
        frames.as_slice().len()
    }

    /// The core's loop statistics, taken at `now_ns`; the final ones end the run.
    pub fn on_stats(&mut self, now_ns: u64, st: &CoreStats) {
        let Some(run) = &mut self.run else { return };
        if st.run_id != run.req.run_id {
            return;
        }
        run.counts.overruns = st.stats.overruns;
        run.counts.missed_feedback = st.stats.missed_feedback;
        run.counts.waits.core_spun = st.stats.feedback_spun;
        run.counts.waits.core_blocked = st.stats.feedback_blocked;
        let reason = if run.core.stop_requested {
            EndReason::Stopped
        } else {
            EndReason::Completed
        };
        for rec in HistogramRecord::from_core_stats(now_ns, st) {
            self.log.push_back(LogRecord::Histogram(rec));
        }
        if st.final_sample {
            self.end_run(now_ns, reason);
        }
    }

    /// The shell took a Command of the core while polling for it (`spun`) or in its ordinary
    /// wait: counted for the run it belongs to (the FINAL command answers no feedback).
    pub fn on_command_taken(&mut self, cmd: &Command, spun: bool) {
        let Some(run) = &mut self.run else { return };
        if cmd.run_id != run.req.run_id || cmd.flags & ipc_contract::command_flags::FINAL != 0 {
            return;
        }
        let w = &mut run.counts.waits;
        if spun {
            w.daemon_spun += 1;
        } else {
            w.daemon_blocked += 1;
        }
    }

    /// A stop request: the core ends its run cleanly (FINAL command, final statistics); a run
    /// whose device is still being brought up ends now. Returns the run's name.
    pub fn stop(&mut self, now_ns: u64) -> Option<String> {
        let run = self.run.as_mut()?;
        run.core.stop_requested = true;
        let name = run.req.name.clone();
        match run.core.phase {
            CorePhase::BringUp | CorePhase::Spawning => self.end_run(now_ns, EndReason::Stopped),
            _ => self
                .actions
                .push_back(Action::SignalCore(CoreSignal::Terminate)),
        }
        Some(name)
    }

    /// The explicit re-enable: clears the latched safe state of the run in progress. Refused
    /// while the core itself still commands the safe state (the cause is not gone).
    pub fn rearm(&mut self, now_ns: u64) -> Result<String, RearmError> {
        let run = self.run.as_mut().ok_or(RearmError::NoRun)?;
        if !run.safe.latched {
            return Err(RearmError::NotLatched(run.req.name.clone()));
        }
        if run.safe.core_safe {
            return Err(RearmError::StillSafe(run.req.name.clone()));
        }
        run.safe.latched = false;
        run.safe.reset_on_next_feedback = true;
        // a sensor still frozen trips the check again after its window
        for s in &mut run.safe.stuck {
            s.reset();
        }
        let (name, cycle) = (run.req.name.clone(), run.cycle_now());
        let text = "safe state re-armed by an explicit command: the valve follows the core again \
                    (controller reset on the next feedback)"
            .to_owned();
        let code = EventCode::Other("rearm".into());
        self.event(now_ns, cycle, EventLevel::Warning, code, text);
        Ok(name)
    }

    /// The transport's count of datagrams from strangers (UDP), read by the shell: the run's
    /// share of it is counted, with one warning event when the first ones appear.
    pub fn on_foreign_datagrams(&mut self, now_ns: u64, total: u64) {
        self.foreign_datagrams_total = total;
        let Some(run) = &mut self.run else { return };
        let n = total.saturating_sub(run.foreign_datagrams_base);
        let first = n > 0 && run.counts.foreign_datagrams == 0;
        run.counts.foreign_datagrams = n;
        if first {
            let text = format!(
                "{n} UDP datagram(s) from an address other than the bench's peer, dropped: \
                 another process is sending to the bench's port (count in the run's result)"
            );
            let code = EventCode::Other("foreign_datagrams".into());
            let cycle = run.cycle_now();
            self.event(now_ns, cycle, EventLevel::Warning, code, text);
        }
    }

    /// When [`Relay::on_timeout`] must next be called.
    #[must_use]
    pub fn poll_timeout(&self) -> Option<u64> {
        let mut next = self.profile.poll_timeout();
        let mut at = |t: u64| next = Some(next.map_or(t, |n| n.min(t)));
        let Some(run) = self.run.as_ref().filter(|r| r.ending.is_none()) else {
            return next;
        };
        let s = &self.supervision;
        match run.core.phase {
            CorePhase::Starting { since_ns } => at(since_ns + s.start_timeout_ms * 1_000_000 + 1),
            CorePhase::Cycling { .. } if !run.valve.lost => {
                at(run.valve.last_rx_ns + s.valve_silence_ms * 1_000_000 + 1)
            }
            CorePhase::Finished { final_at_ns, .. } => at(final_at_ns + FINAL_STATS_GRACE_NS + 1),
            _ => {}
        }
        if let Some(since) = run.core.spawned_at_ns() {
            at(since + self.overtime_limit_ns(run) + 1);
        }
        next
    }

    fn overtime_limit_ns(&self, run: &RunState) -> u64 {
        (run.req.duration_s * 1e9) as u64
            + self.supervision.start_timeout_ms * 1_000_000
            + RUN_OVERTIME_NS
    }

    /// Time has come to `now_ns`: the device's timers, the core's start timeout, the valve's
    /// silence, the final statistics' grace, the run's overtime.
    pub fn on_timeout(&mut self, now_ns: u64) {
        if self.profile.poll_timeout().is_some_and(|t| t <= now_ns) {
            self.profile.on_timeout(now_ns);
        }
        self.run_timers(now_ns);
        self.settle(now_ns);
    }

    fn run_timers(&mut self, now_ns: u64) {
        let Some(run) = self.run.as_ref().filter(|r| r.ending.is_none()) else {
            return;
        };
        let s = &self.supervision;
        let overtime = run
            .core
            .spawned_at_ns()
            .is_some_and(|since| now_ns.saturating_sub(since) > self.overtime_limit_ns(run));
        let silent_ns = now_ns.saturating_sub(run.valve.last_rx_ns);
        let (start_timeout_ms, valve_silence_ms) = (s.start_timeout_ms, s.valve_silence_ms);
        let cycle = run.cycle_now();
        match run.core.phase {
            CorePhase::Starting { since_ns }
                if now_ns.saturating_sub(since_ns) > start_timeout_ms * 1_000_000 =>
            {
                let text = format!("the core sent no cycle within {start_timeout_ms} ms");
                self.kill_and_end(now_ns, text, "the core did not start");
            }
            CorePhase::Cycling { .. }
                if !run.valve.lost && silent_ns > valve_silence_ms * 1_000_000 =>
            {
                if let Some(run) = &mut self.run {
                    run.valve.lost = true;
                }
                let text = format!("no frame from the valve for {} ms", ms(silent_ns));
                let code = EventCode::Other("valve_lost".into());
                self.event(now_ns, cycle, EventLevel::Error, code, text);
            }
            CorePhase::Finished { final_at_ns, .. }
                if now_ns.saturating_sub(final_at_ns) > FINAL_STATS_GRACE_NS =>
            {
                self.end_run(now_ns, EndReason::CompletedWithoutStats);
            }
            _ if overtime => {
                self.kill_and_end(now_ns, String::new(), "the run overran its duration");
            }
            _ => {}
        }
    }

    /// Kills the core and ends the run as an error; `event`: the core-lost event's text (none if
    /// empty).
    fn kill_and_end(&mut self, now_ns: u64, event: String, reason: &str) {
        let Some(run) = &mut self.run else { return };
        run.core.lost = true;
        self.actions.push_back(Action::SignalCore(CoreSignal::Kill));
        if !event.is_empty() {
            self.event(now_ns, 0, EventLevel::Error, EventCode::CoreLost, event);
        }
        self.end_run(now_ns, EndReason::Error(reason.to_owned()));
    }
}
