//! Our own protocol (`spoolbench.dbc`: CRC and alive counter on every frame) as a device
//! profile: Sync(k) triggers cycle k, ValveFeedback(k) is its feedback (ValvePressures(k) its
//! auxiliary values), PilotCommand(k) its command, ValveStatus the heartbeat; the bring-up is
//! CycleConfig (the run's rate) answered by CycleConfigAck. With two axes (both spools of the
//! valve) ValveFeedback2/PilotCommand2 take the 1-axis pair's place. Decoding is can-protocol's
//! [`BenchReceiver`]; this file only maps its output onto the profile's vocabulary.

use can_protocol::bench_rx::{BenchReceiver, FromValve};
use can_protocol::codec::PilotCommand2;
use can_protocol::scale::{PILOT_LSB_V, POSITION_LSB_M};
use can_protocol::{
    spec, CanFrame, ConfigResult, CycleConfig, CycleConfigAck, Encoder, Message, MessageKind,
    PilotCommand, Sync,
};
use controllers::Actuator;
use timing::RunTiming;

use super::profile::{
    Axes, AxisSpec, CycleFeedback, DeviceError, DeviceEvent, DeviceProfile, DeviceRx, Frames,
    Refusal, Reject, SensorSpec, Stream, ValveAux,
};

/// ValveFeedback's frames, one per Sync.
pub const FEEDBACK: Stream = Stream(0);
/// ValvePressures' frames, one per Sync (or per N-th: `[device] pressures_every`).
pub const PRESSURES: Stream = Stream(1);
/// How long the valve has to answer one CycleConfig before it is sent again, ns.
pub const CONFIG_ANSWER_TIMEOUT_NS: u64 = 200_000_000;
/// CycleConfig requests sent before the bring-up fails (1 s in all).
pub const CONFIG_ATTEMPTS: u32 = 5;
/// Most axes our frames carry (`ValveFeedback2`/`PilotCommand2`: both spools of the valve).
pub const MAX_SPOOLBENCH_AXES: usize = 2;

/// Where the bring-up stands.
#[derive(Debug, Clone, PartialEq)]
enum BringUp {
    Idle,
    /// CycleConfig(`sequence`, `rate_mhz`) sent `attempts` times, answer due by `deadline_ns`.
    Asking {
        sequence: u8,
        rate_mhz: u32,
        attempts: u32,
        deadline_ns: u64,
    },
    /// Finished; the result until polled.
    Done(Option<Result<(), DeviceError>>),
}

/// The spoolbench protocol's device side, as the bench drives it.
#[derive(Debug)]
pub struct SpoolbenchProfile {
    /// 1 (ValveFeedback/PilotCommand) or 2 (ValveFeedback2/PilotCommand2).
    axes: usize,
    encoder: Encoder,
    rx: BenchReceiver,
    /// The last ValvePressures, carried with the next feedback.
    aux: ValveAux,
    /// Syncs per ValvePressures (cycles k % N == 0 carry one).
    pressures_every: u64,
    bring_up: BringUp,
    sequence: u8,
    /// The one bring-up frame waiting to be sent.
    tx: Option<CanFrame>,
    event: Option<DeviceEvent>,
}

impl Default for SpoolbenchProfile {
    fn default() -> Self {
        Self::new()
    }
}

/// A rate in mHz as text, in Hz ("2000 Hz"), or as it came when it is none of the bench's.
fn rate_text(rate_mhz: u32) -> String {
    RunTiming::from_rate_mhz("Rate", rate_mhz).map_or_else(
        |_| format!("{rate_mhz} mHz"),
        |t| format!("{} Hz", t.rate_hz()),
    )
}

impl SpoolbenchProfile {
    /// One axis (the 1-axis frames).
    pub fn new() -> Self {
        Self {
            axes: 1,
            encoder: Encoder::new(),
            rx: BenchReceiver::new(),
            aux: ValveAux::UNKNOWN,
            pressures_every: 1,
            bring_up: BringUp::Idle,
            sequence: 0,
            tx: None,
            event: None,
        }
    }

    /// Our valve with `axes` spools: 1 or 2, else the error naming what the frames carry.
    pub fn with_axes(axes: usize) -> Result<Self, DeviceError> {
        if !(1..=MAX_SPOOLBENCH_AXES).contains(&axes) {
            return Err(DeviceError(format!(
                "the spoolbench profile carries 1 or {MAX_SPOOLBENCH_AXES} axes (ValveFeedback2/\
                 PilotCommand2 for both spools), not {axes}"
            )));
        }
        Ok(Self {
            axes,
            ..Self::new()
        })
    }

    /// The valve sends ValvePressures on every `n`-th Sync only (0 is taken as 1); the
    /// feedback between carries the last pressures.
    pub fn with_pressures_every(self, n: u32) -> Self {
        Self {
            pressures_every: u64::from(n.max(1)),
            ..self
        }
    }

    /// One axis of our valve: the PilotCommand signal's range and step, the
    /// ValveFeedback.Position signal's (the 2-axis frames' signals have the same).
    pub fn axis() -> AxisSpec {
        AxisSpec {
            name: "spool",
            actuator: Actuator {
                limit_v: PilotCommand::PILOT_MAX_V,
                resolution_v: PILOT_LSB_V,
            },
            sensor: SensorSpec {
                limit_m: f64::from(spec::POSITION_RAW_MAX) * POSITION_LSB_M,
                resolution_m: POSITION_LSB_M,
            },
        }
    }

    fn encode(&mut self, msg: Message) -> Frames {
        // every value was range-checked by the message's constructor or is in range by type
        self.encoder
            .encode(&msg)
            .map_or(Frames::none(), Frames::one)
    }

    fn ask(&mut self, sequence: u8, rate_mhz: u32) {
        let msg = Message::CycleConfig(CycleConfig { sequence, rate_mhz });
        self.tx = self.encoder.encode(&msg).ok();
    }

    fn on_ack(&mut self, ack: CycleConfigAck) {
        let BringUp::Asking {
            sequence, rate_mhz, ..
        } = self.bring_up
        else {
            return;
        };
        if ack.sequence != sequence {
            // the answer to an earlier request
            return;
        }
        let (want, got) = (rate_text(rate_mhz), rate_text(ack.rate_mhz));
        let result = match ack.result {
            ConfigResult::Accepted if ack.rate_mhz == rate_mhz => {
                self.event = Some(DeviceEvent::Note(format!(
                    "the valve integrates at the run's rate, {want} (CycleConfigAck)"
                )));
                Ok(())
            }
            ConfigResult::Accepted => Err(format!(
                "the valve accepted the run's rate {want} but says it integrates at {got}"
            )),
            ConfigResult::FixedRate => Err(format!(
                "the valve runs at {got} only and the run asks {want}: start the run at {got}, \
                 or the emulator without a fixed rate (no --rate, no rate_hz)"
            )),
            ConfigResult::Unsupported => Err(format!(
                "the valve does not support the run's rate {want} (in force: {got})"
            )),
        };
        self.bring_up = BringUp::Done(Some(result.map_err(DeviceError)));
    }
}

/// A valid feedback frame of the other axis count: never used (its counter was checked).
fn axis_mismatch(why: &'static str) -> DeviceRx {
    DeviceRx::Rejected {
        stream: Some(FEEDBACK),
        counter_seen: true,
        why: Reject::Malformed(why),
    }
}

impl DeviceProfile for SpoolbenchProfile {
    fn name(&self) -> &'static str {
        "spoolbench"
    }

    fn axes(&self) -> Axes<AxisSpec> {
        // `with_axes` admits 1 or 2 only
        Self::axis().named(self.axes)
    }

    fn begin_bring_up(&mut self, now_ns: u64, timing: &RunTiming) {
        self.rx.start_run();
        self.sequence = self.sequence.wrapping_add(1);
        let rate_mhz = timing.rate_mhz();
        self.ask(self.sequence, rate_mhz);
        self.bring_up = BringUp::Asking {
            sequence: self.sequence,
            rate_mhz,
            attempts: 1,
            deadline_ns: now_ns.saturating_add(CONFIG_ANSWER_TIMEOUT_NS),
        };
    }

    fn poll_bring_up(&mut self) -> Option<Result<(), DeviceError>> {
        match &mut self.bring_up {
            BringUp::Done(r) => r.take(),
            _ => None,
        }
    }

    fn end_run(&mut self, _now_ns: u64) {
        self.bring_up = BringUp::Idle;
        self.tx = None;
    }

    fn trigger(&mut self, cycle: u64) -> Frames {
        self.rx.sync_sent(cycle);
        // the bus carries the cycle's low 32 bits (the valve continues it across the wrap)
        self.encode(Message::Sync(Sync {
            cycle: cycle as u32,
        }))
    }

    fn command(
        &mut self,
        cycle: u64,
        enable: bool,
        pilot_v: &Axes<f64>,
    ) -> Result<Frames, Refusal> {
        Refusal::unless_axes(pilot_v, self.axes)?;
        let msg = match *pilot_v.as_slice() {
            [u0, u1] => Message::PilotCommand2(
                PilotCommand2::new(cycle, enable, [u0, u1]).map_err(Refusal::Encode)?,
            ),
            _ => Message::PilotCommand(
                PilotCommand::new(cycle as u32, enable, *pilot_v.first())
                    .map_err(Refusal::Encode)?,
            ),
        };
        Ok(self.encode(msg))
    }

    fn safe_command(&mut self, cycle: u64) -> Frames {
        if self.axes == 2 {
            return self.encode(Message::PilotCommand2(PilotCommand2::disabled(cycle)));
        }
        self.encode(Message::PilotCommand(PilotCommand {
            cycle_low: cycle as u8,
            enable: false,
            pilot_raw: 0,
        }))
    }

    fn on_frame(&mut self, t_rx_ns: u64, frame: &CanFrame) -> DeviceRx {
        match self.rx.receive(frame, t_rx_ns) {
            // a valve answering with the other axis count's frame: configured differently
            FromValve::Feedback(_) if self.axes != 1 => axis_mismatch(
                "ValveFeedback (1 axis) in a 2-axis run: the valve is configured for one spool",
            ),
            FromValve::Feedback2(_) if self.axes != 2 => axis_mismatch(
                "ValveFeedback2 (2 axes) in a 1-axis run: the valve is configured for two spools",
            ),
            FromValve::Feedback2(s) => DeviceRx::Periodic {
                stream: FEEDBACK,
                cycle: s.cycle,
                alive_lost: Some(s.alive_lost),
                feedback: s.cycle.map(|cycle| CycleFeedback {
                    cycle,
                    t_rx_ns: s.t_rx_ns,
                    positions_m: Axes::from_slice(&s.positions_m)
                        .unwrap_or_else(|| Axes::one(s.positions_m[0])),
                    state: s.state,
                    aux: self.aux,
                }),
            },
            FromValve::Feedback(s) => DeviceRx::Periodic {
                stream: FEEDBACK,
                cycle: s.cycle,
                alive_lost: Some(s.alive_lost),
                feedback: s.cycle.map(|cycle| CycleFeedback {
                    cycle,
                    t_rx_ns: s.t_rx_ns,
                    positions_m: Axes::one(s.position_m),
                    state: s.state,
                    aux: self.aux,
                }),
            },
            FromValve::Pressures(p) => {
                self.aux = ValveAux {
                    supply_pa: p.supply_pa,
                    load_pa: p.load_pa,
                    oil_temperature_c: p.oil_temperature_c,
                };
                DeviceRx::Periodic {
                    stream: PRESSURES,
                    cycle: p.cycle,
                    alive_lost: Some(p.alive_lost),
                    feedback: None,
                }
            }
            FromValve::Status(s) => DeviceRx::Status {
                state: s.state,
                fault: Some(s.fault.name()),
                lost: u64::from(s.alive_lost),
            },
            FromValve::ConfigAck { ack, .. } => {
                self.on_ack(ack);
                DeviceRx::Consumed
            }
            FromValve::Rejected {
                kind,
                counter_seen,
                error,
            } => DeviceRx::Rejected {
                stream: match kind {
                    MessageKind::ValveFeedback | MessageKind::ValveFeedback2 => Some(FEEDBACK),
                    MessageKind::ValvePressures => Some(PRESSURES),
                    _ => None,
                },
                counter_seen,
                why: Reject::Decode(error),
            },
            FromValve::Foreign => DeviceRx::Foreign,
        }
    }

    fn on_timeout(&mut self, now_ns: u64) {
        let BringUp::Asking {
            sequence,
            rate_mhz,
            attempts,
            deadline_ns,
        } = self.bring_up
        else {
            return;
        };
        if now_ns < deadline_ns {
            return;
        }
        if attempts < CONFIG_ATTEMPTS {
            self.ask(sequence, rate_mhz);
            self.bring_up = BringUp::Asking {
                sequence,
                rate_mhz,
                attempts: attempts + 1,
                deadline_ns: now_ns.saturating_add(CONFIG_ANSWER_TIMEOUT_NS),
            };
            return;
        }
        self.bring_up = BringUp::Done(Some(Err(DeviceError(format!(
            "no answer to CycleConfig ({}) after {CONFIG_ATTEMPTS} requests {} ms apart: is the \
             valve (or the plant emulator) on the bus?",
            rate_text(rate_mhz),
            CONFIG_ANSWER_TIMEOUT_NS / 1_000_000
        )))));
    }

    fn poll_timeout(&self) -> Option<u64> {
        match self.bring_up {
            BringUp::Asking { deadline_ns, .. } => Some(deadline_ns),
            _ => None,
        }
    }

    fn poll_transmit(&mut self) -> Option<CanFrame> {
        self.tx.take()
    }

    fn poll_event(&mut self) -> Option<DeviceEvent> {
        self.event.take()
    }

    fn stream_every(&self, stream: Stream) -> u64 {
        if stream == PRESSURES {
            self.pressures_every
        } else {
            1
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use can_protocol::{decode_unchecked, ValveFeedback, ValvePressures, ValveState};

    fn timing(rate_hz: f64) -> RunTiming {
        RunTiming::new(rate_hz).unwrap()
    }

    fn ack(enc: &mut Encoder, sequence: u8, result: ConfigResult, rate_hz: f64) -> CanFrame {
        let ack = CycleConfigAck {
            sequence,
            result,
            rate_mhz: timing(rate_hz).rate_mhz(),
        };
        enc.encode(&Message::CycleConfigAck(ack)).unwrap()
    }

    fn asked(p: &mut SpoolbenchProfile) -> CycleConfig {
        let frame = p.poll_transmit().expect("a CycleConfig");
        match decode_unchecked(&frame).unwrap().0 {
            Message::CycleConfig(c) => c,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn bring_up_asks_for_the_runs_rate_and_is_ready_when_accepted() {
        let mut p = SpoolbenchProfile::new();
        let mut valve = Encoder::new();
        p.begin_bring_up(1_000, &timing(2000.0));
        let req = asked(&mut p);
        assert_eq!(req.rate_mhz, 2_000_000);
        assert_eq!(p.poll_bring_up(), None);
        // an answer to an older request changes nothing
        let stale = ack(
            &mut valve,
            req.sequence.wrapping_sub(1),
            ConfigResult::Accepted,
            2000.0,
        );
        assert_eq!(p.on_frame(2_000, &stale), DeviceRx::Consumed);
        assert_eq!(p.poll_bring_up(), None);
        let ok = ack(&mut valve, req.sequence, ConfigResult::Accepted, 2000.0);
        assert_eq!(p.on_frame(3_000, &ok), DeviceRx::Consumed);
        assert_eq!(p.poll_bring_up(), Some(Ok(())));
        assert_eq!(p.poll_bring_up(), None);
        assert!(matches!(p.poll_event(), Some(DeviceEvent::Note(t)) if t.contains("2000 Hz")));
        assert_eq!(p.poll_timeout(), None);
    }

    #[test]
    fn a_valve_at_another_fixed_rate_fails_the_bring_up_naming_both() {
        let mut p = SpoolbenchProfile::new();
        let mut valve = Encoder::new();
        p.begin_bring_up(0, &timing(2000.0));
        let req = asked(&mut p);
        let no = ack(&mut valve, req.sequence, ConfigResult::FixedRate, 1000.0);
        let _ = p.on_frame(1, &no);
        let err = p.poll_bring_up().unwrap().unwrap_err().to_string();
        assert!(err.contains("1000 Hz") && err.contains("2000 Hz"), "{err}");
    }

    #[test]
    fn an_unanswered_request_is_repeated_then_fails() {
        let mut p = SpoolbenchProfile::new();
        p.begin_bring_up(0, &timing(1000.0));
        let first = asked(&mut p);
        let mut t = 0;
        for attempt in 2..=CONFIG_ATTEMPTS {
            // not yet due: nothing happens
            p.on_timeout(t + CONFIG_ANSWER_TIMEOUT_NS - 1);
            assert!(p.poll_transmit().is_none());
            t = p.poll_timeout().unwrap();
            p.on_timeout(t);
            assert_eq!(asked(&mut p), first, "attempt {attempt}");
        }
        p.on_timeout(p.poll_timeout().unwrap());
        let err = p.poll_bring_up().unwrap().unwrap_err().to_string();
        assert!(err.contains("no answer to CycleConfig (1000 Hz)"), "{err}");
        assert_eq!(p.poll_timeout(), None);
    }

    #[test]
    fn feedback_is_decoded_with_its_cycle_and_the_last_pressures() {
        let mut p = SpoolbenchProfile::new();
        let mut valve = Encoder::new();
        let sync = p.trigger(300);
        assert!(matches!(
            decode_unchecked(&sync.as_slice()[0]).unwrap().0,
            Message::Sync(Sync { cycle: 300 })
        ));
        let pr = ValvePressures::new(299, 5e6, 1e6, 40.0).unwrap();
        let f = valve.encode(&Message::ValvePressures(pr)).unwrap();
        assert!(matches!(
            p.on_frame(5, &f),
            DeviceRx::Periodic {
                stream: PRESSURES,
                cycle: Some(299),
                ..
            }
        ));
        let fb = ValveFeedback::new(300, ValveState::Active, 1.5e-3).unwrap();
        let f = valve.encode(&Message::ValveFeedback(fb)).unwrap();
        let DeviceRx::Periodic {
            stream: FEEDBACK,
            feedback: Some(got),
            alive_lost: Some(0),
            ..
        } = p.on_frame(7, &f)
        else {
            panic!()
        };
        assert_eq!(
            (got.cycle, got.t_rx_ns, got.state),
            (300, 7, ValveState::Active)
        );
        assert_eq!(*got.positions_m.first(), fb.position_m());
        assert_eq!((got.aux.supply_pa, got.aux.load_pa), (5e6, 1e6));
    }

    #[test]
    fn a_command_that_does_not_fit_the_frame_is_refused() {
        let mut p = SpoolbenchProfile::new();
        assert!(matches!(
            p.command(1, true, &Axes::one(10.5)),
            Err(Refusal::Encode(_))
        ));
        assert!(matches!(
            p.command(1, true, &Axes::from_slice(&[1.0, 2.0]).unwrap()),
            Err(Refusal::Axes { got: 2, device: 1 })
        ));
        let ok = p.command(1, true, &Axes::one(-2.5)).unwrap();
        let Message::PilotCommand(c) = decode_unchecked(&ok.as_slice()[0]).unwrap().0 else {
            panic!()
        };
        assert_eq!((c.enable, c.pilot_v()), (true, -2.5));
        let safe = p.safe_command(1);
        let Message::PilotCommand(c) = decode_unchecked(&safe.as_slice()[0]).unwrap().0 else {
            panic!()
        };
        assert_eq!((c.enable, c.pilot_raw), (false, 0));
    }
}
