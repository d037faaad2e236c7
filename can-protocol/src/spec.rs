//! The frame set of `spoolbench.dbc` as Rust constants (identifiers, DLCs, E2E data IDs, signal
//! layout and ranges, owned here: the codec and the emulator read them from this file) and the
//! little-endian bit packing the codec does with them.
//!
//! `tests/dbc.rs` parses the DBC with the can-dbc crate and proves these tables equal it, so
//! the DBC stays the one definition and this file its checked transcription.

/// The DBC text, for tools that want to ship or print it.
pub const DBC: &str = include_str!("../spoolbench.dbc");

/// Default bus bitrate, bit/s (DBC attribute `Baudrate`).
pub const DEFAULT_BITRATE: u32 = 1_000_000;

/// Who sends a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Node {
    /// The spoolbench daemon.
    Bench,
    /// The valve or the plant emulator.
    Valve,
}

impl Node {
    /// The node's name in the DBC.
    pub fn name(self) -> &'static str {
        match self {
            Node::Bench => "Bench",
            Node::Valve => "Valve",
        }
    }
}

/// One signal: Intel (little-endian) byte order, `physical = raw * factor + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalSpec {
    /// Signal name in the DBC.
    pub name: &'static str,
    /// Bit position of the least significant bit (DBC start bit for `@1`).
    pub start_bit: u8,
    /// Width in bits.
    pub len: u8,
    /// Two's-complement signed.
    pub signed: bool,
    /// Physical value of one raw step.
    pub factor: f64,
    /// Physical value of raw 0.
    pub offset: f64,
    /// Smallest valid raw value (DBC minimum in raw units).
    pub raw_min: i64,
    /// Largest valid raw value (DBC maximum in raw units).
    pub raw_max: i64,
    /// Physical unit as written in the DBC.
    pub unit: &'static str,
}

impl SignalSpec {
    const fn plain(name: &'static str, start_bit: u8, len: u8, raw_max: i64) -> Self {
        Self {
            name,
            start_bit,
            len,
            signed: false,
            factor: 1.0,
            offset: 0.0,
            raw_min: 0,
            raw_max,
            unit: "",
        }
    }

    /// Physical minimum.
    pub fn min(&self) -> f64 {
        self.raw_min as f64 * self.factor + self.offset
    }

    /// Physical maximum.
    pub fn max(&self) -> f64 {
        self.raw_max as f64 * self.factor + self.offset
    }

    /// Physical value of a raw value.
    pub fn physical(&self, raw: i64) -> f64 {
        raw as f64 * self.factor + self.offset
    }

    #[inline(always)]
    pub(crate) const fn mask(&self) -> u64 {
        if self.len >= 64 {
            u64::MAX
        } else {
            (1u64 << self.len) - 1
        }
    }

    /// Extracts this signal's raw value from a payload of up to 8 bytes.
    pub fn extract(&self, payload: &[u8]) -> i64 {
        self.extract_word(payload_word(payload))
    }

    /// Extracts this signal's raw value from a payload given as one little-endian word.
    #[inline(always)]
    pub(crate) const fn extract_word(&self, word: u64) -> i64 {
        let bits = (word >> self.start_bit) & self.mask();
        if self.signed && self.len < 64 && bits & (1 << (self.len - 1)) != 0 {
            (bits | !self.mask()) as i64
        } else {
            bits as i64
        }
    }

    /// Inserts a raw value (truncated to the signal's width) into a payload of up to 8 bytes.
    pub fn insert(&self, payload: &mut [u8], raw: i64) {
        let mut word = payload_word(payload);
        word &= !(self.mask() << self.start_bit);
        word |= ((raw as u64) & self.mask()) << self.start_bit;
        let bytes = word.to_le_bytes();
        let n = payload.len().min(8);
        payload[..n].copy_from_slice(&bytes[..n]);
    }
}

fn payload_word(payload: &[u8]) -> u64 {
    let mut bytes = [0u8; 8];
    let n = payload.len().min(8);
    bytes[..n].copy_from_slice(&payload[..n]);
    u64::from_le_bytes(bytes)
}

/// One message of the DBC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MessageSpec {
    /// Message name in the DBC.
    pub name: &'static str,
    /// 11-bit identifier.
    pub id: u16,
    /// Data length code (payload bytes).
    pub dlc: u8,
    /// AUTOSAR-style data ID folded into the CRC (DBC attribute `E2EDataID`).
    pub data_id: u16,
    /// Sender.
    pub sender: Node,
    /// Nominal cycle time at the default 1 kHz control rate, ms (DBC `GenMsgCycleTime`); 0 for
    /// a message sent on an event (once per run).
    pub cycle_time_ms: u16,
    /// The signals, CRC first, alive counter second.
    pub signals: &'static [SignalSpec],
    /// The axis count of the runs that carry it (`None`: runs of any axis count): the 1-axis
    /// frames `ValveFeedback`/`PilotCommand` or their 2-axis forms `ValveFeedback2`/
    /// `PilotCommand2`, never both.
    pub axes: Option<u8>,
}

impl MessageSpec {
    /// The signal called `name`.
    pub fn signal(&self, name: &str) -> Option<&'static SignalSpec> {
        self.signals.iter().find(|s| s.name == name)
    }
}

/// Largest |raw| of `ValveFeedback.Position`: 250000 = 25 mm.
pub const POSITION_RAW_MAX: i32 = 250_000;
/// Largest raw `ValvePressures.SupplyPressure`: 40000 = 40 MPa.
pub const SUPPLY_RAW_MAX: u16 = 40_000;
/// Largest |raw| of `ValvePressures.LoadPressure`: 32000 = 32 MPa.
pub const LOAD_RAW_MAX: i16 = 32_000;
/// Largest raw `ValvePressures.OilTemperature`: 190 = 150 degC.
pub const OIL_TEMPERATURE_RAW_MAX: u8 = 190;
/// Largest |raw| of `PilotCommand.PilotVoltage`: 1000000 = 10 V.
pub const PILOT_RAW_MAX: i32 = 1_000_000;
/// Smallest raw `CycleConfig.Rate`: the bench's lowest rate in mHz (`timing::MIN_RATE_MHZ`).
pub const RATE_RAW_MIN: u32 = timing::MIN_RATE_MHZ;
/// Largest raw `Rate` of `CycleConfig` and `CycleConfigAck`: the bench's highest rate in mHz
/// (`timing::MAX_RATE_MHZ`).
pub const RATE_RAW_MAX: u32 = timing::MAX_RATE_MHZ;
/// Largest raw `CycleConfigAck.Result` (the value table's last entry, `Unsupported`).
pub const CONFIG_RESULT_RAW_MAX: i64 = 2;

/// Largest raw `PilotCommand2.Cycle` and `ValveFeedback2.Cycle`: their 3 bits (k mod 8).
pub const CYCLE3_RAW_MAX: i64 = 7;

/// [`MessageSpec::axes`] of a message every run carries.
const AXES_ANY: Option<u8> = None;

const CRC: SignalSpec = SignalSpec::plain("CRC", 0, 8, 255);
const ALIVE: SignalSpec = SignalSpec::plain("AliveCounter", 8, 4, 15);

/// Identifier of `Sync` (CANopen SYNC COB-ID).
pub const SYNC_ID: u16 = 0x080;
/// Identifier of `ValveFeedback` (CANopen TPDO1 of node 1).
pub const VALVE_FEEDBACK_ID: u16 = 0x181;
/// Identifier of `ValvePressures` (CANopen TPDO2 of node 1).
pub const VALVE_PRESSURES_ID: u16 = 0x281;
/// Identifier of `PilotCommand` (CANopen RPDO1 of node 1).
pub const PILOT_COMMAND_ID: u16 = 0x201;
/// Identifier of `ValveFeedback2` (the 2-axis feedback; ValveFeedback's neighbour, same
/// priority against the command).
pub const VALVE_FEEDBACK2_ID: u16 = 0x182;
/// Identifier of `PilotCommand2` (the 2-axis command; PilotCommand's neighbour).
pub const PILOT_COMMAND2_ID: u16 = 0x202;
/// Identifier of `ValveStatus` (CANopen heartbeat COB-ID of node 1; not a CANopen heartbeat).
pub const VALVE_STATUS_ID: u16 = 0x701;
/// Identifier of `CycleConfig` (CANopen SDO request COB-ID of node 1: the write of 0x1006).
pub const CYCLE_CONFIG_ID: u16 = 0x601;
/// Identifier of `CycleConfigAck` (CANopen SDO response COB-ID of node 1).
pub const CYCLE_CONFIG_ACK_ID: u16 = 0x581;

/// `Sync`: start of cycle k, full 32-bit cycle number.
pub const SYNC: MessageSpec = MessageSpec {
    name: "Sync",
    id: SYNC_ID,
    dlc: 6,
    data_id: 0x5B01,
    sender: Node::Bench,
    cycle_time_ms: 1,
    axes: AXES_ANY,
    signals: &[
        CRC,
        ALIVE,
        SignalSpec::plain("Cycle", 16, 32, u32::MAX as i64),
    ],
};

/// `ValveFeedback`: main-spool position and valve state sampled at Sync(k).
pub const VALVE_FEEDBACK: MessageSpec = MessageSpec {
    name: "ValveFeedback",
    id: VALVE_FEEDBACK_ID,
    dlc: 6,
    data_id: 0x5B02,
    sender: Node::Valve,
    cycle_time_ms: 1,
    axes: Some(1),
    signals: &[
        CRC,
        ALIVE,
        SignalSpec::plain("ValveState", 12, 4, 4),
        SignalSpec::plain("Cycle", 16, 8, 255),
        position_signal("Position", 24, 24),
    ],
};

/// `ValvePressures`: supply and load pressure and oil temperature sampled at Sync(k).
pub const VALVE_PRESSURES: MessageSpec = MessageSpec {
    name: "ValvePressures",
    id: VALVE_PRESSURES_ID,
    dlc: 8,
    data_id: 0x5B03,
    sender: Node::Valve,
    cycle_time_ms: 1,
    axes: AXES_ANY,
    signals: &[
        CRC,
        ALIVE,
        SignalSpec::plain("Cycle", 16, 8, 255),
        SignalSpec {
            name: "SupplyPressure",
            start_bit: 24,
            len: 16,
            signed: false,
            factor: crate::scale::PRESSURE_LSB_PA,
            offset: 0.0,
            raw_min: 0,
            raw_max: SUPPLY_RAW_MAX as i64,
            unit: "Pa",
        },
        SignalSpec {
            name: "LoadPressure",
            start_bit: 40,
            len: 16,
            signed: true,
            factor: crate::scale::PRESSURE_LSB_PA,
            offset: 0.0,
            raw_min: -(LOAD_RAW_MAX as i64),
            raw_max: LOAD_RAW_MAX as i64,
            unit: "Pa",
        },
        SignalSpec {
            name: "OilTemperature",
            start_bit: 56,
            len: 8,
            signed: false,
            factor: crate::scale::TEMPERATURE_LSB_C,
            offset: crate::scale::TEMPERATURE_OFFSET_C,
            raw_min: 0,
            raw_max: OIL_TEMPERATURE_RAW_MAX as i64,
            unit: "degC",
        },
    ],
};

/// `PilotCommand`: the pilot voltage computed from ValveFeedback(k).
pub const PILOT_COMMAND: MessageSpec = MessageSpec {
    name: "PilotCommand",
    id: PILOT_COMMAND_ID,
    dlc: 6,
    data_id: 0x5B04,
    sender: Node::Bench,
    cycle_time_ms: 1,
    axes: Some(1),
    signals: &[
        CRC,
        ALIVE,
        SignalSpec::plain("Enable", 12, 1, 1),
        SignalSpec::plain("Cycle", 16, 8, 255),
        pilot_signal("PilotVoltage", 24),
    ],
};

/// The valve's position signal of one axis (`ValveFeedback.Position`: 24 bits;
/// `ValveFeedback2.Position0` and `.Position1`: 23 bits, room for the cycle): 0.1 um, +-25 mm
/// either way (+-250000 needs 19 bits).
const fn position_signal(name: &'static str, start_bit: u8, len: u8) -> SignalSpec {
    SignalSpec {
        name,
        start_bit,
        len,
        signed: true,
        factor: crate::scale::POSITION_LSB_M,
        offset: 0.0,
        raw_min: -(POSITION_RAW_MAX as i64),
        raw_max: POSITION_RAW_MAX as i64,
        unit: "m",
    }
}

/// The pilot signal of one axis (`PilotCommand.PilotVoltage`, `PilotCommand2.PilotVoltage0`
/// and `.PilotVoltage1`): 24 bits, 10 uV, +-10 V.
const fn pilot_signal(name: &'static str, start_bit: u8) -> SignalSpec {
    SignalSpec {
        name,
        start_bit,
        len: 24,
        signed: true,
        factor: crate::scale::PILOT_LSB_V,
        offset: 0.0,
        raw_min: -(PILOT_RAW_MAX as i64),
        raw_max: PILOT_RAW_MAX as i64,
        unit: "V",
    }
}

/// `ValveFeedback2`: both spools' positions and the valve state sampled at Sync(k), in a 2-axis
/// run (instead of `ValveFeedback`). The cycle is k mod 8 (3 bits, as in `PilotCommand2`), so
/// that an answer arriving after the next Sync is known for the late answer it is: the bits
/// come from the state (3 bits hold its five values) and from the positions (23 bits each,
/// still 0.1 um over +-25 mm). Data ID 0x5B0A: the layout without the cycle (0x5B08, retired)
/// fails the CRC instead of being read with its bits shifted.
pub const VALVE_FEEDBACK2: MessageSpec = MessageSpec {
    name: "ValveFeedback2",
    id: VALVE_FEEDBACK2_ID,
    dlc: 8,
    data_id: 0x5B0A,
    sender: Node::Valve,
    cycle_time_ms: 1,
    axes: Some(2),
    signals: &[
        CRC,
        ALIVE,
        SignalSpec::plain("ValveState", 12, 3, 4),
        SignalSpec::plain("Cycle", 15, 3, CYCLE3_RAW_MAX),
        position_signal("Position0", 18, 23),
        position_signal("Position1", 41, 23),
    ],
};

/// `PilotCommand2`: both pilot voltages computed from ValveFeedback2(k), in a 2-axis run
/// (instead of `PilotCommand`). The cycle is its low 3 bits (k mod 8): what is left of the 8
/// bytes beside the two 24-bit voltages, CRC, counter and Enable.
pub const PILOT_COMMAND2: MessageSpec = MessageSpec {
    name: "PilotCommand2",
    id: PILOT_COMMAND2_ID,
    dlc: 8,
    data_id: 0x5B09,
    sender: Node::Bench,
    cycle_time_ms: 1,
    axes: Some(2),
    signals: &[
        CRC,
        ALIVE,
        SignalSpec::plain("Enable", 12, 1, 1),
        SignalSpec::plain("Cycle", 13, 3, CYCLE3_RAW_MAX),
        pilot_signal("PilotVoltage0", 16),
        pilot_signal("PilotVoltage1", 40),
    ],
};

/// `ValveStatus`: heartbeat with the valve's state and fault code.
pub const VALVE_STATUS: MessageSpec = MessageSpec {
    name: "ValveStatus",
    id: VALVE_STATUS_ID,
    dlc: 4,
    data_id: 0x5B05,
    sender: Node::Valve,
    cycle_time_ms: 100,
    axes: AXES_ANY,
    signals: &[
        CRC,
        ALIVE,
        SignalSpec::plain("ValveState", 12, 4, 4),
        SignalSpec::plain("FaultCode", 16, 8, 7),
        SignalSpec::plain("Cycle", 24, 8, 255),
    ],
};

/// The run's control rate, sent by the bench before the run's first Sync (and again until it
/// is answered); the valve integrates at this rate or refuses it (`CycleConfigAck`). The role
/// CiA 301's 0x1006 (communication cycle period) plays, with the rate in mHz instead of the
/// period in us, so that the valve derives the core's period bit for bit.
pub const CYCLE_CONFIG: MessageSpec = MessageSpec {
    name: "CycleConfig",
    id: CYCLE_CONFIG_ID,
    dlc: 7,
    data_id: 0x5B06,
    sender: Node::Bench,
    cycle_time_ms: 0,
    axes: AXES_ANY,
    signals: &[
        CRC,
        ALIVE,
        SignalSpec::plain("Sequence", 16, 8, 255),
        RATE_SIGNAL_CONFIG,
    ],
};

/// The valve's answer to `CycleConfig`: the request's sequence, the result, and the rate the
/// valve integrates at from now on (its own fixed rate when it refuses; 0: none).
pub const CYCLE_CONFIG_ACK: MessageSpec = MessageSpec {
    name: "CycleConfigAck",
    id: CYCLE_CONFIG_ACK_ID,
    dlc: 7,
    data_id: 0x5B07,
    sender: Node::Valve,
    cycle_time_ms: 0,
    axes: AXES_ANY,
    signals: &[
        CRC,
        ALIVE,
        SignalSpec::plain("Result", 12, 4, CONFIG_RESULT_RAW_MAX),
        SignalSpec::plain("Sequence", 16, 8, 255),
        SignalSpec {
            raw_min: 0,
            ..RATE_SIGNAL_CONFIG
        },
    ],
};

/// `Rate` of `CycleConfig`: 1 mHz per bit, the bench's range.
const RATE_SIGNAL_CONFIG: SignalSpec = SignalSpec {
    name: "Rate",
    start_bit: 24,
    len: 32,
    signed: false,
    factor: 0.001,
    offset: 0.0,
    raw_min: RATE_RAW_MIN as i64,
    raw_max: RATE_RAW_MAX as i64,
    unit: "Hz",
};

/// Every message of the bus, in identifier order.
pub const MESSAGES: [&MessageSpec; 9] = [
    &SYNC,
    &VALVE_FEEDBACK,
    &VALVE_FEEDBACK2,
    &PILOT_COMMAND,
    &PILOT_COMMAND2,
    &VALVE_PRESSURES,
    &CYCLE_CONFIG_ACK,
    &CYCLE_CONFIG,
    &VALVE_STATUS,
];

/// Whether a message is sent once per cycle or heartbeat (`GenMsgCycleTime` > 0), not on an
/// event such as a run start.
pub fn is_periodic(m: &MessageSpec) -> bool {
    m.cycle_time_ms > 0
}

/// Whether a run with `axes` axes carries message `m` (every message but the other axis count's
/// feedback and command).
pub fn carried_with_axes(m: &MessageSpec, axes: u8) -> bool {
    m.axes.is_none_or(|a| a == axes)
}

/// The message with identifier `id`.
pub fn message_by_id(id: u16) -> Option<&'static MessageSpec> {
    MESSAGES.iter().copied().find(|m| m.id == id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signals_do_not_overlap_and_fit_the_dlc() {
        for m in MESSAGES {
            let mut used = 0u64;
            for s in m.signals {
                let mask = s.mask() << s.start_bit;
                assert_eq!(used & mask, 0, "{}.{} overlaps", m.name, s.name);
                used |= mask;
                assert!(
                    u32::from(s.start_bit) + u32::from(s.len) <= 8 * u32::from(m.dlc),
                    "{}.{} exceeds DLC {}",
                    m.name,
                    s.name,
                    m.dlc
                );
                let (lo, hi) = if s.signed {
                    (-(1i64 << (s.len - 1)), (1i64 << (s.len - 1)) - 1)
                } else {
                    (0, s.mask() as i64)
                };
                assert!(lo <= s.raw_min && s.raw_max <= hi, "{}.{}", m.name, s.name);
            }
            assert_eq!(m.signals[0], CRC);
            assert_eq!(m.signals[1], ALIVE);
        }
    }

    #[test]
    fn insert_then_extract_is_identity_at_the_extremes() {
        for m in MESSAGES {
            for s in m.signals {
                for raw in [s.raw_min, s.raw_max, (s.raw_min + s.raw_max) / 2] {
                    let mut payload = [0xA5u8; 8];
                    s.insert(&mut payload[..m.dlc as usize], raw);
                    assert_eq!(s.extract(&payload[..m.dlc as usize]), raw, "{}", s.name);
                }
            }
        }
    }

    #[test]
    fn identifiers_and_data_ids_are_unique() {
        for (i, a) in MESSAGES.iter().enumerate() {
            for b in &MESSAGES[i + 1..] {
                assert_ne!(a.id, b.id);
                assert_ne!(a.data_id, b.data_id);
            }
            assert_eq!(message_by_id(a.id).unwrap().name, a.name);
        }
    }
}
