//! Typed messages of `spoolbench.dbc` and their allocation-free encoder (with per-message alive
//! counters) and decoder (with per-message E2E checkers), plus the cycle-number unwrapping.
//! The signal ranges are the spec's (`spec.rs`); the associated constants here name them.

use crate::e2e::{self, AliveCounter, CounterError, E2eChecker};
use crate::frame::{CanFrame, CanId, FrameKind};
use crate::spec::{self, MessageSpec};
use thiserror::Error;

mod messages;
mod messages2;
#[cfg(test)]
mod tests;

pub use messages::*;
use messages::{signals, MAX_SIGNALS};
pub use messages2::*;

/// One message type with its DBC definition as compile-time constants. The codec's encode and
/// decode are generic over it, so each message gets its own code with the spec's bit layout,
/// ranges and CRC start folded in (the DBC tables stay the one source; no per-signal loop over
/// a runtime table, no slice copies).
trait Wire: Copy + Into<Message> {
    /// The DBC definition.
    const SPEC: &'static MessageSpec;
    /// The kind.
    const KIND: MessageKind;
    /// CRC register after the data ID (see [`e2e::data_id_register`]).
    const CRC_START: u8 = e2e::data_id_register(Self::SPEC.data_id);
    /// Raw values in signal order (CRC and alive slots zero).
    fn raw(&self) -> [i64; MAX_SIGNALS];
    /// The message from range-checked raw values.
    fn from_raw(raw: &[i64; MAX_SIGNALS]) -> Self;
}

impl Sync {
    fn raw(&self) -> [i64; MAX_SIGNALS] {
        signals([i64::from(self.cycle)])
    }
}

macro_rules! wire {
    ($ty:ident, $spec:expr, |$raw:ident| $build:expr) => {
        impl Wire for $ty {
            const SPEC: &'static MessageSpec = &$spec;
            const KIND: MessageKind = MessageKind::$ty;
            #[inline(always)]
            fn raw(&self) -> [i64; MAX_SIGNALS] {
                $ty::raw(self)
            }
            #[inline(always)]
            fn from_raw($raw: &[i64; MAX_SIGNALS]) -> Self {
                $build
            }
        }
        impl From<$ty> for Message {
            fn from(m: $ty) -> Self {
                Message::$ty(m)
            }
        }
    };
}

// The range check has run before `from_raw`: every value fits its field and every enum value
// exists (the DBC ranges of the enum signals are exactly their value tables).
wire!(Sync, spec::SYNC, |raw| Sync {
    cycle: raw[2] as u32
});
wire!(ValveFeedback, spec::VALVE_FEEDBACK, |raw| ValveFeedback {
    state: ValveState::from_raw(raw[2]).unwrap_or_default(),
    cycle_low: raw[3] as u8,
    position_raw: raw[4] as i32,
});
wire!(ValveFeedback2, spec::VALVE_FEEDBACK2, |raw| {
    ValveFeedback2 {
        state: ValveState::from_raw(raw[2]).unwrap_or_default(),
        cycle_mod8: raw[3] as u8,
        position_raw: [raw[4] as i32, raw[5] as i32],
    }
});
wire!(PilotCommand2, spec::PILOT_COMMAND2, |raw| PilotCommand2 {
    enable: raw[2] != 0,
    cycle_mod8: raw[3] as u8,
    pilot_raw: [raw[4] as i32, raw[5] as i32],
});
wire!(ValvePressures, spec::VALVE_PRESSURES, |raw| {
    ValvePressures {
        cycle_low: raw[2] as u8,
        supply_raw: raw[3] as u16,
        load_raw: raw[4] as i16,
        oil_temperature_raw: raw[5] as u8,
    }
});
wire!(PilotCommand, spec::PILOT_COMMAND, |raw| PilotCommand {
    enable: raw[2] != 0,
    cycle_low: raw[3] as u8,
    pilot_raw: raw[4] as i32,
});
wire!(ValveStatus, spec::VALVE_STATUS, |raw| ValveStatus {
    state: ValveState::from_raw(raw[2]).unwrap_or_default(),
    fault: FaultCode::from_raw(raw[3]).unwrap_or_default(),
    cycle_low: raw[4] as u8,
});
wire!(CycleConfig, spec::CYCLE_CONFIG, |raw| CycleConfig {
    sequence: raw[2] as u8,
    rate_mhz: raw[3] as u32,
});
wire!(CycleConfigAck, spec::CYCLE_CONFIG_ACK, |raw| {
    CycleConfigAck {
        result: ConfigResult::from_raw(raw[2]).unwrap_or_default(),
        sequence: raw[3] as u8,
        rate_mhz: raw[4] as u32,
    }
});

/// The payload word of `raw` (application signals only), range-checked in signal order.
#[inline(always)]
fn pack(spec: &'static MessageSpec, raw: &[i64; MAX_SIGNALS]) -> Result<u64, RangeError> {
    // Index loops over the constant spec: LLVM unrolls them and folds each signal's shift,
    // mask and range into immediates (an iterator chain with `skip` was not inlined).
    let mut word = 0u64;
    let mut i = 2;
    while i < spec.signals.len() && i < MAX_SIGNALS {
        let (signal, value) = (&spec.signals[i], raw[i]);
        if value < signal.raw_min || value > signal.raw_max {
            return Err(range_error(spec, signal, value));
        }
        word |= ((value as u64) & signal.mask()) << signal.start_bit;
        i += 1;
    }
    Ok(word)
}

/// Every signal's raw value from the payload word (CRC and alive included).
#[inline(always)]
fn unpack(spec: &'static MessageSpec, word: u64) -> [i64; MAX_SIGNALS] {
    let mut raw = [0i64; MAX_SIGNALS];
    let mut i = 0;
    while i < spec.signals.len() && i < MAX_SIGNALS {
        raw[i] = spec.signals[i].extract_word(word);
        i += 1;
    }
    raw
}

#[cold]
#[inline(never)]
fn range_error(spec: &MessageSpec, signal: &spec::SignalSpec, value: i64) -> RangeError {
    RangeError {
        message: spec.name,
        signal: signal.name,
        raw: value,
        min: signal.raw_min,
        max: signal.raw_max,
    }
}

/// Encodes one message: pack, alive counter, CRC, one 8-byte store.
#[inline(always)]
fn encode_typed<T: Wire>(msg: &T, alive: u8) -> Result<CanFrame, EncodeError> {
    let spec = T::SPEC;
    let mut word = pack(spec, &msg.raw())?;
    word |= u64::from(alive & 0x0F) << e2e::ALIVE_SHIFT;
    word |= u64::from(e2e::crc8_word(T::CRC_START, word, spec.dlc));
    Ok(CanFrame::from_classic_word(
        CanId::Standard(spec.id),
        spec.dlc,
        word,
    ))
}

/// Frame kind, DLC and CRC checks of a frame already known to carry message `T`'s identifier;
/// returns the payload word.
#[inline(always)]
fn check_typed<T: Wire>(frame: &CanFrame) -> Result<u64, DecodeError> {
    let spec = T::SPEC;
    if frame.kind() != FrameKind::Data {
        return Err(DecodeError::NotClassicData {
            message: spec.name,
            kind: frame.kind(),
        });
    }
    if frame.len() != usize::from(spec.dlc) {
        return Err(DecodeError::WrongDlc {
            message: spec.name,
            expected: spec.dlc,
            got: frame.len() as u8,
        });
    }
    let word = frame.classic_word();
    let computed = e2e::crc8_word(T::CRC_START, word, spec.dlc);
    if computed != word as u8 {
        return Err(DecodeError::BadCrc {
            message: spec.name,
            computed,
            got: word as u8,
        });
    }
    Ok(word)
}

/// The signals of a checked payload word, range-checked, as the typed message.
#[inline(always)]
fn value_typed<T: Wire>(word: u64) -> Result<T, RangeError> {
    let raw = unpack(T::SPEC, word);
    check_ranges(T::SPEC, &raw)?;
    Ok(T::from_raw(&raw))
}

/// The alive counter of a payload word.
#[inline(always)]
fn alive_of_word(word: u64) -> u8 {
    (word >> e2e::ALIVE_SHIFT) as u8 & 0x0F
}

/// The message kind of a received frame's identifier (error frames have none).
#[inline]
fn kind_of(frame: &CanFrame) -> Result<MessageKind, DecodeError> {
    let id = frame.id();
    match frame.kind() {
        FrameKind::Error => None,
        _ => MessageKind::from_id(id),
    }
    .ok_or(DecodeError::UnknownId {
        id: id.raw(),
        extended: id.is_extended(),
    })
}

/// Any message of the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Message {
    /// See [`Sync`].
    Sync(Sync),
    /// See [`ValveFeedback`].
    ValveFeedback(ValveFeedback),
    /// See [`ValvePressures`].
    ValvePressures(ValvePressures),
    /// See [`PilotCommand`].
    PilotCommand(PilotCommand),
    /// See [`ValveStatus`].
    ValveStatus(ValveStatus),
    /// See [`CycleConfig`].
    CycleConfig(CycleConfig),
    /// See [`CycleConfigAck`].
    CycleConfigAck(CycleConfigAck),
    /// See [`ValveFeedback2`].
    ValveFeedback2(ValveFeedback2),
    /// See [`PilotCommand2`].
    PilotCommand2(PilotCommand2),
}

/// Which message, as a small index (for per-message tables).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageKind {
    /// `Sync`.
    Sync = 0,
    /// `ValveFeedback`.
    ValveFeedback = 1,
    /// `ValvePressures`.
    ValvePressures = 2,
    /// `PilotCommand`.
    PilotCommand = 3,
    /// `ValveStatus`.
    ValveStatus = 4,
    /// `CycleConfig`.
    CycleConfig = 5,
    /// `CycleConfigAck`.
    CycleConfigAck = 6,
    /// `ValveFeedback2`.
    ValveFeedback2 = 7,
    /// `PilotCommand2`.
    PilotCommand2 = 8,
}

impl MessageKind {
    /// Number of kinds.
    pub const COUNT: usize = 9;
    /// Every kind.
    pub const ALL: [MessageKind; 9] = [
        MessageKind::Sync,
        MessageKind::ValveFeedback,
        MessageKind::ValvePressures,
        MessageKind::PilotCommand,
        MessageKind::ValveStatus,
        MessageKind::CycleConfig,
        MessageKind::CycleConfigAck,
        MessageKind::ValveFeedback2,
        MessageKind::PilotCommand2,
    ];

    /// The DBC definition.
    pub fn spec(self) -> &'static MessageSpec {
        match self {
            MessageKind::Sync => &spec::SYNC,
            MessageKind::ValveFeedback => &spec::VALVE_FEEDBACK,
            MessageKind::ValvePressures => &spec::VALVE_PRESSURES,
            MessageKind::PilotCommand => &spec::PILOT_COMMAND,
            MessageKind::ValveStatus => &spec::VALVE_STATUS,
            MessageKind::CycleConfig => &spec::CYCLE_CONFIG,
            MessageKind::CycleConfigAck => &spec::CYCLE_CONFIG_ACK,
            MessageKind::ValveFeedback2 => &spec::VALVE_FEEDBACK2,
            MessageKind::PilotCommand2 => &spec::PILOT_COMMAND2,
        }
    }

    /// The kind whose identifier is `id`.
    pub fn from_id(id: CanId) -> Option<Self> {
        let CanId::Standard(raw) = id else {
            return None;
        };
        // A match compiles to a few compares; `tests::from_id_agrees_with_the_spec_table`
        // checks it against the spec's identifiers.
        match raw {
            spec::SYNC_ID => Some(MessageKind::Sync),
            spec::VALVE_FEEDBACK_ID => Some(MessageKind::ValveFeedback),
            spec::VALVE_PRESSURES_ID => Some(MessageKind::ValvePressures),
            spec::PILOT_COMMAND_ID => Some(MessageKind::PilotCommand),
            spec::VALVE_STATUS_ID => Some(MessageKind::ValveStatus),
            spec::CYCLE_CONFIG_ID => Some(MessageKind::CycleConfig),
            spec::CYCLE_CONFIG_ACK_ID => Some(MessageKind::CycleConfigAck),
            spec::VALVE_FEEDBACK2_ID => Some(MessageKind::ValveFeedback2),
            spec::PILOT_COMMAND2_ID => Some(MessageKind::PilotCommand2),
            _ => None,
        }
    }
}

impl Message {
    /// The message's kind.
    pub fn kind(&self) -> MessageKind {
        match self {
            Message::Sync(_) => MessageKind::Sync,
            Message::ValveFeedback(_) => MessageKind::ValveFeedback,
            Message::ValvePressures(_) => MessageKind::ValvePressures,
            Message::PilotCommand(_) => MessageKind::PilotCommand,
            Message::ValveStatus(_) => MessageKind::ValveStatus,
            Message::CycleConfig(_) => MessageKind::CycleConfig,
            Message::CycleConfigAck(_) => MessageKind::CycleConfigAck,
            Message::ValveFeedback2(_) => MessageKind::ValveFeedback2,
            Message::PilotCommand2(_) => MessageKind::PilotCommand2,
        }
    }

    /// The low 8 bits of the cycle the message belongs to (all 32 bits for Sync, truncated; 0
    /// for the run's configuration, which belongs to no cycle; `ValveFeedback2` and
    /// `PilotCommand2` carry only k mod 8).
    pub fn cycle_low(&self) -> u8 {
        match self {
            Message::Sync(m) => m.cycle as u8,
            Message::ValveFeedback(m) => m.cycle_low,
            Message::ValvePressures(m) => m.cycle_low,
            Message::PilotCommand(m) => m.cycle_low,
            Message::ValveStatus(m) => m.cycle_low,
            Message::PilotCommand2(m) => m.cycle_mod8,
            Message::ValveFeedback2(m) => m.cycle_mod8,
            Message::CycleConfig(_) | Message::CycleConfigAck(_) => 0,
        }
    }

    /// Encodes with an explicit alive counter (for fault injection and tests; normal senders
    /// use [`Encoder`]).
    pub fn encode_with_alive(&self, alive: u8) -> Result<CanFrame, EncodeError> {
        match self {
            Message::Sync(m) => encode_typed(m, alive),
            Message::ValveFeedback(m) => encode_typed(m, alive),
            Message::ValvePressures(m) => encode_typed(m, alive),
            Message::PilotCommand(m) => encode_typed(m, alive),
            Message::ValveStatus(m) => encode_typed(m, alive),
            Message::CycleConfig(m) => encode_typed(m, alive),
            Message::CycleConfigAck(m) => encode_typed(m, alive),
            Message::ValveFeedback2(m) => encode_typed(m, alive),
            Message::PilotCommand2(m) => encode_typed(m, alive),
        }
    }
}

fn physical_to_raw(spec: &MessageSpec, name: &'static str, value: f64) -> Result<i64, EncodeError> {
    let signal = spec.signal(name).ok_or(EncodeError::Frame)?;
    let raw = ((value - signal.offset) / signal.factor).round();
    if !raw.is_finite() {
        return Err(EncodeError::NotRepresentable {
            message: spec.name,
            signal: name,
            value,
        });
    }
    let clamped = raw.clamp(i64::MIN as f64, i64::MAX as f64) as i64;
    if clamped < signal.raw_min || clamped > signal.raw_max {
        return Err(EncodeError::OutOfRange(RangeError {
            message: spec.name,
            signal: name,
            raw: clamped,
            min: signal.raw_min,
            max: signal.raw_max,
        }));
    }
    Ok(clamped)
}

#[inline(always)]
fn check_ranges(spec: &'static MessageSpec, raw: &[i64; MAX_SIGNALS]) -> Result<(), RangeError> {
    let mut i = 2;
    while i < spec.signals.len() && i < MAX_SIGNALS {
        let (signal, value) = (&spec.signals[i], raw[i]);
        if value < signal.raw_min || value > signal.raw_max {
            return Err(range_error(spec, signal, value));
        }
        i += 1;
    }
    Ok(())
}

/// A signal value outside its DBC range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("{message}.{signal} raw value {raw} outside [{min}, {max}]")]
pub struct RangeError {
    /// Message name.
    pub message: &'static str,
    /// Signal name.
    pub signal: &'static str,
    /// The raw value.
    pub raw: i64,
    /// Smallest valid raw value.
    pub min: i64,
    /// Largest valid raw value.
    pub max: i64,
}

/// Why a message could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum EncodeError {
    /// A value outside its DBC range.
    #[error(transparent)]
    OutOfRange(#[from] RangeError),
    /// A physical value with no raw form (NaN, infinite, or beyond the raw type).
    #[error("{message}.{signal}: {value} has no raw bus value")]
    NotRepresentable {
        /// Message name.
        message: &'static str,
        /// Signal name.
        signal: &'static str,
        /// The physical value.
        value: f64,
    },
    /// Internal inconsistency of the spec tables (cannot happen; covered by tests).
    #[error("internal error: the message table is inconsistent")]
    Frame,
}

/// Why a received frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// No message of the bus has this identifier.
    #[error("unknown CAN id 0x{id:X}{}", if *extended { " (29-bit)" } else { "" })]
    UnknownId {
        /// The identifier.
        id: u32,
        /// Whether it was a 29-bit identifier.
        extended: bool,
    },
    /// A remote, error or FD frame on a message identifier.
    #[error("{message}: expected a classic data frame, got {kind:?}")]
    NotClassicData {
        /// Message name.
        message: &'static str,
        /// What came.
        kind: FrameKind,
    },
    /// The DLC differs from the DBC.
    #[error("{message}: wrong DLC {got}, expected {expected}")]
    WrongDlc {
        /// Message name.
        message: &'static str,
        /// DLC of the DBC.
        expected: u8,
        /// DLC received.
        got: u8,
    },
    /// The CRC byte does not match the payload.
    #[error("{message}: bad CRC 0x{got:02X}, computed 0x{computed:02X}")]
    BadCrc {
        /// Message name.
        message: &'static str,
        /// CRC computed over the received payload.
        computed: u8,
        /// CRC received.
        got: u8,
    },
    /// Same alive counter as the last accepted frame.
    #[error("{message}: repeated alive counter {counter}")]
    RepeatedCounter {
        /// Message name.
        message: &'static str,
        /// The counter.
        counter: u8,
    },
    /// Frames were lost. The frame itself passed every other check; `value` is its content,
    /// for a receiver whose policy is to use it anyway.
    #[error("{message}: alive counter skipped, expected {expected}, got {got} ({lost} lost)")]
    SkippedCounter {
        /// Message name.
        message: &'static str,
        /// Counter that should have come.
        expected: u8,
        /// Counter that came.
        got: u8,
        /// Number of frames lost.
        lost: u8,
        /// The (otherwise valid) content of the frame.
        value: Message,
    },
    /// A signal outside its DBC range (includes undefined enum values).
    #[error(transparent)]
    OutOfRange(#[from] RangeError),
}

/// Decodes a frame without the alive-counter check: identifier, frame kind, DLC, CRC and
/// ranges. Returns the message and its alive counter. Stateless; for tools and logs.
pub fn decode_unchecked(frame: &CanFrame) -> Result<(Message, u8), DecodeError> {
    fn typed<T: Wire>(frame: &CanFrame) -> Result<(Message, u8), DecodeError> {
        let word = check_typed::<T>(frame)?;
        Ok((value_typed::<T>(word)?.into(), alive_of_word(word)))
    }
    match kind_of(frame)? {
        MessageKind::Sync => typed::<Sync>(frame),
        MessageKind::ValveFeedback => typed::<ValveFeedback>(frame),
        MessageKind::ValvePressures => typed::<ValvePressures>(frame),
        MessageKind::PilotCommand => typed::<PilotCommand>(frame),
        MessageKind::ValveStatus => typed::<ValveStatus>(frame),
        MessageKind::CycleConfig => typed::<CycleConfig>(frame),
        MessageKind::CycleConfigAck => typed::<CycleConfigAck>(frame),
        MessageKind::ValveFeedback2 => typed::<ValveFeedback2>(frame),
        MessageKind::PilotCommand2 => typed::<PilotCommand2>(frame),
    }
}

/// Sender side: one alive-counter generator per message.
#[derive(Debug, Clone, Default)]
pub struct Encoder {
    alive: [AliveCounter; MessageKind::COUNT],
}

impl Encoder {
    /// All counters start at 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// Encodes `msg` with the next alive counter of its kind. The counter advances only when
    /// encoding succeeds, so a refused value does not look like a lost frame to the receiver.
    #[inline]
    pub fn encode(&mut self, msg: &Message) -> Result<CanFrame, EncodeError> {
        let slot = &mut self.alive[msg.kind() as usize];
        let mut probe = *slot;
        // Returned as is (not re-wrapped by `?`) so the frame is built in the caller's slot.
        let result = msg.encode_with_alive(probe.next_value());
        if result.is_ok() {
            *slot = probe;
        }
        result
    }
}

/// Receiver side: one E2E checker per message.
#[derive(Debug, Clone, Default)]
pub struct Decoder {
    checkers: [E2eChecker; MessageKind::COUNT],
}

impl Decoder {
    /// No frame seen yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Decodes and checks a frame; see [`DecodeError`] for the checks and their order
    /// (identifier, frame kind, DLC, CRC, alive counter, ranges).
    pub fn decode(&mut self, frame: &CanFrame) -> Result<Message, DecodeError> {
        match kind_of(frame)? {
            MessageKind::Sync => self.decode_typed::<Sync>(frame),
            MessageKind::ValveFeedback => self.decode_typed::<ValveFeedback>(frame),
            MessageKind::ValvePressures => self.decode_typed::<ValvePressures>(frame),
            MessageKind::PilotCommand => self.decode_typed::<PilotCommand>(frame),
            MessageKind::ValveStatus => self.decode_typed::<ValveStatus>(frame),
            MessageKind::CycleConfig => self.decode_typed::<CycleConfig>(frame),
            MessageKind::CycleConfigAck => self.decode_typed::<CycleConfigAck>(frame),
            MessageKind::ValveFeedback2 => self.decode_typed::<ValveFeedback2>(frame),
            MessageKind::PilotCommand2 => self.decode_typed::<PilotCommand2>(frame),
        }
    }

    #[inline(always)]
    fn decode_typed<T: Wire>(&mut self, frame: &CanFrame) -> Result<Message, DecodeError> {
        let spec = T::SPEC;
        let word = check_typed::<T>(frame)?;
        // The counter state advances before the range check, as a frame with a good CRC was
        // sent by the peer whatever its content.
        let counter = self.checkers[T::KIND as usize].check(alive_of_word(word));
        let value: Message = value_typed::<T>(word)?.into();
        match counter {
            Ok(()) => Ok(value),
            Err(CounterError::Repeated { counter }) => Err(DecodeError::RepeatedCounter {
                message: spec.name,
                counter,
            }),
            Err(CounterError::Skipped {
                expected,
                got,
                lost,
            }) => Err(DecodeError::SkippedCounter {
                message: spec.name,
                expected,
                got,
                lost,
                value,
            }),
        }
    }

    /// Forgets the counter state of one message (peer restarted, bus-off recovered).
    pub fn reset(&mut self, kind: MessageKind) {
        self.checkers[kind as usize].reset();
    }

    /// Forgets all counter states.
    pub fn reset_all(&mut self) {
        self.checkers = Default::default();
    }
}

/// The full cycle number whose low 8 bits are `low`, nearest to `reference` (the last Sync's
/// cycle): within -128..=+127 cycles of it, wrapping at 2^32.
pub fn unwrap_cycle(reference: u32, low: u8) -> u32 {
    let delta = low.wrapping_sub(reference as u8) as i8;
    reference.wrapping_add_signed(i32::from(delta))
}

/// [`unwrap_cycle`] on the bench's 64-bit cycle numbers: the full cycle whose low 8 bits are
/// `low`, within -128..=+127 cycles of `reference` (the last Sync's cycle).
pub fn unwrap_cycle64(reference: u64, low: u8) -> u64 {
    let delta = low.wrapping_sub(reference as u8) as i8;
    reference.wrapping_add_signed(i64::from(delta))
}

/// The full cycle number whose low 3 bits are `mod8` (`PilotCommand2.Cycle`), nearest to
/// `reference` (the last Sync's cycle): within -4..=+3 cycles of it.
pub fn unwrap_cycle64_mod8(reference: u64, mod8: u8) -> u64 {
    // the 3-bit difference, sign-extended from bit 2
    let d = i64::from(mod8.wrapping_sub(reference as u8) & 7);
    reference.wrapping_add_signed(if d >= 4 { d - 8 } else { d })
}
