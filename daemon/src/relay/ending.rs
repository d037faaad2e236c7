//! The end of a run in the relay: the valve's last safe command, then the device's end-of-run
//! steps (logged in the run), then the verdict and the summary ([`super::Action::RunEnded`]).

use analysis::RunSummary as SimRow;
use mcap_log::{EventCode, EventLevel, RunSummary};

use super::profile::DeviceProfile;
use super::run::{verdict, EndReason};
use super::{Action, CoreSignal, Relay, RunEnd, TxKind};
use crate::scenario::RunResult;

impl<P: DeviceProfile> Relay<P> {
    /// Ends the run in progress (if any): the valve's safe command, the run's last frame; once
    /// it has been sent, the device's end-of-run steps ([`Self::finish_run`]), then the summary
    /// and [`super::Action::RunEnded`].
    pub fn end_run(&mut self, now_ns: u64, reason: EndReason) {
        if self.run.as_ref().is_none_or(|r| r.ending.is_some()) {
            return;
        }
        let frames = self.safe_command(now_ns, &reason.to_string(), TxKind::Final);
        let Some(run) = &mut self.run else { return };
        let spawned = run.core.spawned_at_ns().is_some();
        if spawned && !run.core.exited && (run.core.lost || reason.is_error()) {
            self.actions.push_back(Action::SignalCore(CoreSignal::Kill));
        }
        run.ending = Some(reason);
        if frames == 0 {
            self.finish_run(now_ns);
        }
    }

    /// The run's last frame has left: the device's end-of-run steps begin, logged in the run
    /// (a CANopen device's safe writes and NMT); once they are done, [`Self::complete_run`].
    pub(super) fn finish_run(&mut self, now_ns: u64) {
        let Some(run) = &mut self.run else { return };
        let Some(reason) = run.ending.clone() else {
            return;
        };
        if run.closing {
            return;
        }
        run.closing = true;
        let text = format!("run ended: {reason}");
        let cycle = run.cycle_now();
        let (c, spawned) = (run.counts, run.core.spawned_at_ns().is_some());
        self.event(now_ns, cycle, EventLevel::Info, EventCode::RunStop, text);
        let explained = c.missed.triggers_unsent
            + c.missed.core_late
            + c.late_feedback
            + c.missed.feedback_rejected
            + c.missed.feedback_missing()
            + c.missed.unanswered_at_end();
        if spawned && explained != c.missed_feedback {
            // the counts are measured at their sources: a difference is a bookkeeping bug
            // (or a core that died mid-cycle), and the log says so
            let text = format!(
                "the core missed {} feedbacks; the relay accounts for {explained}: {} triggers \
                 unsent, {} handed to the core too late, {} late, {} rejected, {} never came, {} \
                 unanswered at the end",
                c.missed_feedback,
                c.missed.triggers_unsent,
                c.missed.core_late,
                c.late_feedback,
                c.missed.feedback_rejected,
                c.missed.feedback_missing(),
                c.missed.unanswered_at_end()
            );
            let code = EventCode::Other("missed_unexplained".into());
            self.event(now_ns, cycle, EventLevel::Warning, code, text);
        }
        if let Some(p) = self.run.as_mut().and_then(|r| r.pending.take()) {
            self.log_pending(p);
        }
        self.profile.end_run(now_ns);
        self.settle(now_ns);
    }

    /// Summarises the run once its device's end-of-run steps are over (at once for a device
    /// without any).
    pub(super) fn complete_if_closed(&mut self) {
        if self.run.as_ref().is_some_and(|r| r.closing) && !self.profile.is_closing() {
            self.complete_run();
        }
    }

    /// Ends the device's end-of-run steps where they are (the daemon is shutting down): the
    /// log says which were not done, and the run is summarised now.
    pub fn abandon_closing(&mut self, now_ns: u64, why: &str) {
        if !self.run.as_ref().is_some_and(|r| r.closing) || !self.profile.is_closing() {
            return;
        }
        let cycle = self.cycle_now();
        let text = format!(
            "end of run: not finished ({why}): no step after the notes above was done; the \
             device may still be operational"
        );
        let code = EventCode::Other("device".into());
        self.event(now_ns, cycle, EventLevel::Warning, code, text);
        self.complete_run();
    }

    /// The verdict, the summary, [`super::Action::RunEnded`].
    fn complete_run(&mut self) {
        let Some(mut run) = self.run.take() else {
            return;
        };
        let Some(reason) = run.ending.take() else {
            return;
        };
        let metrics = run.metrics.finish();
        let c = run.counts;
        let expected = run.req.cycles;
        let verdict = verdict(&reason, run.core.lost, &metrics, &c, expected);
        let started = run.core.spawned_at_ns().is_some();
        let summary = RunSummary {
            metrics,
            verdict,
            end_reason: reason.to_string(),
            lost_frames: c.lost,
            late_frames: c.late_feedback,
            rejected_frames: c.rejected,
            overruns: c.overruns,
            missed_feedback: c.missed_feedback,
            cycles_expected: expected,
            cycles_logged: c.cycles_logged,
            foreign_frames: c.foreign,
            sensor_stuck: c.sensor_stuck,
            sensor_saturated: c.sensor_saturated,
            alive_mismatches: c.alive_mismatches,
            refused_commands: c.refused_commands,
            triggers_sent: c.missed.triggers_sent,
            missed_triggers_unsent: c.missed.triggers_unsent,
            missed_core_late: c.missed.core_late,
            missed_feedback_rejected: c.missed.feedback_rejected,
            missed_feedback_missing: c.missed.feedback_missing(),
            missed_at_end: c.missed.unanswered_at_end(),
            waits: c.waits,
        };
        let r = &run.req;
        let result = RunResult {
            name: r.name.clone(),
            mcap: Default::default(),
            summary: SimRow::new(
                r.case,
                r.controller,
                r.timing.rate_hz(),
                r.delay_periods,
                &metrics,
            ),
            end_reason: reason.to_string(),
            verdict: verdict.as_str().to_owned(),
            cycles_expected: expected,
            cycles_logged: c.cycles_logged,
            late_feedback: c.late_feedback,
            missed_feedback: c.missed_feedback,
            rejected_frames: c.rejected,
            lost_frames: c.lost,
            foreign_frames: c.foreign,
            foreign_datagrams: c.foreign_datagrams,
            overruns: c.overruns,
            safe_commands: c.safe_commands,
            valve_lost: run.valve.lost,
            core_lost: run.core.lost,
            log_records_dropped: 0,
        };
        if started {
            self.runs_completed += 1;
        }
        self.status_changed = true;
        self.actions.push_back(Action::RunEnded(Box::new(RunEnd {
            reason,
            started,
            summary,
            result,
        })));
    }
}
