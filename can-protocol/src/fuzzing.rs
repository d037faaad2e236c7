//! Entry points of the cargo-fuzz targets in `fuzz/`, kept in the library so the
//! ordinary test suite runs them on seed inputs and they cannot rot on the stable toolchain.
//! Each asserts the properties that must hold for any input; a panic is a finding.

use crate::candump;
use crate::codec::{decode_unchecked, Decoder};
use crate::frame::{CanFrame, FD_MAX_LEN};
use crate::transport::cannelloni::DatagramReader;

/// Splits `data` into frames (`[can_id u32 LE, len, flags, payload...]`) and feeds them to one
/// stateful [`Decoder`]. Whatever decodes must re-encode to a frame that decodes the same.
pub fn decode_frames(data: &[u8]) {
    let mut decoder = Decoder::new();
    let mut rest = data;
    while rest.len() >= 6 {
        let can_id = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3]]);
        let len = usize::from(rest[4]) % (FD_MAX_LEN + 1);
        let flags = rest[5];
        rest = &rest[6..];
        let take = len.min(rest.len());
        let (payload, tail) = rest.split_at(take);
        rest = tail;
        // Flag bit 7 selects FD; the low bits are the FD flags.
        let fd = (flags & 0x80 != 0).then_some(flags & 0x03);
        let Ok(frame) = CanFrame::from_linux(can_id, payload, payload.len() as u8, fd) else {
            continue;
        };
        let _ = decoder.decode(&frame);
        if let Ok((msg, alive)) = decode_unchecked(&frame) {
            let again = msg
                .encode_with_alive(alive)
                .expect("a decoded message re-encodes");
            assert_eq!(decode_unchecked(&again), Ok((msg, alive)));
        }
    }
}

/// Parses every line of `data` (if UTF-8) as a candump record; a parsed record must print
/// (9 digits) to a line that parses to the same record.
pub fn candump_lines(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    for line in text.lines() {
        if let Ok(record) = candump::parse_line(line) {
            let printed = record.text(candump::Precision::Nanos).to_string();
            assert_eq!(
                candump::parse_line(&printed),
                Ok(record),
                "{line:?} -> {printed:?}"
            );
        }
    }
}

/// Parses `data` as a cannelloni datagram; every frame read must re-encode to the same bytes.
pub fn cannelloni_datagram(data: &[u8]) {
    let Ok(reader) = DatagramReader::new(data) else {
        return;
    };
    for frame in reader.flatten() {
        let mut buf = [0u8; crate::transport::cannelloni::MAX_FRAME_LEN];
        let n = crate::transport::cannelloni::encode_frame(&frame, &mut buf);
        let mut again = vec![2, 0, 0, 0, 1];
        again.extend_from_slice(&buf[..n]);
        let back: Vec<_> = DatagramReader::new(&again).expect("header").collect();
        assert_eq!(back, vec![Ok(frame)]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{Message, Sync};

    #[test]
    fn seeds_run_clean() {
        let sync = Message::Sync(Sync { cycle: 7 })
            .encode_with_alive(3)
            .unwrap();
        let mut seed = Vec::new();
        seed.extend_from_slice(&sync.linux_id().to_le_bytes());
        seed.push(sync.len() as u8);
        seed.push(0);
        seed.extend_from_slice(sync.data());
        decode_frames(&seed);
        decode_frames(&[0xFF; 64]);
        candump_lines(b"(1.000000) can0 080#0102030405\n(1.5) x y\n(2.123456789) c 1##3\n");
        candump_lines(&[0xC3, 0x28]);
        cannelloni_datagram(&[2, 0, 1, 0, 2, 0, 0, 0, 0x80, 1, 0xAA, 0x40, 0, 0, 1, 8]);
        cannelloni_datagram(&[]);
    }

    /// The committed seeds of `fuzz/seeds/decode_frame/` run clean, and among them is a valid
    /// frame of every message of the bus (a new message gets its seeds).
    #[test]
    fn committed_decode_seeds_cover_every_message() {
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/seeds/decode_frame");
        let mut seen = [false; crate::codec::MessageKind::COUNT];
        for entry in std::fs::read_dir(&dir).unwrap() {
            let data = std::fs::read(entry.unwrap().path()).unwrap();
            decode_frames(&data);
            // split as decode_frames does
            let mut rest = &data[..];
            while rest.len() >= 6 {
                let can_id = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3]]);
                let len = usize::from(rest[4]) % (FD_MAX_LEN + 1);
                let fd = (rest[5] & 0x80 != 0).then_some(rest[5] & 0x03);
                let (payload, tail) = rest[6..].split_at(len.min(rest.len() - 6));
                rest = tail;
                if let Ok(frame) = CanFrame::from_linux(can_id, payload, payload.len() as u8, fd) {
                    if let Ok((msg, _)) = decode_unchecked(&frame) {
                        seen[msg.kind() as usize] = true;
                    }
                }
            }
        }
        for kind in crate::codec::MessageKind::ALL {
            assert!(
                seen[kind as usize],
                "no valid {kind:?} frame among the seeds"
            );
        }
    }
}
