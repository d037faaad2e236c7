//! End-to-end protection in the manner of AUTOSAR E2E profile 1: a CRC8 SAE J1850 over the
//! message's data ID and payload in byte 0, a 4-bit alive counter in bits 8..11, a sender-side
//! counter generator and a receiver-side checker per message.
//!
//! CRC: polynomial 0x1D, init 0xFF, xor-out 0xFF (the AUTOSAR `Crc_CalculateCRC8` parameters),
//! computed over `[data_id & 0xFF, data_id >> 8, payload[1..dlc]]` like profile 1's
//! `E2E_P01_DATAID_BOTH` mode: the data ID is never sent but makes a frame that was routed to
//! the wrong identifier fail its CRC.

use thiserror::Error;

/// The CRC8 SAE J1850 algorithm (poly 0x1D, init 0xFF, xor-out 0xFF, check 0x4B).
const CRC8: crc::Crc<u8> = crc::Crc::<u8>::new(&crc::CRC_8_SAE_J1850);

/// The crate's 256-entry lookup table of [`CRC8`] (built at compile time), for the codec's
/// word-at-a-time CRC.
const CRC8_TABLE: &[u8; 256] = &CRC8.table()[0];

/// J1850 is not reflected and 8 bits wide: the register is the value before this xor-out.
const CRC8_XOROUT: u8 = crc::CRC_8_SAE_J1850.xorout;

/// Bit position of the alive counter (bits 8..11, the low nibble of byte 1).
pub const ALIVE_SHIFT: u32 = 8;

/// Alive counters wrap at 16. Profile 1 counts 0..=14 and reserves 15; this bus uses all 16
/// values because nothing here needs an "invalid" marker.
pub const ALIVE_MODULUS: u8 = 16;

/// CRC8 over the data ID and `payload[1..]` (byte 0 is the CRC itself).
pub fn crc8(data_id: u16, payload: &[u8]) -> u8 {
    let mut digest = CRC8.digest();
    digest.update(&data_id.to_le_bytes());
    if payload.len() > 1 {
        digest.update(&payload[1..]);
    }
    digest.finalize()
}

/// The CRC register after the two data-ID bytes: a per-message constant, so that
/// [`crc8_word`] only runs over the payload.
pub const fn data_id_register(data_id: u16) -> u8 {
    CRC8.checksum(&data_id.to_le_bytes()) ^ CRC8_XOROUT
}

/// [`crc8`] of a payload of `len` bytes given as one little-endian word (bytes 1..len; byte 0
/// is the CRC), starting from `register` = [`data_id_register`] of the message.
#[inline]
pub fn crc8_word(register: u8, word: u64, len: u8) -> u8 {
    let mut crc = register;
    let mut rest = word >> 8;
    for _ in 1..len {
        crc = CRC8_TABLE[usize::from(crc ^ rest as u8)];
        rest >>= 8;
    }
    crc ^ CRC8_XOROUT
}

/// Writes the alive counter into bits 8..11 and the CRC into byte 0 of `payload`.
///
/// `payload` must have at least 2 bytes; the codec only calls it with its fixed DLCs.
pub fn protect(data_id: u16, alive: u8, payload: &mut [u8]) {
    payload[1] = (payload[1] & 0xF0) | (alive & 0x0F);
    payload[0] = crc8(data_id, payload);
}

/// The alive counter of a protected payload.
pub fn alive_of(payload: &[u8]) -> u8 {
    payload.get(1).map_or(0, |b| b & 0x0F)
}

/// Sender side: the next alive counter of one message.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AliveCounter {
    next: u8,
}

impl AliveCounter {
    /// A generator starting at `first` (taken mod 16).
    pub fn starting_at(first: u8) -> Self {
        Self {
            next: first % ALIVE_MODULUS,
        }
    }

    /// The counter for the next frame; advances.
    pub fn next_value(&mut self) -> u8 {
        let value = self.next;
        self.next = (self.next + 1) % ALIVE_MODULUS;
        value
    }
}

/// Why a received counter was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CounterError {
    /// The same counter as the last accepted frame: a repeated (stale) frame.
    #[error("repeated alive counter {counter}")]
    Repeated {
        /// The counter received (equal to the last accepted one).
        counter: u8,
    },
    /// One or more frames were lost between the last accepted frame and this one.
    #[error("alive counter skipped: expected {expected}, got {got} ({lost} frame(s) lost)")]
    Skipped {
        /// The counter that should have come.
        expected: u8,
        /// The counter that came.
        got: u8,
        /// How many frames are missing.
        lost: u8,
    },
}

/// Receiver side: the alive-counter state of one message ID.
///
/// The first frame is accepted whatever its counter. A skipped counter is reported and then
/// taken as the new reference, so one loss costs one error, not all following frames; a
/// repeated counter leaves the reference unchanged. A frame with a bad CRC never reaches it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct E2eChecker {
    last: Option<u8>,
}

impl E2eChecker {
    /// A checker that has seen no frame.
    pub const fn new() -> Self {
        Self { last: None }
    }

    /// Checks a counter and updates the state.
    pub fn check(&mut self, counter: u8) -> Result<(), CounterError> {
        let counter = counter % ALIVE_MODULUS;
        let Some(last) = self.last else {
            self.last = Some(counter);
            return Ok(());
        };
        let delta = (counter + ALIVE_MODULUS - last) % ALIVE_MODULUS;
        match delta {
            0 => Err(CounterError::Repeated { counter }),
            1 => {
                self.last = Some(counter);
                Ok(())
            }
            _ => {
                self.last = Some(counter);
                Err(CounterError::Skipped {
                    expected: (last + 1) % ALIVE_MODULUS,
                    got: counter,
                    lost: delta - 1,
                })
            }
        }
    }

    /// Forgets the reference (e.g. after a bus-off or a restart of the peer).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// The last accepted counter.
    pub fn last(&self) -> Option<u8> {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bitwise CRC8 SAE J1850, written from the definition, to check the table-driven crate.
    fn reference_crc8(bytes: &[u8]) -> u8 {
        let mut crc = 0xFFu8;
        for &b in bytes {
            crc ^= b;
            for _ in 0..8 {
                crc = if crc & 0x80 != 0 {
                    (crc << 1) ^ 0x1D
                } else {
                    crc << 1
                };
            }
        }
        crc ^ 0xFF
    }

    #[test]
    fn crc_matches_the_j1850_definition_and_check_value() {
        assert_eq!(CRC8.checksum(b"123456789"), 0x4B);
        assert_eq!(reference_crc8(b"123456789"), 0x4B);
        let payload = [0u8, 0x31, 0x05, 0xC7, 0xCF, 0xFF];
        let mut expected_input = vec![0x01, 0x5B];
        expected_input.extend_from_slice(&payload[1..]);
        assert_eq!(crc8(0x5B01, &payload), reference_crc8(&expected_input));
    }

    #[test]
    fn word_crc_equals_the_slice_crc() {
        // Payloads from a fixed xorshift sequence, every length and data ID of the bus.
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for _ in 0..2000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let bytes = x.to_le_bytes();
            for len in 0..=8u8 {
                for data_id in [0x5B01u16, 0x5B02, 0x5B03, 0x5B04, 0x5B05, 0, 0xFFFF] {
                    let slice = &bytes[..usize::from(len)];
                    assert_eq!(
                        crc8_word(data_id_register(data_id), x, len),
                        crc8(data_id, slice),
                        "len {len} data id {data_id:#x}"
                    );
                }
            }
        }
    }

    #[test]
    fn crc_depends_on_the_data_id() {
        let mut a = [0u8, 0, 1, 2, 3, 4];
        protect(0x5B01, 3, &mut a);
        assert_eq!(crc8(0x5B01, &a), a[0]);
        assert_ne!(crc8(0x5B02, &a), a[0]);
        assert_eq!(alive_of(&a), 3);
    }

    #[test]
    fn checker_accepts_sequence_and_wraps() {
        let mut gen = AliveCounter::starting_at(14);
        let mut chk = E2eChecker::new();
        for _ in 0..40 {
            chk.check(gen.next_value()).unwrap();
        }
    }

    #[test]
    fn checker_reports_repeat_and_skip_with_numbers() {
        let mut chk = E2eChecker::new();
        chk.check(5).unwrap();
        assert_eq!(chk.check(5), Err(CounterError::Repeated { counter: 5 }));
        chk.check(6).unwrap();
        assert_eq!(
            chk.check(9),
            Err(CounterError::Skipped {
                expected: 7,
                got: 9,
                lost: 2
            })
        );
        // The skip re-synchronised the reference.
        chk.check(10).unwrap();
        assert_eq!(
            chk.check(1),
            Err(CounterError::Skipped {
                expected: 11,
                got: 1,
                lost: 6
            })
        );
        chk.reset();
        chk.check(1).unwrap();
    }
}
