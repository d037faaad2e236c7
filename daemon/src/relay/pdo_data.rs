//! What a CiA 301 link and its profile trade per cycle, allocation-free: a TPDO's data as
//! received, and the check of the pilot voltages an RPDO is to carry.

use can_protocol::EncodeError;

use super::profile::{Axes, Refusal};

/// A TPDO's data as received (at most 8 bytes, on the stack: every cycle has one per node).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoData {
    len: u8,
    data: [u8; 8],
}

impl PdoData {
    pub(super) fn of(bytes: &[u8]) -> Self {
        let mut data = [0u8; 8];
        let len = bytes.len().min(8);
        data[..len].copy_from_slice(&bytes[..len]);
        Self {
            len: len as u8,
            data,
        }
    }

    pub fn as_slice(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

/// Each of the device's `axes` pilot voltages its RPDO1s carry, refused (NaN included) beyond
/// `limit_v`, naming `signal`: a command with another number of axes, or any axis beyond the
/// limit, is refused whole (the check both CiA profiles make before they encode).
pub(super) fn rpdo1_pilots_v(
    pilot_v: &Axes<f64>,
    axes: usize,
    limit_v: f64,
    signal: &'static str,
) -> Result<Axes<f64>, Refusal> {
    Refusal::unless_axes(pilot_v, axes)?;
    // NaN fails the comparison too
    if let Some(&v) = pilot_v
        .as_slice()
        .iter()
        .find(|v| v.is_nan() || v.abs() > limit_v)
    {
        return Err(Refusal::Encode(EncodeError::NotRepresentable {
            message: "RPDO1",
            signal,
            value: v,
        }));
    }
    Ok(*pilot_v)
}
