//! Unit tests of the relay with plain values and a virtual clock: a harness that plays the shell
//! (drains the outputs in the documented order, every send succeeding unless told otherwise) and
//! the valve's encoder, so each test writes frames and samples and reads back what the relay did.

mod axes;
mod device_end;
mod forward;
mod lifecycle;
mod pressures_every;
mod spoolbench_axes;

use can_protocol::{
    decode_unchecked, CanFrame, ConfigResult, CycleConfigAck, Encoder, Message, PilotCommand,
    ValveFeedback, ValvePressures, ValveState,
};
use ipc_contract::{
    command_flags, AxisCommand, Command, CoreStats, CycleStart, Feedback, LoopStats,
};
use timing::RunTiming;

use super::profile::DeviceProfile;
use super::spoolbench::SpoolbenchProfile;
use super::{Action, LogRecord, Relay, RunEnd, RunRequest, Transmit, TxKind};
use crate::config::Supervision;

pub const RUN_ID: u64 = 0x5EED;
/// The reference of every command, m.
pub const REF_M: f64 = 1e-3;
/// One cycle of virtual time at 1 kHz, ns.
pub const T_NS: u64 = 1_000_000;

/// The relay and everything it put out so far.
pub struct Harness<P: DeviceProfile = SpoolbenchProfile> {
    pub relay: Relay<P>,
    /// The valve's encoder (its alive counters).
    pub valve: Encoder,
    pub now: u64,
    pub sent: Vec<Transmit>,
    pub fed: Vec<Feedback>,
    pub log: Vec<LogRecord>,
    pub actions: Vec<Action>,
    /// The transport refuses the next this many sends.
    pub refuse_sends: u32,
    /// The core's count of missed feedback, as its commands carried it (its final statistics
    /// report it).
    pub core_missed: u64,
}

pub fn timing() -> RunTiming {
    RunTiming::new(1000.0).unwrap()
}

pub fn request(duration_s: f64) -> RunRequest {
    RunRequest {
        name: "unit".into(),
        run_id: RUN_ID,
        timing: timing(),
        cycles: timing().cycles(duration_s).unwrap(),
        duration_s,
        case: 3,
        controller: "C1",
        delay_periods: 1.0,
        axes: 1,
    }
}

/// Command(k) of the run: fresh feedback, the given position and pilot.
pub fn command(k: u64, position_m: f64, pilot_v: f64) -> Command {
    let axis = AxisCommand {
        pilot_v,
        flags: 0,
        ref_position_m: REF_M,
        position_m,
        err_m: REF_M - position_m,
        ..AxisCommand::SAFE
    };
    Command {
        run_id: RUN_ID,
        cycle: k,
        enable: true,
        flags: 0,
        feedback_cycle: k,
        axis: [axis; ipc_contract::MAX_AXES],
        t_sched_ns: k * T_NS,
        t_wake_ns: k * T_NS + 10,
        t_feedback_rx_ns: k * T_NS + 100,
        t_cmd_tx_ns: k * T_NS + 200,
        ..Command::SAFE
    }
}

/// The core's command of a cycle without feedback: the last one held, or its safe state.
pub fn held(k: u64, pilot_v: f64, safe: bool, missed: u64) -> Command {
    let flags = if safe {
        command_flags::SAFE_STATE
    } else {
        command_flags::STALE
    };
    let fresh = command(k, 0.0, 0.0);
    let axis = AxisCommand {
        flags,
        pilot_v: if safe { 0.0 } else { pilot_v },
        position_m: f64::NAN,
        consecutive_missed: missed as u32,
        ..fresh.axis[0]
    };
    Command {
        flags,
        enable: !safe,
        axis: [axis; ipc_contract::MAX_AXES],
        t_feedback_rx_ns: 0,
        missed_feedback_total: missed,
        consecutive_missed: missed as u32,
        ..fresh
    }
}

pub fn stats(final_sample: bool) -> Box<CoreStats> {
    Box::new(CoreStats {
        run_id: RUN_ID,
        cycle: 0,
        period_ns: T_NS,
        rt_bits: 0,
        final_sample,
        stats: LoopStats::new(),
    })
}

impl Harness {
    pub fn new() -> Self {
        Self::with(Supervision::default())
    }

    pub fn with(supervision: Supervision) -> Self {
        Harness::of(SpoolbenchProfile::new(), supervision)
    }
}

impl<P: DeviceProfile> Harness<P> {
    /// A relay driving `profile`.
    pub fn of(profile: P, supervision: Supervision) -> Self {
        Self {
            relay: Relay::new(profile, supervision),
            valve: Encoder::new(),
            now: 1_000_000_000,
            sent: Vec::new(),
            fed: Vec::new(),
            log: Vec::new(),
            actions: Vec::new(),
            refuse_sends: 0,
            core_missed: 0,
        }
    }

    /// What the shell does after each input.
    pub fn drain(&mut self) {
        loop {
            let mut busy = false;
            if let Some(fb) = self.relay.poll_feedback(self.now) {
                self.fed.push(fb);
                busy = true;
            }
            while let Some(tx) = self.relay.poll_transmit() {
                let ok = if self.refuse_sends > 0 {
                    self.refuse_sends -= 1;
                    false
                } else {
                    true
                };
                if ok {
                    self.sent.push(tx);
                }
                self.relay.on_transmitted(self.now, ok);
                busy = true;
            }
            while let Some(rec) = self.relay.poll_log() {
                self.log.push(rec);
                busy = true;
            }
            while let Some(a) = self.relay.poll_action() {
                self.actions.push(a);
                busy = true;
            }
            if !busy {
                break;
            }
        }
    }

    pub fn frame(&mut self, frame: CanFrame) {
        self.now += 1_000;
        self.relay.on_frame(self.now, &frame);
        self.drain();
    }

    pub fn cycle_start(&mut self, k: u64) {
        self.now = self.now.max(k * T_NS + 1_000_000_000);
        let cs = CycleStart {
            run_id: RUN_ID,
            cycle: k,
            period_ns: T_NS,
            ..CycleStart::default()
        };
        self.relay.on_cycle_start(self.now, &cs);
        self.drain();
    }

    pub fn core_sends(&mut self, cmd: &Command) {
        self.now += 1_000;
        self.core_missed = self.core_missed.max(cmd.missed_feedback_total);
        self.relay.on_command(self.now, cmd);
        self.drain();
    }

    /// The run ends as the core ends it (FINAL, final statistics); returns the end.
    pub fn finish(&mut self) -> RunEnd {
        let final_cmd = Command {
            run_id: RUN_ID,
            flags: command_flags::FINAL,
            ..Command::SAFE
        };
        self.core_sends(&final_cmd);
        let mut st = stats(true);
        st.stats.missed_feedback = self.core_missed;
        self.relay.on_stats(self.now, &st);
        self.drain();
        self.run_end()
    }

    /// The run's end, which must have come.
    pub fn run_end(&self) -> RunEnd {
        self.actions
            .iter()
            .find_map(|a| match a {
                Action::RunEnded(end) => Some((**end).clone()),
                _ => None,
            })
            .expect("the run ended")
    }

    /// The events logged with `code`, their texts.
    pub fn events(&self, code: &str) -> Vec<String> {
        self.log
            .iter()
            .filter_map(|r| match r {
                LogRecord::Event(e) if e.code.as_str() == code => Some(e.text.clone()),
                _ => None,
            })
            .collect()
    }

    pub fn cycles_logged(&self) -> Vec<mcap_log::CycleRecord> {
        self.log
            .iter()
            .filter_map(|r| match r {
                LogRecord::Cycle(c, _) => Some(*c),
                _ => None,
            })
            .collect()
    }
}

impl Harness<SpoolbenchProfile> {
    /// The valve sends `msg`.
    pub fn valve_sends(&mut self, msg: Message) {
        let frame = self.valve.encode(&msg).unwrap();
        self.frame(frame);
    }

    /// Starts a run of `duration_s` whose valve accepts the rate, and its core.
    pub fn start(&mut self, duration_s: f64) {
        self.start_bring_up(duration_s);
        self.answer_config(ConfigResult::Accepted, 1000.0);
        assert!(
            matches!(self.actions.last(), Some(Action::StartCore)),
            "{:?}",
            self.actions
        );
        self.now += 1_000;
        self.relay.core_started(self.now);
        self.drain();
    }

    pub fn start_bring_up(&mut self, duration_s: f64) {
        self.relay.start_run(self.now, request(duration_s)).unwrap();
        self.drain();
    }

    /// The valve answers the last CycleConfig sent.
    pub fn answer_config(&mut self, result: ConfigResult, rate_hz: f64) {
        let sequence = self
            .sent
            .iter()
            .rev()
            .find_map(|t| match decode_unchecked(&t.frame) {
                Ok((Message::CycleConfig(c), _)) => Some(c.sequence),
                _ => None,
            })
            .expect("a CycleConfig was sent");
        let ack = CycleConfigAck {
            sequence,
            result,
            rate_mhz: RunTiming::new(rate_hz).unwrap().rate_mhz(),
        };
        self.valve_sends(Message::CycleConfigAck(ack));
    }

    pub fn feedback_frame(&mut self, k: u64, position_m: f64) -> CanFrame {
        let fb = ValveFeedback::new(k as u32, ValveState::Active, position_m).unwrap();
        self.valve.encode(&Message::ValveFeedback(fb)).unwrap()
    }

    pub fn pressures(&mut self, k: u64) {
        let p = ValvePressures::new(k as u32, 5e6, 1e6, 45.0).unwrap();
        self.valve_sends(Message::ValvePressures(p));
    }

    /// One whole cycle: CycleStart(k), the valve's feedback, the core's command.
    pub fn full_cycle(&mut self, k: u64, position_m: f64, pilot_v: f64) {
        self.cycle_start(k);
        let f = self.feedback_frame(k, position_m);
        self.frame(f);
        self.core_sends(&command(k, position_m, pilot_v));
    }

    /// The PilotCommands sent, decoded, with their kind.
    pub fn pilot_commands(&self) -> Vec<(TxKind, PilotCommand)> {
        self.sent
            .iter()
            .filter_map(|t| match decode_unchecked(&t.frame) {
                Ok((Message::PilotCommand(c), _)) => Some((t.kind, c)),
                _ => None,
            })
            .collect()
    }
}
