//! candump parsing and writing: every line form, round trips, errors by name with their line.

use super::*;

fn rec(line: &str) -> Record {
    parse_line(line).unwrap_or_else(|e| panic!("{line}: {e}"))
}

#[test]
fn canonical_lines_round_trip_exactly() {
    for line in [
        "(1700000000.123456) can0 123#DEADBEEF",
        "(1700000000.123456789) vcan0 7FF#",
        "(0.000001) can1 1FFFFFFF#0102030405060708",
        "(1469439874.299591) can0 00080080#R",
        "(1735279048.349278) can1 110#R4",
        "(1735270588.936508) can0 120##10011223344556677",
        "(1735270606.171980) can0 122##300112233445566778899AABBCC000000",
        "(1785099856.242430) can1 20000004#000C000000000000",
        "(1788557985.239414) vcan0 456#R T",
        "(1788557985.244919) vcan0 1F334455##2112233445566778899AABBCC R",
    ] {
        let r = rec(line);
        let digits = line.find(')').unwrap() - line.find('.').unwrap() - 1;
        let precision = if digits == 9 {
            Precision::Nanos
        } else {
            Precision::Micros
        };
        assert_eq!(r.text(precision).to_string(), line);
    }
}

#[test]
fn fields_are_decoded() {
    let r = rec("(1700000000.123456789) can0 00000123#0A0b R\n");
    assert_eq!(r.timestamp_ns, 1_700_000_000_123_456_789);
    assert_eq!(r.interface.as_str(), "can0");
    assert_eq!(r.frame.id(), CanId::Extended(0x123));
    assert_eq!(r.frame.data(), &[0x0A, 0x0B]);
    assert_eq!(r.direction, Some(Direction::Rx));
    let us = rec("(12.000007) x 001#");
    assert_eq!(us.timestamp_ns, 12_000_007_000);
    let fd = rec("(1.000000) can0 120##3AA");
    assert_eq!(
        fd.frame.kind(),
        FrameKind::Fd {
            brs: true,
            esi: true
        }
    );
    let err = rec("(1.000000) can0 20000040#0000000000000000");
    assert!(err.frame.is_error());
    assert_eq!(err.frame.id().raw(), 0x40);
    // The FDF bit (0x4) that newer kernels report is accepted and not kept.
    assert_eq!(rec("(1.000000) c 120##5").frame.fd_flags(), CANFD_BRS);
}

#[test]
fn micro_precision_truncates() {
    let r = rec("(5.123456789) can0 123#");
    assert_eq!(
        r.text(Precision::Micros).to_string(),
        "(5.123456) can0 123#"
    );
}

#[test]
fn bad_lines_name_the_problem() {
    use CandumpError as E;
    let e = |l: &str| parse_line(l).unwrap_err();
    assert_eq!(e(""), E::MissingField { field: "timestamp" });
    assert_eq!(e("(1.000000) can0"), E::MissingField { field: "frame" });
    assert!(matches!(e("(1.0000) can0 123#"), E::Timestamp { .. }));
    assert!(matches!(e("1.000000 can0 123#"), E::Timestamp { .. }));
    assert!(matches!(
        e("(99999999999999999999.000000) c 123#"),
        E::Timestamp { .. }
    ));
    assert!(matches!(e("(1.000000) can0 800#"), E::Id { digits: 3, .. }));
    assert!(matches!(e("(1.000000) can0 12#"), E::Id { digits: 2, .. }));
    assert!(matches!(e("(1.000000) can0 12G#"), E::Id { .. }));
    assert!(matches!(e("(1.000000) can0 40000000#"), E::Id { .. }));
    assert!(matches!(e("(1.000000) can0 123#ABC"), E::Data { .. }));
    assert!(matches!(
        e("(1.000000) can0 123#0102030405060708_9"),
        E::Data { .. }
    ));
    assert!(matches!(
        e("(1.000000) can0 123#XY"),
        E::Data { offset: 0, .. }
    ));
    assert!(matches!(
        e("(1.000000) can0 123#010203040506070809"),
        E::Frame(_)
    ));
    assert!(matches!(
        e("(1.000000) can0 123##0010203040506070809"),
        E::Frame(_)
    ));
    assert!(matches!(e("(1.000000) can0 123#R9"), E::Frame(_)));
    assert!(matches!(e("(1.000000) can0 123"), E::NoHash));
    assert_eq!(e("(1.000000) can0 123# X"), E::Direction);
    assert!(matches!(
        e("(1.000000) can0 123# R extra"),
        E::TooManyFields { column: 23 }
    ));
    assert!(matches!(
        e("(1.000000) averyverylongname0 123#"),
        E::Interface { len: 18 }
    ));
}

#[test]
fn reader_reports_line_numbers_and_writer_round_trips() {
    let text = "(1.000000) can0 123#01\n\n(2.000000) can0 bogus\n";
    let mut reader = Reader::new(text.as_bytes());
    assert_eq!(reader.next_record().unwrap().unwrap().frame.data(), &[1]);
    match reader.next_record() {
        Err(LogError::Parse { line: 3, .. }) => {}
        other => panic!("{other:?}"),
    }

    let records: Vec<Record> = [
        "(1.000001) can0 080#000102030405",
        "(1.000002) can0 181#R6",
        "(1.000003) vcan0 1ABCDEF0##0",
    ]
    .iter()
    .map(|l| rec(l))
    .collect();
    let mut w = Writer::new(Vec::new(), Precision::Micros);
    for r in &records {
        w.write(r).unwrap();
    }
    let bytes = w.into_inner().unwrap();
    let back: Vec<Record> = Reader::new(&bytes[..]).map(Result::unwrap).collect();
    assert_eq!(back, records);
}
