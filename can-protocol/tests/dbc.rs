//! Proves the Rust codec equals `spoolbench.dbc` as parsed by the can-dbc crate: message ids,
//! DLCs, senders, attributes, every signal's layout, scale, offset and range, the value tables,
//! and encode/decode agreement with a packer written from the parsed DBC alone.

mod support;

use can_dbc::{AttributeValue, ByteOrder, Dbc, MessageId, NumericValue, ValueType};
use can_protocol::codec::{decode_unchecked, ConfigResult, FaultCode, Message, ValveState};
use can_protocol::e2e;
use can_protocol::frame::{CanFrame, CanId};
use can_protocol::spec::{self, MessageSpec, MESSAGES};
use can_protocol::{DecodeError, RangeError};

fn dbc() -> Dbc {
    Dbc::try_from(spec::DBC).expect("spoolbench.dbc parses")
}

fn num(v: &NumericValue) -> f64 {
    match *v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

fn attr_int(dbc: &Dbc, id: MessageId, name: &str) -> i64 {
    match dbc.resolved_message_attribute(id, name) {
        Some(AttributeValue::Uint(u)) => *u as i64,
        Some(AttributeValue::Int(i)) => *i,
        Some(AttributeValue::Double(d)) => *d as i64,
        other => panic!("attribute {name} of {id:?}: {other:?}"),
    }
}

fn dbc_message<'a>(dbc: &'a Dbc, spec: &MessageSpec) -> &'a can_dbc::Message {
    dbc.messages
        .iter()
        .find(|m| m.name == spec.name)
        .unwrap_or_else(|| panic!("{} missing from the DBC", spec.name))
}

/// Raw range of a DBC signal, from its physical min/max.
fn raw_range(s: &can_dbc::Signal) -> (i64, i64) {
    let lo = ((num(&s.min) - s.offset) / s.factor).round() as i64;
    let hi = ((num(&s.max) - s.offset) / s.factor).round() as i64;
    (lo, hi)
}

/// Bit positions of a signal, LSB first, from the DBC definition alone (both byte orders).
fn bit_positions(s: &can_dbc::Signal) -> Vec<usize> {
    let start = s.start_bit as usize;
    match s.byte_order {
        ByteOrder::LittleEndian => (start..start + s.size as usize).collect(),
        ByteOrder::BigEndian => {
            // Motorola: start bit is the MSB; walk towards the LSB in "sawtooth" order.
            let mut bits = Vec::new();
            let mut pos = start;
            for _ in 0..s.size {
                bits.push(pos);
                if pos.is_multiple_of(8) {
                    pos += 15;
                } else {
                    pos -= 1;
                }
            }
            bits.reverse();
            bits
        }
    }
}

fn dbc_pack(payload: &mut [u8], s: &can_dbc::Signal, raw: i64) {
    for (i, pos) in bit_positions(s).into_iter().enumerate() {
        let bit = ((raw as u64) >> i) & 1;
        payload[pos / 8] = (payload[pos / 8] & !(1 << (pos % 8))) | ((bit as u8) << (pos % 8));
    }
}

fn dbc_unpack(payload: &[u8], s: &can_dbc::Signal) -> i64 {
    let mut raw = 0u64;
    for (i, pos) in bit_positions(s).into_iter().enumerate() {
        raw |= u64::from((payload[pos / 8] >> (pos % 8)) & 1) << i;
    }
    if s.value_type == ValueType::Signed && raw & (1 << (s.size - 1)) != 0 {
        raw |= !((1u64 << s.size) - 1);
    }
    raw as i64
}

/// The physical value the typed message holds for a signal.
fn typed_value(msg: &Message, signal: &str) -> f64 {
    support::typed_value(msg, signal)
        .unwrap_or_else(|| panic!("no typed field for {signal} in {msg:?}"))
}

struct XorShift(u64);
impl XorShift {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn in_range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % ((hi - lo) as u64 + 1)) as i64
    }
}

#[test]
fn messages_and_signals_equal_the_dbc() {
    let dbc = dbc();
    assert_eq!(dbc.messages.len(), MESSAGES.len());
    for spec in MESSAGES {
        let m = dbc_message(&dbc, spec);
        assert_eq!(m.id, MessageId::Standard(spec.id), "{}", spec.name);
        assert_eq!(m.size, u64::from(spec.dlc), "{}", spec.name);
        assert_eq!(
            m.transmitter.as_deref(),
            Some(spec.sender.name()),
            "{}",
            spec.name
        );
        assert_eq!(attr_int(&dbc, m.id, "E2EDataID"), i64::from(spec.data_id));
        assert_eq!(
            attr_int(&dbc, m.id, "GenMsgCycleTime"),
            i64::from(spec.cycle_time_ms)
        );
        assert_eq!(m.signals.len(), spec.signals.len(), "{}", spec.name);
        for s in &m.signals {
            let r = spec
                .signal(&s.name)
                .unwrap_or_else(|| panic!("{}.{} not in the Rust table", spec.name, s.name));
            let what = format!("{}.{}", spec.name, s.name);
            assert_eq!(s.byte_order, ByteOrder::LittleEndian, "{what}");
            assert_eq!(s.start_bit, u64::from(r.start_bit), "{what}");
            assert_eq!(s.size, u64::from(r.len), "{what}");
            assert_eq!(s.value_type == ValueType::Signed, r.signed, "{what}");
            assert_eq!(s.factor, r.factor, "{what}");
            assert_eq!(s.offset, r.offset, "{what}");
            assert_eq!(raw_range(s), (r.raw_min, r.raw_max), "{what}");
            assert_eq!(s.unit, r.unit, "{what}");
        }
    }
    let baud = match dbc
        .attribute_values_database
        .iter()
        .find(|a| a.name == "Baudrate")
    {
        Some(a) => a.value.clone(),
        None => panic!("no Baudrate attribute"),
    };
    assert_eq!(baud, AttributeValue::Uint(u64::from(spec::DEFAULT_BITRATE)));
}

#[test]
fn value_tables_equal_the_enums() {
    let dbc = dbc();
    for (id, sig) in [
        (spec::VALVE_FEEDBACK_ID, "ValveState"),
        (spec::VALVE_FEEDBACK2_ID, "ValveState"),
        (spec::VALVE_STATUS_ID, "ValveState"),
    ] {
        let table = dbc
            .value_descriptions_for_signal(MessageId::Standard(id), sig)
            .expect("value table");
        assert_eq!(table.len(), ValveState::ALL.len());
        for (d, s) in table.iter().zip(ValveState::ALL) {
            assert_eq!((d.id, d.description.as_str()), (s as i64, s.name()));
        }
    }
    let table = dbc
        .value_descriptions_for_signal(MessageId::Standard(spec::VALVE_STATUS_ID), "FaultCode")
        .expect("value table");
    assert_eq!(table.len(), FaultCode::ALL.len());
    for (d, f) in table.iter().zip(FaultCode::ALL) {
        assert_eq!((d.id, d.description.as_str()), (f as i64, f.name()));
    }
    let table = dbc
        .value_descriptions_for_signal(MessageId::Standard(spec::CYCLE_CONFIG_ACK_ID), "Result")
        .expect("value table");
    assert_eq!(table.len(), ConfigResult::ALL.len());
    for (d, r) in table.iter().zip(ConfigResult::ALL) {
        assert_eq!((d.id, d.description.as_str()), (r as i64, r.name()));
    }
}

#[test]
fn codec_agrees_with_a_packer_built_from_the_dbc() {
    let dbc = dbc();
    let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
    for spec in MESSAGES {
        let m = dbc_message(&dbc, spec);
        let data_id = attr_int(&dbc, m.id, "E2EDataID") as u16;
        let crc = m.signals.iter().find(|s| s.name == "CRC").unwrap();
        let alive_sig = m.signals.iter().find(|s| s.name == "AliveCounter").unwrap();
        for round in 0..400 {
            let mut payload = vec![0u8; m.size as usize];
            let mut raws = Vec::new();
            for s in m.signals.iter().filter(|s| s.name != "CRC") {
                let (lo, hi) = raw_range(s);
                // The first rounds pin every signal to its minimum, then its maximum.
                let raw = match round {
                    0 => lo,
                    1 => hi,
                    _ => rng.in_range(lo, hi),
                };
                dbc_pack(&mut payload, s, raw);
                raws.push((s, raw));
            }
            let crc_value = i64::from(e2e::crc8(data_id, &payload));
            dbc_pack(&mut payload, crc, crc_value);
            let frame = CanFrame::new_data(CanId::Standard(spec.id), &payload).unwrap();

            let (msg, alive) = decode_unchecked(&frame)
                .unwrap_or_else(|e| panic!("{}: {e} for {payload:02X?}", spec.name));
            for (s, raw) in &raws {
                let physical = *raw as f64 * s.factor + s.offset;
                if s.name == "AliveCounter" {
                    assert_eq!(i64::from(alive), *raw);
                } else {
                    assert_eq!(
                        typed_value(&msg, &s.name),
                        physical,
                        "{}.{}",
                        spec.name,
                        s.name
                    );
                }
                assert_eq!(dbc_unpack(&payload, s), *raw);
            }
            let reencoded = msg.encode_with_alive(alive).unwrap();
            assert_eq!(reencoded.data(), &payload[..], "{}", spec.name);
            assert_eq!(dbc_unpack(reencoded.data(), alive_sig), i64::from(alive));
        }
    }
}

#[test]
fn values_just_outside_the_dbc_range_are_refused() {
    let dbc = dbc();
    for spec in MESSAGES {
        let m = dbc_message(&dbc, spec);
        let data_id = attr_int(&dbc, m.id, "E2EDataID") as u16;
        let crc = m.signals.iter().find(|s| s.name == "CRC").unwrap();
        for s in m
            .signals
            .iter()
            .filter(|s| s.name != "CRC" && s.name != "AliveCounter")
        {
            let (lo, hi) = raw_range(s);
            let (width_lo, width_hi) = if s.value_type == ValueType::Signed {
                (-(1i64 << (s.size - 1)), (1i64 << (s.size - 1)) - 1)
            } else {
                (0, ((1u64 << s.size) - 1) as i64)
            };
            for bad in [lo - 1, hi + 1] {
                if bad < width_lo || bad > width_hi {
                    continue; // the range spans the whole width: nothing lies outside
                }
                let mut payload = vec![0u8; m.size as usize];
                for other in m.signals.iter().filter(|o| o.name != "CRC") {
                    let (olo, _) = raw_range(other);
                    dbc_pack(&mut payload, other, olo);
                }
                dbc_pack(&mut payload, s, bad);
                let crc_value = i64::from(e2e::crc8(data_id, &payload));
                dbc_pack(&mut payload, crc, crc_value);
                let frame = CanFrame::new_data(CanId::Standard(spec.id), &payload).unwrap();
                let signal = spec.signal(&s.name).unwrap().name;
                assert_eq!(
                    decode_unchecked(&frame),
                    Err(DecodeError::OutOfRange(RangeError {
                        message: spec.name,
                        signal,
                        raw: bad,
                        min: lo,
                        max: hi
                    }))
                );
            }
        }
    }
}
