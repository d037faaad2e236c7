//! The relay's per-cycle path: CycleStart(k) -> the device's trigger; the device's feedback ->
//! Feedback(k) for the core; Command(k) -> the device's command; with the bookkeeping that goes
//! along (lost, late, rejected and foreign frames, the stuck-sensor check, the latch, the
//! cycle's log records). Nothing here allocates, locks or logs.

use can_protocol::transport::BusEvent;
use can_protocol::{CanFrame, ValveState};
use ipc_contract::{command_flags, feedback_flags, Command, CycleStart, Feedback};
use mcap_log::{CycleRecord, Direction, EventCode, EventLevel, HopStamps, TimingRecord};

use super::profile::{CycleFeedback, DeviceProfile, DeviceRx, Reject, Stream, MAX_AXES};
use super::run::{CorePhase, PendingCycle, Repeated};
use super::supervision::Rejected;
use super::{frame_record, slot, FeedbackSent, LogRecord, Relay, TxKind, NO_FAULT};

/// Whether the core commands its safe state: SAFE_STATE without STALE. A STALE command carrying
/// SAFE_STATE is the core's initial command (the safe one) held through a miss at the start of
/// a run, not the safe state of a lost loop.
fn entered_safe_state(cmd: &Command) -> bool {
    cmd.flags & command_flags::SAFE_STATE != 0 && cmd.flags & command_flags::STALE == 0
}

impl<P: DeviceProfile> Relay<P> {
    /// CycleStart(k) from the core, taken at `now_ns`: the device's trigger of cycle k.
    pub fn on_cycle_start(&mut self, now_ns: u64, cs: &CycleStart) {
        let k = cs.cycle;
        let frames = self.profile.trigger(k);
        self.queue(&frames, TxKind::Trigger { cycle: k });
        self.last_trigger = Some(k);
        let first = self.run.as_mut().and_then(|run| match run.core.phase {
            CorePhase::Starting { since_ns } if cs.run_id == run.req.run_id => {
                run.core.phase = CorePhase::Cycling { since_ns };
                run.valve.last_rx_ns = now_ns;
                Some(cs.run_id)
            }
            _ => None,
        });
        if let Some(id) = first {
            let text = format!("first cycle {k} of run {id:#x}");
            self.event(now_ns, k, EventLevel::Info, EventCode::RunStart, text);
        }
        self.settle(now_ns);
    }

    /// A frame from the bus, received at `t_rx_ns` (CLOCK_MONOTONIC).
    pub fn on_frame(&mut self, t_rx_ns: u64, frame: &CanFrame) {
        if self.run.is_some() {
            if let Some(rec) = frame_record(t_rx_ns, Direction::Rx, frame) {
                self.log.push_back(LogRecord::Frame(rec));
            }
        }
        match self.profile.on_frame(t_rx_ns, frame) {
            DeviceRx::Periodic {
                stream,
                cycle,
                alive_lost,
                feedback,
            } => {
                // the core is waiting: forward first, bookkeeping after
                if let Some(fb) = &feedback {
                    self.feedback_stream = Some(stream);
                    self.forward(fb);
                }
                if let Some(c) = cycle {
                    self.count_gap(t_rx_ns, stream, c, alive_lost);
                }
                match feedback {
                    Some(fb) => self.note_state(t_rx_ns, fb.state, None),
                    None => self.device_heard(t_rx_ns),
                }
            }
            DeviceRx::Status { state, fault, lost } => {
                if let Some(run) = &mut self.run {
                    run.counts.lost += lost;
                }
                self.note_state(t_rx_ns, state, fault);
            }
            DeviceRx::Consumed => self.device_heard(t_rx_ns),
            DeviceRx::Rejected {
                stream,
                counter_seen,
                why,
            } => self.rejected(t_rx_ns, stream, counter_seen, why),
            DeviceRx::Foreign => {
                self.foreign_total += 1;
                if let Some(run) = &mut self.run {
                    run.counts.foreign += 1;
                }
            }
        }
        self.settle(t_rx_ns);
    }

    /// Feedback(k) for the core, when `fb` answers the cycle in progress for the first time.
    fn forward(&mut self, fb: &CycleFeedback) {
        let Some(last) = self.last_trigger else {
            return;
        };
        let s = slot(fb.cycle);
        if fb.cycle == last && self.forwarded[s] != fb.cycle {
            self.forwarded[s] = fb.cycle;
            if self.commanded_without[s] == fb.cycle {
                // in time for the trigger, but the core had already sent its cycle's command
                if let Some(run) = &mut self.run {
                    run.counts.missed.core_late += 1;
                }
            }
            let reset = self
                .run
                .as_mut()
                .is_some_and(|r| std::mem::take(&mut r.safe.reset_on_next_feedback));
            self.feedback = Some(Feedback {
                load_pa: fb.aux.load_pa,
                supply_pa: fb.aux.supply_pa,
                oil_temp_c: fb.aux.oil_temperature_c,
                valve_state: fb.state as u32,
                flags: if reset {
                    feedback_flags::RESET_CONTROLLER
                } else {
                    0
                },
                t_sync_tx_ns: self.trigger_tx_ns[s],
                t_can_rx_ns: fb.t_rx_ns,
                t_ipc_tx_ns: 0,
                ..Feedback::measured(fb.cycle, &fb.positions_m)
            });
        } else if fb.cycle < last {
            let Some(run) = &mut self.run else { return };
            run.counts.late_feedback += 1;
            if run.caps.allow(Repeated::LateFeedback) {
                let text = format!(
                    "feedback of cycle {} arrived after the trigger of cycle {last}",
                    fb.cycle
                );
                self.event(
                    fb.t_rx_ns,
                    last,
                    EventLevel::Warning,
                    EventCode::LateFrame,
                    text,
                );
            }
        }
    }

    /// Lost frames of a periodic stream, exactly, from the trigger the frame's cycle answers
    /// (any burst length); the alive counter's gap, where the protocol has one, must agree, or
    /// the frame is an E2E inconsistency (`alive_mismatch`).
    fn count_gap(&mut self, now_ns: u64, stream: Stream, cycle: u64, alive_lost: Option<u8>) {
        let Some(seq) = self.ledger.seq_of(cycle) else {
            return;
        };
        // a stream on every N-th Sync is counted on its own grid (a frame off it: the device
        // and the bench disagree on N, and the gap is not counted)
        let Some(stream_seq) = self.ledger.seq_in(usize::from(stream.0), cycle) else {
            return;
        };
        let Some(run) = &mut self.run else { return };
        let Some(gaps) = run.valve.gaps.get_mut(usize::from(stream.0)) else {
            return;
        };
        let of_run = run
            .valve
            .first_trigger_seq
            .is_some_and(|first| seq >= first);
        if of_run && self.feedback_stream == Some(stream) && gaps.is_new(stream_seq) {
            run.counts.missed.feedback_accepted += 1;
            run.counts.missed.last_feedback_seq = Some(seq);
            run.counts.missed.rejected_since_feedback = 0;
        }
        let gap = gaps.accepted(stream_seq, alive_lost);
        run.counts.lost += gap.lost;
        if gap.alive_mismatch {
            run.counts.alive_mismatches += 1;
            if run.caps.allow(Repeated::AliveMismatch) {
                let text = format!(
                    "stream {} frame of cycle {cycle}: the alive counter shows {} lost, the cycle \
                     {} (frame used)",
                    stream.0,
                    alive_lost.unwrap_or(0),
                    gap.lost
                );
                let code = EventCode::Other("alive_mismatch".into());
                self.event(now_ns, cycle, EventLevel::Warning, code, text);
            }
        }
    }

    fn rejected(&mut self, now_ns: u64, stream: Option<Stream>, counter_seen: bool, why: Reject) {
        let Some(run) = &mut self.run else { return };
        run.counts.rejected += 1;
        if stream.is_some() && stream == self.feedback_stream {
            run.counts.missed.feedback_rejected += 1;
            run.counts.missed.rejected_since_feedback += 1;
        }
        let how = if counter_seen {
            Rejected::CounterSeen
        } else {
            Rejected::CounterUnseen
        };
        if let Some(g) = stream.and_then(|s| run.valve.gaps.get_mut(usize::from(s.0))) {
            g.rejected(how);
        }
        if run.caps.allow(Repeated::RejectedFrame) {
            let cycle = run.cycle_now();
            let text = why.to_string();
            self.event(
                now_ns,
                cycle,
                EventLevel::Warning,
                EventCode::RejectedFrame,
                text,
            );
        }
    }

    /// A valid frame of the device: it is alive (and back, if it was reported lost).
    fn device_heard(&mut self, now_ns: u64) {
        let Some(run) = &mut self.run else { return };
        run.valve.last_rx_ns = now_ns;
        if std::mem::take(&mut run.valve.lost) {
            let cycle = run.cycle_now();
            let code = EventCode::Other("valve_back".into());
            let text = "the valve answers again".to_owned();
            self.event(now_ns, cycle, EventLevel::Info, code, text);
        }
    }

    /// The device's state (and fault: None keeps the last one reported).
    fn note_state(&mut self, now_ns: u64, state: ValveState, fault: Option<&'static str>) {
        let fault = fault.unwrap_or(self.valve.map_or(NO_FAULT, |v| v.1));
        let fault = if state == ValveState::Fault {
            fault
        } else {
            NO_FAULT
        };
        let before = self.valve.replace((state, fault));
        self.device_heard(now_ns);
        if before == Some((state, fault)) {
            return;
        }
        self.status_changed = true;
        let (level, code) = if state == ValveState::Fault {
            (EventLevel::Error, EventCode::Fault)
        } else {
            (EventLevel::Info, EventCode::StateChange)
        };
        let text = if state == ValveState::Fault && fault == NO_FAULT {
            "valve Fault (fault code not reported yet)".to_owned()
        } else {
            format!("valve {} (fault {fault})", state.name())
        };
        self.event(now_ns, self.cycle_now(), level, code, text);
    }

    /// An error frame (a bus condition), received at `t_rx_ns`: logged with the run.
    pub fn on_bus_event(&mut self, t_rx_ns: u64, event: BusEvent, error_frame: &CanFrame) {
        if self.run.is_none() {
            return;
        }
        if let Some(rec) = frame_record(t_rx_ns, Direction::Rx, error_frame) {
            self.log.push_back(LogRecord::Frame(rec));
        }
        let code = EventCode::Other("bus_event".into());
        let text = format!("bus event {event:?}");
        self.event(t_rx_ns, self.cycle_now(), EventLevel::Warning, code, text);
    }

    /// Command(k) from the core, taken at `now_ns`: the device's command of cycle k (or its safe
    /// command while the safe state is latched, or for a command it cannot carry), the cycle's
    /// log records once it has been sent.
    pub fn on_command(&mut self, now_ns: u64, cmd: &Command) {
        if cmd.flags & command_flags::FINAL != 0 {
            self.on_final(now_ns, cmd);
            return;
        }
        let ours = self
            .run
            .as_ref()
            .is_some_and(|r| r.req.run_id == cmd.run_id);
        let pilots = cmd.pilots_v();
        let finite = pilots.as_slice().iter().all(|v| v.is_finite());
        let latched = ours && self.supervise(now_ns, cmd, finite);
        let enable = cmd.enable && finite && !latched;
        let pilot = if latched || !finite {
            pilots.map(|_| 0.0)
        } else {
            pilots
        };
        let (frames, sent_enable) = match self.profile.command(cmd.cycle, enable, &pilot) {
            Ok(frames) => (frames, enable),
            // never clamped: the valve gets the safe command for the cycle, and it is counted
            Err(refusal) => {
                if ours {
                    self.refused(now_ns, cmd.cycle, refusal);
                }
                (self.profile.safe_command(cmd.cycle), false)
            }
        };
        self.queue(&frames, TxKind::Command { cycle: cmd.cycle });
        if ours {
            self.note_missed(cmd);
            self.log_cycle(now_ns, cmd, sent_enable);
            self.note_core_state(now_ns, cmd);
        }
        self.settle(now_ns);
    }

    /// A command of the run computed without its cycle's feedback: if the feedback had been
    /// handed to the core already, the core was too late for it; otherwise the cycle is noted,
    /// for feedback that is handed over after the command.
    fn note_missed(&mut self, cmd: &Command) {
        let used = cmd.t_feedback_rx_ns != 0 && cmd.feedback_cycle == cmd.cycle;
        let Some(run) = &mut self.run else { return };
        if used {
            return;
        }
        let s = slot(cmd.cycle);
        if self.forwarded[s] == cmd.cycle {
            run.counts.missed.core_late += 1;
        } else {
            self.commanded_without[s] = cmd.cycle;
        }
    }

    fn refused(&mut self, now_ns: u64, cycle: u64, refusal: super::profile::Refusal) {
        let Some(run) = &mut self.run else { return };
        run.counts.refused_commands += 1;
        if run.caps.allow(Repeated::RefusedCommand) {
            let code = EventCode::Other("command_refused".into());
            let text =
                format!("the core's command does not fit the bus ({refusal}): safe command sent");
            self.event(now_ns, cycle, EventLevel::Error, code, text);
        }
    }

    /// The stuck-sensor check and the latch on one command of the run; returns whether the
    /// safe state is latched.
    fn supervise(&mut self, now_ns: u64, cmd: &Command, finite: bool) -> bool {
        let latch = self.supervision.latch_safe_state;
        let min_pilot_v = self.supervision.stuck_min_pilot_v;
        let Some(run) = &mut self.run else {
            return false;
        };
        // the demand the valve is given: none while disabled or latched (a disabled spool
        // resting at a stop is no stuck sensor)
        let driving = cmd.enable && finite && !run.safe.latched;
        let axes = cmd.axes();
        let mut trips = [None; MAX_AXES];
        for ((stuck, a), trip) in run.safe.stuck.iter_mut().zip(axes).zip(&mut trips) {
            let demand_v = if driving { a.pilot_v } else { 0.0 };
            *trip = stuck.observe(a.position_m, demand_v);
        }
        let several = axes.len() > 1;
        let sensors = self.profile.axes().map(|a| a.sensor);
        for (i, trip) in trips.into_iter().enumerate() {
            let Some(trip) = trip else { continue };
            let at_full_scale = sensors
                .as_slice()
                .get(i)
                .is_some_and(|s| s.at_full_scale(trip.position_m));
            let Some(run) = &mut self.run else {
                return false;
            };
            // latched whatever latch_safe_state says: the core cannot see this fault and would
            // never go safe by itself
            run.safe.latched = true;
            let axis = if several {
                format!("axis {i}: ")
            } else {
                String::new()
            };
            let frozen = format!(
                "{axis}position frozen at {:.7} m for {} cycles, {} of them with |pilot| >= {} V",
                trip.position_m, trip.frozen_cycles, trip.demand_cycles, min_pilot_v
            );
            // a reading at the sensor's full scale is what a spool beyond its range reads (a
            // loop gone unstable, e.g. starved of feedback): not the frozen sensor the check
            // is for, so it is counted and logged under its own cause
            let (code, text) = if at_full_scale {
                run.counts.sensor_saturated += 1;
                let text = format!(
                    "{frozen}, at the sensor's full scale: the spool beyond the sensor's range (a \
                     loop gone unstable); safe state latched until re-armed"
                );
                ("sensor_saturated", text)
            } else {
                run.counts.sensor_stuck += 1;
                let text = format!(
                    "{frozen}, within the sensor's range: stuck sensor (or a jammed spool); safe \
                     state latched until re-armed"
                );
                ("sensor_stuck", text)
            };
            self.event(
                now_ns,
                cmd.cycle,
                EventLevel::Error,
                EventCode::Other(code.into()),
                text,
            );
        }
        let Some(run) = &mut self.run else {
            return false;
        };
        if latch && entered_safe_state(cmd) && !run.safe.latched {
            run.safe.latched = true;
            let text = "safe state latched: the valve stays disabled until re-armed \
                        (POST /runs/rearm, spoolbench ctl rearm) or the next run"
                .to_owned();
            self.event(
                now_ns,
                cmd.cycle,
                EventLevel::Error,
                EventCode::SafeState,
                text,
            );
        }
        self.run.as_ref().is_some_and(|r| r.safe.latched)
    }

    /// The cycle's records, kept until its command has been sent (the last hop of its timing).
    fn log_cycle(&mut self, now_ns: u64, cmd: &Command, sent_enable: bool) {
        let hops = self.hop_stamps(cmd, now_ns);
        let Some(run) = &mut self.run else { return };
        let mut recs = [CycleRecord::default(); MAX_AXES];
        for (i, rec) in recs.iter_mut().enumerate().take(cmd.axes().len()) {
            *rec = CycleRecord::from_command_axis(cmd, i, &run.req.timing);
            // what went to the valve: a latched safe state disables the core's command
            rec.enabled = sent_enable;
            // the core's safe command after too many misses has no measurement either (NaN
            // position, no feedback time) but is not flagged STALE: mark it so that it stays
            // out of the metrics like the other cycles without feedback
            rec.stale |= cmd.t_feedback_rx_ns == 0 && rec.position_m.is_nan();
        }
        // the run's metrics are axis 0's (per-axis metrics come with the dual-spool reports)
        recs[0].push_metrics(&mut run.metrics);
        let axes = cmd.axes().len();
        let timing = TimingRecord {
            hops,
            ..TimingRecord::from_command(cmd)
        };
        if let Some(p) = run.pending.replace(PendingCycle { recs, axes, timing }) {
            // its command was never reported sent: logged without the last hop
            self.log_pending(p);
        }
        let run = self.run.as_mut().expect("checked above");
        run.counts.cycles_logged += 1;
        run.last_cycle = Some(cmd.cycle);
        run.counts.missed_feedback = cmd.missed_feedback_total;
        run.counts.overruns = cmd.overruns_total;
    }

    /// Cycle `cycle`'s command was handed to the transport at `t_tx_ns` (0: the send failed).
    pub(super) fn cycle_sent(&mut self, cycle: u64, t_tx_ns: u64) {
        let Some(run) = &mut self.run else { return };
        let Some(mut p) = run.pending.take_if(|p| p.recs[0].cycle == cycle) else {
            return;
        };
        p.timing.hops.t_pilot_tx_ns = t_tx_ns;
        self.log_pending(p);
    }

    /// A cycle's records into the log: axis 0 with the cycle's timing, then the other axes.
    pub(super) fn log_pending(&mut self, p: PendingCycle) {
        self.log.push_back(LogRecord::Cycle(p.recs[0], p.timing));
        for rec in &p.recs[1..p.axes.min(MAX_AXES)] {
            self.log.push_back(LogRecord::AxisCycle(*rec));
        }
    }

    /// Every stamp of the cycle along the round trip: the core's (in `cmd`), the relay's of
    /// the feedback it published for that cycle (none if the command was not computed from it),
    /// and `t_cmd_rx_ns` (the command taken); the send of the command comes in `cycle_sent`.
    fn hop_stamps(&self, cmd: &Command, t_cmd_rx_ns: u64) -> HopStamps {
        let fed = cmd.t_feedback_rx_ns != 0 && cmd.feedback_cycle == cmd.cycle;
        let s = self.fed[slot(cmd.cycle)];
        let fb = if fed && s.cycle == cmd.cycle && s.t_ipc_tx_ns != 0 {
            s
        } else {
            FeedbackSent::default()
        };
        HopStamps {
            t_sched_ns: cmd.t_sched_ns,
            t_wake_ns: cmd.t_wake_ns,
            t_sync_tx_ns: fb.t_sync_tx_ns,
            t_can_rx_ns: fb.t_can_rx_ns,
            t_ipc_tx_ns: fb.t_ipc_tx_ns,
            t_feedback_rx_ns: if fed { cmd.t_feedback_rx_ns } else { 0 },
            t_cmd_tx_ns: cmd.t_cmd_tx_ns,
            t_cmd_rx_ns,
            t_pilot_tx_ns: 0,
        }
    }

    /// The core's safe-state and held-command transitions, as events.
    fn note_core_state(&mut self, now_ns: u64, cmd: &Command) {
        let Some(run) = &mut self.run else { return };
        let safe = entered_safe_state(cmd);
        if safe {
            run.counts.safe_commands += 1;
        }
        let safe_changed = safe != std::mem::replace(&mut run.safe.core_safe, safe);
        let stale = cmd.flags & command_flags::STALE != 0;
        let stale_began = stale && !std::mem::replace(&mut run.safe.stale, stale);
        if safe_changed {
            let (level, text) = if safe {
                let n = cmd.consecutive_missed;
                let text =
                    format!("the core commands the safe state ({n} feedback misses in a row)");
                (EventLevel::Error, text)
            } else {
                (EventLevel::Info, "the core left the safe state".to_owned())
            };
            self.event(now_ns, cmd.cycle, level, EventCode::SafeState, text);
        }
        if stale_began {
            let text = format!(
                "no feedback for cycle {} in time: the core sent its controller's miss command (a prediction, or the previous command held)",
                cmd.cycle
            );
            self.event(
                now_ns,
                cmd.cycle,
                EventLevel::Warning,
                EventCode::MissedFeedback,
                text,
            );
        }
    }
}
