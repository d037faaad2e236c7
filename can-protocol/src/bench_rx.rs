//! The bench's end of the bus after the codec: each frame from the valve decoded and E2E-checked
//! into physical units, its 8-bit cycle unwrapped to the full cycle against the last Sync sent,
//! stamped with the caller's CLOCK_MONOTONIC receive time. What the daemon's device profile
//! consumes; nothing above this file scales, unwraps or checks a frame.

use crate::codec::{
    unwrap_cycle64, unwrap_cycle64_mod8, CycleConfigAck, DecodeError, Decoder, FaultCode, Message,
    MessageKind, ValveState,
};
use crate::frame::CanFrame;

/// `ValveFeedback(k)` in physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeedbackSample {
    /// The cycle k it answers (None before the first Sync: nothing to unwrap against).
    pub cycle: Option<u64>,
    /// Received, CLOCK_MONOTONIC ns.
    pub t_rx_ns: u64,
    /// Main-spool position, m (the bus value: 0.1 um steps).
    pub position_m: f64,
    pub state: ValveState,
    /// Frames of this message the alive counter says were lost before this one (mod 16).
    pub alive_lost: u8,
}

/// `ValveFeedback2` (both spools, a 2-axis run) in physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feedback2Sample {
    /// The cycle k it answers: its k mod 8 unwrapped against the last Sync sent (within -4..=+3
    /// of it; None before the first Sync).
    pub cycle: Option<u64>,
    /// Received, CLOCK_MONOTONIC ns.
    pub t_rx_ns: u64,
    /// Each spool's position (axis 0, axis 1), m (the bus values: 0.1 um steps).
    pub positions_m: [f64; 2],
    pub state: ValveState,
    /// Frames of this message the alive counter says were lost before this one (mod 16).
    pub alive_lost: u8,
}

/// `ValvePressures(k)` in physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureSample {
    /// The cycle k it answers (None before the first Sync).
    pub cycle: Option<u64>,
    pub t_rx_ns: u64,
    pub supply_pa: f64,
    pub load_pa: f64,
    pub oil_temperature_c: f64,
    pub alive_lost: u8,
}

/// `ValveStatus`, the heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusSample {
    pub t_rx_ns: u64,
    pub state: ValveState,
    pub fault: FaultCode,
    pub alive_lost: u8,
}

/// What one received frame is, to the bench.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FromValve {
    Feedback(FeedbackSample),
    Feedback2(Feedback2Sample),
    Pressures(PressureSample),
    Status(StatusSample),
    /// The answer to the run's `CycleConfig`.
    ConfigAck {
        ack: CycleConfigAck,
        t_rx_ns: u64,
    },
    /// A frame of a valve message that failed a check (frame kind, DLC, CRC, repeated alive
    /// counter, range): never to be used. `counter_seen`: the alive checker took its counter
    /// (repeated counter, value out of range), so the next good frame shows no gap for it.
    Rejected {
        kind: MessageKind,
        counter_seen: bool,
        error: DecodeError,
    },
    /// Not the valve's: an identifier the bus contract does not have, or one of the bench's
    /// own messages sent by another node.
    Foreign,
}

/// The bench's decoder of the valve's frames: alive-counter state per message and the last
/// Sync sent (the reference its 8-bit cycles are unwrapped against). Allocation-free.
#[derive(Debug, Clone, Default)]
pub struct BenchReceiver {
    decoder: Decoder,
    last_sync: Option<u64>,
}

impl BenchReceiver {
    /// No frame seen, no Sync sent.
    pub fn new() -> Self {
        Self::default()
    }

    /// A new run: the valve's counters start over as far as the checks are concerned (it may
    /// have restarted in between). The last Sync is kept.
    pub fn start_run(&mut self) {
        self.decoder.reset_all();
    }

    /// Sync(`cycle`) went (or was handed) to the bus.
    pub fn sync_sent(&mut self, cycle: u64) {
        self.last_sync = Some(cycle);
    }

    /// The last Sync sent.
    pub fn last_sync(&self) -> Option<u64> {
        self.last_sync
    }

    /// Decodes one received frame; `t_rx_ns` is its CLOCK_MONOTONIC receive stamp
    /// (`Received::rx_monotonic_ns`).
    pub fn receive(&mut self, frame: &CanFrame, t_rx_ns: u64) -> FromValve {
        let (msg, alive_lost) = match self.decoder.decode(frame) {
            Ok(m) => (m, 0),
            // the frame passed every other check; the counter says frames were lost before it
            Err(DecodeError::SkippedCounter { lost, value, .. }) => (value, lost),
            Err(DecodeError::UnknownId { .. }) => return FromValve::Foreign,
            Err(error) => {
                let Some(kind) = MessageKind::from_id(frame.id()) else {
                    return FromValve::Foreign;
                };
                // the checker runs after CRC and DLC and before the ranges
                let counter_seen = matches!(
                    error,
                    DecodeError::RepeatedCounter { .. } | DecodeError::OutOfRange(_)
                );
                return FromValve::Rejected {
                    kind,
                    counter_seen,
                    error,
                };
            }
        };
        let cycle = |low: u8| self.last_sync.map(|s| unwrap_cycle64(s, low));
        match msg {
            Message::ValveFeedback(fb) => FromValve::Feedback(FeedbackSample {
                cycle: cycle(fb.cycle_low),
                t_rx_ns,
                position_m: fb.position_m(),
                state: fb.state,
                alive_lost,
            }),
            Message::ValveFeedback2(fb) => FromValve::Feedback2(Feedback2Sample {
                cycle: self
                    .last_sync
                    .map(|s| unwrap_cycle64_mod8(s, fb.cycle_mod8)),
                t_rx_ns,
                positions_m: fb.positions_m(),
                state: fb.state,
                alive_lost,
            }),
            Message::ValvePressures(p) => FromValve::Pressures(PressureSample {
                cycle: cycle(p.cycle_low),
                t_rx_ns,
                supply_pa: p.supply_pa(),
                load_pa: p.load_pa(),
                oil_temperature_c: p.oil_temperature_c(),
                alive_lost,
            }),
            Message::ValveStatus(s) => FromValve::Status(StatusSample {
                t_rx_ns,
                state: s.state,
                fault: s.fault,
                alive_lost,
            }),
            Message::CycleConfigAck(ack) => FromValve::ConfigAck { ack, t_rx_ns },
            Message::Sync(_)
            | Message::PilotCommand(_)
            | Message::PilotCommand2(_)
            | Message::CycleConfig(_) => FromValve::Foreign,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{
        ConfigResult, Encoder, PilotCommand, PilotCommand2, ValveFeedback, ValveFeedback2,
        ValvePressures,
    };
    use crate::frame::CanId;

    fn feedback(enc: &mut Encoder, cycle: u32, position_m: f64) -> CanFrame {
        let fb = ValveFeedback::new(cycle, ValveState::Active, position_m).unwrap();
        enc.encode(&Message::ValveFeedback(fb)).unwrap()
    }

    #[test]
    fn feedback_comes_in_metres_with_its_full_cycle_and_stamp() {
        let mut enc = Encoder::new();
        let mut rx = BenchReceiver::new();
        // before any Sync there is nothing to unwrap against
        let f = feedback(&mut enc, 7, 1e-3);
        let FromValve::Feedback(s) = rx.receive(&f, 11) else {
            panic!()
        };
        assert_eq!((s.cycle, s.t_rx_ns, s.alive_lost), (None, 11, 0));
        rx.sync_sent(1000);
        let f = feedback(&mut enc, 999, -2.5e-3);
        let FromValve::Feedback(s) = rx.receive(&f, 12) else {
            panic!()
        };
        assert_eq!(s.cycle, Some(999));
        assert_eq!(
            s.position_m,
            ValveFeedback::new(0, s.state, -2.5e-3)
                .unwrap()
                .position_m()
        );
        // two frames lost: the next one says so and is still used
        for c in 1000..1002 {
            feedback(&mut enc, c, 0.0);
        }
        rx.sync_sent(1003);
        let f = feedback(&mut enc, 1003, 0.0);
        assert!(matches!(
            rx.receive(&f, 13),
            FromValve::Feedback(FeedbackSample {
                cycle: Some(1003),
                alive_lost: 2,
                ..
            })
        ));
        let p = ValvePressures::new(1003, 5e6, -1e6, 45.0).unwrap();
        let f = enc.encode(&Message::ValvePressures(p)).unwrap();
        let FromValve::Pressures(p) = rx.receive(&f, 14) else {
            panic!()
        };
        assert_eq!(
            (p.supply_pa, p.load_pa, p.oil_temperature_c),
            (5e6, -1e6, 45.0)
        );
    }

    #[test]
    fn the_two_axis_feedback_answers_its_own_sync_even_when_late() {
        let mut enc = Encoder::new();
        let mut rx = BenchReceiver::new();
        let fb = ValveFeedback2::new(41, ValveState::Hold, [1.5e-3, -4e-3]).unwrap();
        let f = enc.encode(&Message::ValveFeedback2(fb)).unwrap();
        let FromValve::Feedback2(s) = rx.receive(&f, 3) else {
            panic!()
        };
        assert_eq!((s.cycle, s.state), (None, ValveState::Hold));
        rx.sync_sent(41);
        // one frame lost on the way: counted, the next one used
        let _ = enc.encode(&Message::ValveFeedback2(fb)).unwrap();
        let f = enc.encode(&Message::ValveFeedback2(fb)).unwrap();
        let FromValve::Feedback2(s) = rx.receive(&f, 4) else {
            panic!()
        };
        assert_eq!((s.cycle, s.t_rx_ns, s.alive_lost), (Some(41), 4, 1));
        assert_eq!(s.positions_m, fb.positions_m());
        // the answer to Sync(41) arriving after Sync(42) went: still cycle 41's (the layout
        // without a cycle field took it for 42's), and 4 cycles late it is still known as 41's
        for last_sync in [42, 44] {
            rx.sync_sent(last_sync);
            let f = enc.encode(&Message::ValveFeedback2(fb)).unwrap();
            let FromValve::Feedback2(s) = rx.receive(&f, 5) else {
                panic!()
            };
            assert_eq!(s.cycle, Some(41), "after Sync({last_sync})");
        }
        // the bench's own 2-axis command, sent by another node
        let cmd = PilotCommand2::new(41, true, [1.0, -1.0]).unwrap();
        let f = enc.encode(&Message::PilotCommand2(cmd)).unwrap();
        assert_eq!(rx.receive(&f, 5), FromValve::Foreign);
    }

    #[test]
    fn bad_frames_are_rejected_with_what_the_counter_checker_saw() {
        let mut enc = Encoder::new();
        let mut rx = BenchReceiver::new();
        rx.sync_sent(5);
        let good = feedback(&mut enc, 5, 0.0);
        let mut data = [0u8; 8];
        data[..good.len()].copy_from_slice(good.data());
        data[0] ^= 0x5A;
        let bad = CanFrame::new_data(good.id(), &data[..good.len()]).unwrap();
        assert!(matches!(
            rx.receive(&bad, 0),
            FromValve::Rejected {
                kind: MessageKind::ValveFeedback,
                counter_seen: false,
                error: DecodeError::BadCrc { .. }
            }
        ));
        assert!(matches!(rx.receive(&good, 0), FromValve::Feedback(_)));
        assert!(matches!(
            rx.receive(&good, 0),
            FromValve::Rejected {
                counter_seen: true,
                error: DecodeError::RepeatedCounter { .. },
                ..
            }
        ));
        let stranger = CanFrame::new_data(CanId::Standard(0x123), &[1, 2]).unwrap();
        assert_eq!(rx.receive(&stranger, 0), FromValve::Foreign);
        // the bench's own command, sent by another node
        let cmd = PilotCommand::new(5, true, 1.0).unwrap();
        let f = enc.encode(&Message::PilotCommand(cmd)).unwrap();
        assert_eq!(rx.receive(&f, 0), FromValve::Foreign);
        let ack = CycleConfigAck {
            sequence: 9,
            result: ConfigResult::Accepted,
            rate_mhz: 2_000_000,
        };
        let f = enc.encode(&Message::CycleConfigAck(ack)).unwrap();
        assert_eq!(
            rx.receive(&f, 77),
            FromValve::ConfigAck { ack, t_rx_ns: 77 }
        );
    }
}
