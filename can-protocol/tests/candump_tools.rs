//! Our candump logs as other tools read them: socketcan 4's `dump::Reader`, can-utils'
//! `log2long` (the `parse_canframe()` of candump/canplayer), and python cantools' `logreader`
//! decoding them with `spoolbench.dbc`.

mod support;

use can_protocol::candump::{Direction, Interface, Precision, Reader, Record, Writer};
use can_protocol::codec::{
    ConfigResult, CycleConfig, CycleConfigAck, Encoder, FaultCode, Message, PilotCommand,
    PilotCommand2, Sync, ValveFeedback, ValveFeedback2, ValvePressures, ValveState, ValveStatus,
};
use can_protocol::frame::{CanFrame, CanId};
use std::path::PathBuf;
use std::process::Command;

fn tmp_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("spoolbench-can-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A varied log: every frame kind, both id widths, directions.
fn mixed_records() -> Vec<Record> {
    let iface = Interface::new("vcan0").unwrap();
    let frames = [
        CanFrame::new_data(CanId::Standard(0x123), &[0xDE, 0xAD, 0xBE, 0xEF]).unwrap(),
        CanFrame::new_data(CanId::Standard(0x000), &[]).unwrap(),
        CanFrame::new_data(CanId::Extended(0x1FFF_FFFF), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
        CanFrame::new_data(CanId::Extended(0x7), &[0xAA]).unwrap(),
        CanFrame::new_remote(CanId::Standard(0x104), 0).unwrap(),
        CanFrame::new_remote(CanId::Standard(0x110), 4).unwrap(),
        CanFrame::new_remote(CanId::Extended(0x80080), 8).unwrap(),
        CanFrame::new_fd(CanId::Standard(0x120), &[0x11; 12], true, false).unwrap(),
        CanFrame::new_fd(
            CanId::Extended(0x1234_5678),
            &(0..64).collect::<Vec<u8>>(),
            false,
            true,
        )
        .unwrap(),
        CanFrame::new_error(0x0004, [0, 0x0C, 0, 0, 0, 0, 0, 0]),
    ];
    frames
        .iter()
        .enumerate()
        .map(|(i, f)| Record {
            timestamp_ns: 1_700_000_000_000_000_000 + i as u64 * 1_234_000,
            interface: iface,
            frame: *f,
            direction: match i % 3 {
                0 => None,
                1 => Some(Direction::Rx),
                _ => Some(Direction::Tx),
            },
        })
        .collect()
}

fn write_log(name: &str, records: &[Record], precision: Precision) -> PathBuf {
    let path = tmp_path(name);
    let mut w = Writer::new(std::fs::File::create(&path).unwrap(), precision);
    for r in records {
        w.write(r).unwrap();
    }
    w.into_inner().unwrap();
    path
}

#[test]
fn logs_round_trip_at_both_precisions() {
    let records = mixed_records();
    for precision in [Precision::Micros, Precision::Nanos] {
        let path = write_log(&format!("rt-{precision:?}.log"), &records, precision);
        let file = std::io::BufReader::new(std::fs::File::open(&path).unwrap());
        let back: Vec<Record> = Reader::new(file).map(Result::unwrap).collect();
        assert_eq!(back, records, "{precision:?}");
    }
}

#[test]
fn socketcan_dump_reader_agrees_on_micro_logs() {
    let records = mixed_records();
    let path = write_log("socketcan.log", &records, Precision::Micros);
    let mut theirs = socketcan::dump::Reader::from_file(&path).unwrap();
    for ours in &records {
        let rec = theirs.next_record().unwrap().expect("a record");
        assert_eq!(rec.t_us * 1_000, ours.timestamp_ns);
        assert_eq!(rec.device, ours.interface.as_str());
        assert_eq!(CanFrame::try_from(&rec.frame).unwrap(), ours.frame);
        assert_eq!(rec.direction.is_some(), ours.direction.is_some());
    }
    assert!(theirs.next_record().unwrap().is_none());
}

/// One line of `log2long` output: `(ts)  iface  ID  [len]  data-or-"remote request" ...`.
fn log2long_fields(line: &str) -> (String, String, String, String) {
    let mut it = line.split_whitespace();
    let ts = it.next().unwrap().to_owned();
    let _iface = it.next().unwrap();
    let id = it.next().unwrap().to_owned();
    let len = it.next().unwrap().trim_matches(['[', ']']).to_owned();
    let rest: Vec<&str> = it.collect();
    (ts, id, len, rest.join(" "))
}

#[test]
fn can_utils_parse_our_logs() {
    if Command::new("log2long").arg("-h").output().is_err() {
        println!("skipped: can-utils (log2long) not installed; apt-get install can-utils");
        return;
    }
    let records = mixed_records();
    // can-utils 2020.11 reads 6-digit fractions only; that is what candump -l writes.
    let path = write_log("canutils.log", &records, Precision::Micros);
    let out = Command::new("log2long")
        .stdin(std::fs::File::open(&path).unwrap())
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), records.len(), "{text}");
    for (line, r) in lines.iter().zip(&records) {
        let (ts, id, len, rest) = log2long_fields(line);
        let secs = r.timestamp_ns / 1_000_000_000;
        let us = r.timestamp_ns % 1_000_000_000 / 1_000;
        assert_eq!(ts, format!("({secs}.{us:06})"));
        let f = &r.frame;
        let want_id = if f.is_error() {
            format!("{:08X}", f.linux_id())
        } else if f.id().is_extended() {
            format!("{:08X}", f.id().raw())
        } else {
            format!("{:03X}", f.id().raw())
        };
        assert_eq!(id, want_id, "{line}");
        let want_len = if f.is_fd() {
            format!("{:02}", f.len())
        } else {
            f.len().to_string()
        };
        assert_eq!(len, want_len, "{line}");
        if f.is_remote() {
            assert!(rest.starts_with("remote request"), "{line}");
        } else {
            let hex: Vec<String> = f.data().iter().map(|b| format!("{b:02X}")).collect();
            assert!(rest.starts_with(&hex.join(" ")), "{line}");
        }
        if f.is_error() {
            assert!(rest.contains("ERRORFRAME"), "{line}");
        }
    }
}

#[test]
fn cantools_decodes_our_logs_with_the_dbc() {
    let mut enc = Encoder::new();
    let iface = Interface::new("can0").unwrap();
    let mut messages = vec![
        Message::CycleConfig(CycleConfig {
            sequence: 1,
            rate_mhz: 1_234_567,
        }),
        Message::CycleConfigAck(CycleConfigAck {
            sequence: 1,
            result: ConfigResult::FixedRate,
            rate_mhz: 1_000_000,
        }),
    ];
    for k in 0..30u32 {
        messages.push(Message::Sync(Sync {
            cycle: 4_000_000_000 + k,
        }));
        messages.push(Message::ValveFeedback(
            ValveFeedback::new(k, ValveState::Active, -0.02 + 0.0013 * f64::from(k)).unwrap(),
        ));
        messages.push(Message::ValvePressures(
            ValvePressures::new(k, 5e6 + 1e3 * f64::from(k), -3e6, 20.0 + f64::from(k)).unwrap(),
        ));
        messages.push(Message::PilotCommand(
            PilotCommand::new(k, k % 2 == 0, -9.999 + 0.65 * f64::from(k)).unwrap(),
        ));
    }
    // a 2-axis run's feedback and command: both spools, over the whole range
    for k in 0..30u32 {
        let x = f64::from(k);
        messages.push(Message::ValveFeedback2(
            ValveFeedback2::new(
                u64::from(k),
                ValveState::Hold,
                [-0.025 + 0.0017 * x, 0.025 - 0.0013 * x],
            )
            .unwrap(),
        ));
        messages.push(Message::PilotCommand2(
            PilotCommand2::new(u64::from(k), k % 3 != 0, [10.0 - 0.68 * x, -10.0 + 0.5 * x])
                .unwrap(),
        ));
    }
    messages.push(Message::ValveStatus(ValveStatus {
        state: ValveState::Fault,
        fault: FaultCode::CommandWatchdog,
        cycle_low: 29,
    }));
    let records: Vec<Record> = messages
        .iter()
        .enumerate()
        .map(|(i, m)| Record {
            timestamp_ns: 1_765_000_000_000_000_000 + i as u64 * 250_000,
            interface: iface,
            frame: enc.encode(m).unwrap(),
            direction: None,
        })
        .collect();
    let log = write_log("cantools.log", &records, Precision::Micros);
    let dbc = tmp_path("spoolbench.dbc");
    std::fs::write(&dbc, can_protocol::spec::DBC).unwrap();

    let script = r#"
import sys, cantools, cantools.logreader
db = cantools.database.load_file(sys.argv[1])
with open(sys.argv[2]) as f:
    for frame in cantools.logreader.Parser(f):
        msg = db.get_message_by_frame_id(frame.frame_id)
        values = msg.decode(frame.data, decode_choices=False, scaling=True)
        print(msg.name + " " + " ".join(f"{k}={float(v)!r}" for k, v in sorted(values.items())))
"#;
    let out = Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(&dbc)
        .arg(&log)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "python cantools failed (pip install cantools): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), messages.len(), "{text}");
    for ((line, msg), rec) in lines.iter().zip(&messages).zip(&records) {
        let mut words = line.split(' ');
        let name = words.next().unwrap();
        assert_eq!(name, msg.kind().spec().name);
        let (_, alive) = can_protocol::decode_unchecked(&rec.frame).unwrap();
        for kv in words {
            let (key, value) = kv.split_once('=').unwrap();
            let value: f64 = value.parse().unwrap();
            let ours = match (msg, key) {
                (_, "CRC") => f64::from(rec.frame.data()[0]),
                (_, "AliveCounter") => f64::from(alive),
                _ => support::typed_value(msg, key)
                    .unwrap_or_else(|| panic!("unexpected signal {key} in {line}")),
            };
            // Both sides compute raw * factor + offset in f64; allow for Python's order of ops.
            let tol = 1e-12 * value.abs().max(1.0);
            assert!(
                (ours - value).abs() <= tol,
                "{line}: {key} ours {ours} cantools {value}"
            );
        }
    }
}
