//! The codec's tests: every message round-trips, every check rejects what it must.

use super::*;
use crate::scale;

fn sample_messages() -> Vec<Message> {
    vec![
        Message::Sync(Sync { cycle: 0xDEAD_BEEF }),
        Message::ValveFeedback(ValveFeedback::new(300, ValveState::Active, -0.0012345).unwrap()),
        Message::ValvePressures(ValvePressures::new(301, 5e6, -1.2e6, 45.0).unwrap()),
        Message::PilotCommand(PilotCommand::new(302, true, -3.21).unwrap()),
        Message::ValveStatus(ValveStatus {
            state: ValveState::Fault,
            fault: FaultCode::SyncLost,
            cycle_low: 7,
        }),
        Message::CycleConfig(CycleConfig {
            sequence: 3,
            rate_mhz: 2_000_000,
        }),
        Message::CycleConfigAck(CycleConfigAck {
            sequence: 3,
            result: ConfigResult::FixedRate,
            rate_mhz: 1_000_000,
        }),
        Message::ValveFeedback2(
            ValveFeedback2::new(302, ValveState::Active, [-0.0012345, 0.0249]).unwrap(),
        ),
        Message::PilotCommand2(PilotCommand2::new(303, true, [-3.21, 9.99999]).unwrap()),
    ]
}

#[test]
fn encode_decode_round_trip_with_counters() {
    let mut enc = Encoder::new();
    let mut dec = Decoder::new();
    for _ in 0..20 {
        for msg in sample_messages() {
            let frame = enc.encode(&msg).unwrap();
            assert_eq!(frame.len(), usize::from(msg.kind().spec().dlc));
            assert_eq!(dec.decode(&frame).unwrap(), msg);
        }
    }
}

#[test]
fn physical_helpers_invert() {
    let fb = ValveFeedback::new(1, ValveState::Hold, 0.006).unwrap();
    assert_eq!(fb.position_raw, 60_000);
    assert_eq!(fb.position_m(), scale::quantise_position(0.006));
    let p = ValvePressures::new(1, 5e6, -2e5, -40.0).unwrap();
    assert_eq!(
        (p.supply_raw, p.load_raw, p.oil_temperature_raw),
        (5000, -200, 0)
    );
    assert_eq!(
        (p.supply_pa(), p.load_pa(), p.oil_temperature_c()),
        (5e6, -2e5, -40.0)
    );
    let c = PilotCommand::new(1, true, 9.999_94).unwrap();
    assert_eq!(c.pilot_raw, 999_994);
    assert_eq!(c.pilot_v(), scale::quantise_pilot(9.999_94));
}

#[test]
fn saturating_constructors_clamp_to_the_dbc_range() {
    let (fb, sat) = ValveFeedback::new_saturating(3, ValveState::Active, 0.1);
    assert!(sat);
    assert_eq!(fb.position_raw, ValveFeedback::POSITION_RAW_MAX);
    let (fb, sat) = ValveFeedback::new_saturating(3, ValveState::Active, -0.001);
    assert!(!sat);
    assert_eq!(
        fb,
        ValveFeedback::new(3, ValveState::Active, -0.001).unwrap()
    );
    assert!(ValveFeedback::new_saturating(0, ValveState::Init, f64::NAN).1);
    let (p, sat) = ValvePressures::new_saturating(1, 5e7, -4e7, 200.0);
    assert!(sat);
    assert_eq!(
        (p.supply_pa(), p.load_pa(), p.oil_temperature_c()),
        (40e6, -32e6, 150.0)
    );
    let (p, sat) = ValvePressures::new_saturating(1, 5e6, 1e5, 40.0);
    assert!(!sat);
    assert_eq!(p, ValvePressures::new(1, 5e6, 1e5, 40.0).unwrap());
    for m in [Message::ValveFeedback(fb), Message::ValvePressures(p)] {
        assert!(m.encode_with_alive(0).is_ok());
    }
    assert_eq!(PilotCommand::PILOT_MAX_V, 10.0);
}

#[test]
fn encode_refuses_out_of_range_values() {
    assert_eq!(
        PilotCommand::new(0, true, 10.5).unwrap_err(),
        EncodeError::OutOfRange(RangeError {
            message: "PilotCommand",
            signal: "PilotVoltage",
            raw: 1_050_000,
            min: -1_000_000,
            max: 1_000_000
        })
    );
    assert!(matches!(
        ValveFeedback::new(0, ValveState::Active, f64::NAN),
        Err(EncodeError::NotRepresentable {
            signal: "Position",
            ..
        })
    ));
    assert!(ValveFeedback::new(0, ValveState::Active, 0.03).is_err());
    assert!(ValvePressures::new(0, -1e3, 0.0, 20.0).is_err());
    let mut enc = Encoder::new();
    let bad = Message::ValveFeedback(ValveFeedback {
        cycle_low: 0,
        state: ValveState::Init,
        position_raw: 250_001,
    });
    assert!(enc.encode(&bad).is_err());
    // The refused frame did not consume a counter value.
    let good = enc.encode(&sample_messages()[1]).unwrap();
    assert_eq!(e2e::alive_of(good.data()), 0);
}

#[test]
fn decoder_names_each_failure() {
    let msg = sample_messages()[3];
    let frame = msg.encode_with_alive(4).unwrap();
    let mut dec = Decoder::new();
    assert_eq!(dec.decode(&frame).unwrap(), msg);
    assert_eq!(
        dec.decode(&frame),
        Err(DecodeError::RepeatedCounter {
            message: "PilotCommand",
            counter: 4
        })
    );
    let skipped = msg.encode_with_alive(7).unwrap();
    assert_eq!(
        dec.decode(&skipped),
        Err(DecodeError::SkippedCounter {
            message: "PilotCommand",
            expected: 5,
            got: 7,
            lost: 2,
            value: msg
        })
    );

    let mut corrupt = frame.data().to_vec();
    corrupt[3] ^= 0x01;
    let corrupt = CanFrame::new_data(frame.id(), &corrupt).unwrap();
    let computed = e2e::crc8(spec::PILOT_COMMAND.data_id, corrupt.data());
    assert_eq!(
        dec.decode(&corrupt),
        Err(DecodeError::BadCrc {
            message: "PilotCommand",
            computed,
            got: frame.data()[0]
        })
    );

    let short = CanFrame::new_data(frame.id(), &frame.data()[..4]).unwrap();
    assert_eq!(
        dec.decode(&short),
        Err(DecodeError::WrongDlc {
            message: "PilotCommand",
            expected: 6,
            got: 4
        })
    );
    let unknown = CanFrame::new_data(CanId::Standard(0x123), frame.data()).unwrap();
    assert_eq!(
        dec.decode(&unknown),
        Err(DecodeError::UnknownId {
            id: 0x123,
            extended: false
        })
    );
    let ext = CanFrame::new_data(CanId::Extended(0x201), frame.data()).unwrap();
    assert!(matches!(
        dec.decode(&ext),
        Err(DecodeError::UnknownId { extended: true, .. })
    ));
    let rtr = CanFrame::new_remote(frame.id(), 5).unwrap();
    assert!(matches!(
        dec.decode(&rtr),
        Err(DecodeError::NotClassicData {
            kind: FrameKind::Remote,
            ..
        })
    ));

    // A frame with a valid CRC but an undefined enum value.
    let mut payload = [0u8; 4];
    spec::VALVE_STATUS
        .signal("ValveState")
        .unwrap()
        .insert(&mut payload, 9);
    e2e::protect(spec::VALVE_STATUS.data_id, 0, &mut payload);
    let frame = CanFrame::new_data(CanId::Standard(spec::VALVE_STATUS_ID), &payload).unwrap();
    assert_eq!(
        dec.decode(&frame),
        Err(DecodeError::OutOfRange(RangeError {
            message: "ValveStatus",
            signal: "ValveState",
            raw: 9,
            min: 0,
            max: 4
        }))
    );
}

#[test]
fn a_frame_on_the_wrong_id_fails_its_crc() {
    // ValveFeedback and Sync share DLC 6: the data ID is what tells them apart.
    let fb = sample_messages()[1].encode_with_alive(0).unwrap();
    let moved = CanFrame::new_data(CanId::Standard(spec::SYNC_ID), fb.data()).unwrap();
    assert!(matches!(
        decode_unchecked(&moved),
        Err(DecodeError::BadCrc { .. })
    ));
}

#[test]
fn from_id_agrees_with_the_spec_table() {
    for kind in MessageKind::ALL {
        let id = CanId::Standard(kind.spec().id);
        assert_eq!(MessageKind::from_id(id), Some(kind));
        assert_eq!(
            MessageKind::from_id(CanId::Extended(kind.spec().id.into())),
            None
        );
    }
    for raw in 0..=0x7FFu16 {
        let by_table = MessageKind::ALL.into_iter().find(|k| k.spec().id == raw);
        assert_eq!(MessageKind::from_id(CanId::Standard(raw)), by_table);
    }
}

#[test]
fn fast_encoder_equals_the_slice_codec() {
    // The word-at-a-time encoder against the signal-by-signal definition (`insert` on a
    // byte slice, then `e2e::protect`), for every alive counter.
    for msg in sample_messages() {
        let spec = msg.kind().spec();
        for alive in 0..e2e::ALIVE_MODULUS {
            let frame = msg.encode_with_alive(alive).unwrap();
            let mut payload = [0u8; 8];
            let payload = &mut payload[..usize::from(spec.dlc)];
            let raw = match msg {
                Message::Sync(m) => Wire::raw(&m),
                Message::ValveFeedback(m) => Wire::raw(&m),
                Message::ValvePressures(m) => Wire::raw(&m),
                Message::PilotCommand(m) => Wire::raw(&m),
                Message::ValveStatus(m) => Wire::raw(&m),
                Message::CycleConfig(m) => Wire::raw(&m),
                Message::CycleConfigAck(m) => Wire::raw(&m),
                Message::ValveFeedback2(m) => Wire::raw(&m),
                Message::PilotCommand2(m) => Wire::raw(&m),
            };
            for (signal, value) in spec.signals.iter().zip(raw).skip(2) {
                signal.insert(payload, value);
            }
            e2e::protect(spec.data_id, alive, payload);
            assert_eq!(frame.data(), &payload[..], "{} alive {alive}", spec.name);
            assert_eq!(frame, CanFrame::new_data(frame.id(), payload).unwrap());
        }
    }
}

#[test]
fn cycle_unwrapping() {
    assert_eq!(unwrap_cycle(1000, 1000u32 as u8), 1000);
    assert_eq!(unwrap_cycle(1000, 999u32 as u8), 999);
    assert_eq!(unwrap_cycle(1000, (1000u32 - 128) as u8), 1000 - 128);
    assert_eq!(unwrap_cycle(1000, (1000u32 + 127) as u8), 1000 + 127);
    assert_eq!(unwrap_cycle(3, 0xFE), u32::MAX - 1); // wraps below zero
    assert_eq!(unwrap_cycle(u32::MAX, 1), 1);
    for reference in [0u32, 5, 255, 256, 70_000, u32::MAX - 3] {
        for d in -128i32..=127 {
            let c = reference.wrapping_add_signed(d);
            assert_eq!(unwrap_cycle(reference, c as u8), c);
        }
    }
    for reference in [200u64, 255, 256, 70_000, 1 << 40, (1 << 32) + 3] {
        for d in -128i64..=127 {
            let c = reference.wrapping_add_signed(d);
            assert_eq!(unwrap_cycle64(reference, c as u8), c);
            // what the bridge computed by hand from the 32-bit rule
            let c32 = unwrap_cycle(reference as u32, c as u8);
            let by_hand =
                reference.wrapping_add_signed(i64::from(c32.wrapping_sub(reference as u32) as i32));
            assert_eq!(by_hand, c);
        }
    }
}

#[test]
fn two_axis_frames_carry_both_axes_at_the_one_axis_scaling() {
    let fb = ValveFeedback2::new(13, ValveState::Hold, [0.006, -0.0123456]).unwrap();
    assert_eq!(fb.position_raw, [60_000, -123_456]);
    // each axis equals the 1-axis frame's value, bit for bit
    let one = |y| {
        ValveFeedback::new(0, ValveState::Hold, y)
            .unwrap()
            .position_m()
    };
    assert_eq!(fb.positions_m(), [one(0.006), one(-0.0123456)]);
    let cmd = PilotCommand2::new(1003, true, [9.999_94, -0.000_04]).unwrap();
    assert_eq!(
        (cmd.cycle_mod8, cmd.pilot_raw),
        ((1003u64 % 8) as u8, [999_994, -4])
    );
    let one = |u| PilotCommand::new(0, true, u).unwrap().pilot_v();
    assert_eq!(cmd.pilot_v(), [one(9.999_94), one(-0.000_04)]);
    // both 8 bytes, each on its own identifier
    for (msg, id) in [
        (Message::ValveFeedback2(fb), spec::VALVE_FEEDBACK2_ID),
        (Message::PilotCommand2(cmd), spec::PILOT_COMMAND2_ID),
    ] {
        let frame = msg.encode_with_alive(9).unwrap();
        assert_eq!((frame.id(), frame.len()), (CanId::Standard(id), 8));
        assert_eq!(decode_unchecked(&frame).unwrap(), (msg, 9));
    }
    // the 23-bit positions hold the full +-25 mm beside the 3-bit cycle and state, every cycle
    // residue and state intact
    for k in 0..16u64 {
        let state = ValveState::from_raw((k % 5) as i64).unwrap();
        let edge = ValveFeedback2::new(k, state, [-0.025, 0.025]).unwrap();
        assert_eq!(edge.cycle_mod8, (k % 8) as u8);
        let frame = Message::ValveFeedback2(edge).encode_with_alive(3).unwrap();
        assert_eq!(
            decode_unchecked(&frame).unwrap(),
            (Message::ValveFeedback2(edge), 3)
        );
        assert_eq!(edge.position_raw, [-250_000, 250_000]);
    }
    let (sat, flags) = ValveFeedback2::new_saturating(13, ValveState::Active, [0.1, f64::NAN]);
    assert_eq!(flags, [true, true]);
    assert_eq!(sat.position_raw, [ValveFeedback::POSITION_RAW_MAX, 0]);
    assert_eq!(
        PilotCommand2::disabled(13),
        PilotCommand2 {
            cycle_mod8: 5,
            enable: false,
            pilot_raw: [0, 0]
        }
    );
}

#[test]
fn two_axis_values_out_of_range_are_refused_naming_the_axis() {
    assert_eq!(
        PilotCommand2::new(0, true, [1.0, -10.5]).unwrap_err(),
        EncodeError::OutOfRange(RangeError {
            message: "PilotCommand2",
            signal: "PilotVoltage1",
            raw: -1_050_000,
            min: -1_000_000,
            max: 1_000_000
        })
    );
    assert!(matches!(
        PilotCommand2::new(0, true, [f64::INFINITY, 0.0]),
        Err(EncodeError::NotRepresentable {
            signal: "PilotVoltage0",
            ..
        })
    ));
    assert!(matches!(
        ValveFeedback2::new(0, ValveState::Active, [0.0, 0.03]),
        Err(EncodeError::OutOfRange(RangeError {
            signal: "Position1",
            ..
        }))
    ));
    assert!(matches!(
        ValveFeedback2::new(0, ValveState::Active, [f64::NAN, 0.0]),
        Err(EncodeError::NotRepresentable {
            signal: "Position0",
            ..
        })
    ));
}

#[test]
fn two_axis_frames_fail_crc_counter_and_length_checks_by_name() {
    let mut enc = Encoder::new();
    let mut dec = Decoder::new();
    let fb =
        Message::ValveFeedback2(ValveFeedback2::new(7, ValveState::Active, [1e-3, 2e-3]).unwrap());
    let cmd = Message::PilotCommand2(PilotCommand2::new(7, true, [1.0, 2.0]).unwrap());
    for msg in [fb, cmd] {
        let name = msg.kind().spec().name;
        let frame = enc.encode(&msg).unwrap();
        assert_eq!(dec.decode(&frame).unwrap(), msg);
        assert_eq!(
            dec.decode(&frame),
            Err(DecodeError::RepeatedCounter {
                message: name,
                counter: 0
            })
        );
        let _lost = enc.encode(&msg).unwrap();
        let next = enc.encode(&msg).unwrap();
        assert!(matches!(
            dec.decode(&next),
            Err(DecodeError::SkippedCounter { message, lost: 1, value, .. })
                if message == name && value == msg
        ));
        // every single-bit flip of the second spool's bytes is caught by the CRC
        for bit in 40..64 {
            let mut data = next.data().to_vec();
            data[bit / 8] ^= 1 << (bit % 8);
            let flipped = CanFrame::new_data(next.id(), &data).unwrap();
            assert!(
                matches!(decode_unchecked(&flipped), Err(DecodeError::BadCrc { message, .. }) if message == name),
                "{name} bit {bit}"
            );
        }
        for len in [6, 7] {
            let short = CanFrame::new_data(next.id(), &next.data()[..len]).unwrap();
            assert_eq!(
                decode_unchecked(&short),
                Err(DecodeError::WrongDlc {
                    message: name,
                    expected: 8,
                    got: len as u8
                })
            );
        }
    }
    // a 2-axis frame moved onto its 1-axis neighbour's identifier (and back) fails
    let f = fb.encode_with_alive(0).unwrap();
    let moved = CanFrame::new_data(CanId::Standard(spec::VALVE_PRESSURES_ID), f.data()).unwrap();
    assert!(matches!(
        decode_unchecked(&moved),
        Err(DecodeError::BadCrc { .. })
    ));
    let one_axis = sample_messages()[3].encode_with_alive(0).unwrap();
    let moved =
        CanFrame::new_data(CanId::Standard(spec::PILOT_COMMAND2_ID), one_axis.data()).unwrap();
    assert_eq!(
        decode_unchecked(&moved),
        Err(DecodeError::WrongDlc {
            message: "PilotCommand2",
            expected: 8,
            got: 6
        })
    );
}

#[test]
fn the_three_bit_cycle_unwraps_within_minus_four_to_plus_three() {
    for reference in [0u64, 3, 7, 8, 255, 256, 70_000, (1 << 32) + 5] {
        for d in -4i64..=3 {
            let c = reference.wrapping_add_signed(d);
            assert_eq!(
                unwrap_cycle64_mod8(reference, (c % 8) as u8),
                c,
                "{reference} {d}"
            );
        }
        // four cycles ahead reads as four behind: the 3 bits' limit
        let ahead = reference + 4;
        assert_eq!(
            unwrap_cycle64_mod8(reference, (ahead % 8) as u8),
            reference.wrapping_sub(4)
        );
    }
}
