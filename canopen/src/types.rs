//! CiA 301 data types (with their standard numbers), access types, and typed values with their
//! little-endian wire encoding.

use std::fmt;

/// A CiA 301 static data type, numbered as in CiA 301 §7.4.7.1 (table "object dictionary data
/// types"); the same numbers are in python-canopen `canopen/objectdictionary/datatypes.py`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[allow(missing_docs)]
pub enum DataType {
    Boolean,
    Integer8,
    Integer16,
    Integer24,
    Integer32,
    Integer40,
    Integer48,
    Integer56,
    Integer64,
    Unsigned8,
    Unsigned16,
    Unsigned24,
    Unsigned32,
    Unsigned40,
    Unsigned48,
    Unsigned56,
    Unsigned64,
    Real32,
    Real64,
    VisibleString,
    OctetString,
    UnicodeString,
    TimeOfDay,
    TimeDifference,
    Domain,
}

const TYPES: [(u16, DataType, &str); 25] = [
    (0x0001, DataType::Boolean, "BOOLEAN"),
    (0x0002, DataType::Integer8, "INTEGER8"),
    (0x0003, DataType::Integer16, "INTEGER16"),
    (0x0004, DataType::Integer32, "INTEGER32"),
    (0x0005, DataType::Unsigned8, "UNSIGNED8"),
    (0x0006, DataType::Unsigned16, "UNSIGNED16"),
    (0x0007, DataType::Unsigned32, "UNSIGNED32"),
    (0x0008, DataType::Real32, "REAL32"),
    (0x0009, DataType::VisibleString, "VISIBLE_STRING"),
    (0x000A, DataType::OctetString, "OCTET_STRING"),
    (0x000B, DataType::UnicodeString, "UNICODE_STRING"),
    (0x000C, DataType::TimeOfDay, "TIME_OF_DAY"),
    (0x000D, DataType::TimeDifference, "TIME_DIFFERENCE"),
    (0x000F, DataType::Domain, "DOMAIN"),
    (0x0010, DataType::Integer24, "INTEGER24"),
    (0x0011, DataType::Real64, "REAL64"),
    (0x0012, DataType::Integer40, "INTEGER40"),
    (0x0013, DataType::Integer48, "INTEGER48"),
    (0x0014, DataType::Integer56, "INTEGER56"),
    (0x0015, DataType::Integer64, "INTEGER64"),
    (0x0016, DataType::Unsigned24, "UNSIGNED24"),
    (0x0018, DataType::Unsigned40, "UNSIGNED40"),
    (0x0019, DataType::Unsigned48, "UNSIGNED48"),
    (0x001A, DataType::Unsigned56, "UNSIGNED56"),
    (0x001B, DataType::Unsigned64, "UNSIGNED64"),
];

impl DataType {
    /// The type with CiA 301 number `code`, if it is a static basic type.
    pub fn from_code(code: u16) -> Option<Self> {
        TYPES.iter().find(|t| t.0 == code).map(|t| t.1)
    }

    /// The CiA 301 number (the value of `DataType=` in an EDS).
    pub fn code(self) -> u16 {
        TYPES.iter().find(|t| t.1 == self).map_or(0, |t| t.0)
    }

    /// The CiA 301 name, e.g. `INTEGER16`.
    pub fn name(self) -> &'static str {
        TYPES.iter().find(|t| t.1 == self).map_or("?", |t| t.2)
    }

    /// Size on the wire in bytes; `None` for the variable-length types (strings, DOMAIN).
    pub fn size_bytes(self) -> Option<usize> {
        use DataType::*;
        Some(match self {
            Boolean | Integer8 | Unsigned8 => 1,
            Integer16 | Unsigned16 => 2,
            Integer24 | Unsigned24 => 3,
            Integer32 | Unsigned32 | Real32 => 4,
            Integer40 | Unsigned40 => 5,
            Integer48 | Unsigned48 | TimeOfDay | TimeDifference => 6,
            Integer56 | Unsigned56 => 7,
            Integer64 | Unsigned64 | Real64 => 8,
            VisibleString | OctetString | UnicodeString | Domain => return None,
        })
    }

    /// Bit length as a PDO mapping entry states it (BOOLEAN maps as 1 bit, CiA 301 §7.4.7.1).
    pub fn bit_len(self) -> Option<u32> {
        match self {
            DataType::Boolean => Some(1),
            t => t.size_bytes().map(|n| 8 * n as u32),
        }
    }

    /// A signed integer type (INTEGER8..INTEGER64).
    pub fn signed(self) -> bool {
        use DataType::*;
        matches!(
            self,
            Integer8
                | Integer16
                | Integer24
                | Integer32
                | Integer40
                | Integer48
                | Integer56
                | Integer64
        )
    }

    fn unsigned(self) -> bool {
        use DataType::*;
        matches!(
            self,
            Unsigned8
                | Unsigned16
                | Unsigned24
                | Unsigned32
                | Unsigned40
                | Unsigned48
                | Unsigned56
                | Unsigned64
        )
    }
}

impl fmt::Display for DataType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Access type of an object as CiA 306 §4.6.3 lists it for `AccessType=`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AccessType {
    /// Read only (the device may change it).
    Ro,
    /// Write only.
    Wo,
    /// Read and write.
    Rw,
    /// Read and write, mappable into TPDOs (a process input).
    Rwr,
    /// Read and write, mappable into RPDOs (a process output).
    Rww,
    /// Read only, never changes.
    Const,
}

impl AccessType {
    /// Parses the EDS spelling (case-insensitive).
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s.trim().to_ascii_lowercase().as_str() {
            "ro" => Self::Ro,
            "wo" => Self::Wo,
            "rw" => Self::Rw,
            "rwr" => Self::Rwr,
            "rww" => Self::Rww,
            "const" => Self::Const,
            _ => return None,
        })
    }

    /// The EDS spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Ro => "ro",
            Self::Wo => "wo",
            Self::Rw => "rw",
            Self::Rwr => "rwr",
            Self::Rww => "rww",
            Self::Const => "const",
        }
    }

    /// An SDO upload is allowed.
    pub fn readable(self) -> bool {
        !matches!(self, Self::Wo)
    }

    /// An SDO download is allowed.
    pub fn writable(self) -> bool {
        matches!(self, Self::Wo | Self::Rw | Self::Rwr | Self::Rww)
    }

    /// May be carried by a TPDO (the device sends it): the device's value is read.
    pub fn tpdo_ok(self) -> bool {
        matches!(self, Self::Ro | Self::Const | Self::Rw | Self::Rwr)
    }

    /// May be carried by an RPDO (the device receives it): the device's value is written.
    pub fn rpdo_ok(self) -> bool {
        matches!(self, Self::Wo | Self::Rw | Self::Rww)
    }
}

impl fmt::Display for AccessType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A value of an object. Integers of every width share `Int`/`Uint`; the data type fixes the
/// width on the wire.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// BOOLEAN.
    Bool(bool),
    /// INTEGER8..INTEGER64.
    Int(i64),
    /// UNSIGNED8..UNSIGNED64, TIME_OF_DAY and TIME_DIFFERENCE (raw 48 bits).
    Uint(u64),
    /// REAL32.
    F32(f32),
    /// REAL64.
    F64(f64),
    /// VISIBLE_STRING (UTF-8 here; ASCII on the wire for conforming devices).
    Text(String),
    /// OCTET_STRING, UNICODE_STRING, DOMAIN.
    Bytes(Vec<u8>),
}

/// A value that does not fit its data type.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ValueError {
    /// The value's kind is not the data type's (e.g. text for an INTEGER16).
    #[error("a {value} value does not fit data type {data_type}")]
    Kind {
        /// The type asked for.
        data_type: DataType,
        /// What the value is.
        value: &'static str,
    },
    /// The number is outside the type's range.
    #[error("{value} is outside the range of {data_type}")]
    Range {
        /// The type asked for.
        data_type: DataType,
        /// The value, printed.
        value: String,
    },
    /// The byte count on the wire is not the type's size.
    #[error("{got} bytes for a {data_type} (which has {want})")]
    Length {
        /// The type.
        data_type: DataType,
        /// Its size.
        want: usize,
        /// Bytes given.
        got: usize,
    },
}

impl Value {
    fn kind(&self) -> &'static str {
        match self {
            Value::Bool(_) => "boolean",
            Value::Int(_) => "signed integer",
            Value::Uint(_) => "unsigned integer",
            Value::F32(_) | Value::F64(_) => "real",
            Value::Text(_) => "text",
            Value::Bytes(_) => "byte string",
        }
    }

    /// The little-endian bytes of this value as `data_type` (CiA 301 §7.1.2: every numeric
    /// type is transmitted least significant byte first).
    pub fn encode(&self, data_type: DataType) -> Result<Vec<u8>, ValueError> {
        let kind_err = || ValueError::Kind {
            data_type,
            value: self.kind(),
        };
        let range_err = || ValueError::Range {
            data_type,
            value: format!("{self:?}"),
        };
        if data_type.signed() {
            let n = data_type.size_bytes().unwrap_or(8);
            let v = match *self {
                Value::Int(v) => v,
                Value::Uint(v) => i64::try_from(v).map_err(|_| range_err())?,
                _ => return Err(kind_err()),
            };
            let bits = 8 * n as u32;
            if bits < 64 {
                let (min, max) = (-(1i64 << (bits - 1)), (1i64 << (bits - 1)) - 1);
                if v < min || v > max {
                    return Err(range_err());
                }
            }
            return Ok(v.to_le_bytes()[..n].to_vec());
        }
        if data_type.unsigned()
            || matches!(data_type, DataType::TimeOfDay | DataType::TimeDifference)
        {
            let n = data_type.size_bytes().unwrap_or(8);
            let v = match *self {
                Value::Uint(v) => v,
                Value::Int(v) => u64::try_from(v).map_err(|_| range_err())?,
                _ => return Err(kind_err()),
            };
            if n < 8 && v >> (8 * n) != 0 {
                return Err(range_err());
            }
            return Ok(v.to_le_bytes()[..n].to_vec());
        }
        match (data_type, self) {
            (DataType::Boolean, Value::Bool(b)) => Ok(vec![u8::from(*b)]),
            (DataType::Boolean, Value::Uint(v @ 0..=1)) => Ok(vec![*v as u8]),
            (DataType::Real32, Value::F32(v)) => Ok(v.to_le_bytes().to_vec()),
            (DataType::Real32, Value::F64(v)) => Ok((*v as f32).to_le_bytes().to_vec()),
            (DataType::Real64, Value::F64(v)) => Ok(v.to_le_bytes().to_vec()),
            (DataType::Real64, Value::F32(v)) => Ok(f64::from(*v).to_le_bytes().to_vec()),
            (DataType::VisibleString, Value::Text(s)) => Ok(s.as_bytes().to_vec()),
            // UTF-16LE, as python-canopen (`objectdictionary/__init__.py`) encodes it
            (DataType::UnicodeString, Value::Text(s)) => {
                Ok(s.encode_utf16().flat_map(u16::to_le_bytes).collect())
            }
            (
                DataType::VisibleString
                | DataType::OctetString
                | DataType::UnicodeString
                | DataType::Domain,
                Value::Bytes(b),
            ) => Ok(b.clone()),
            _ => Err(kind_err()),
        }
    }

    /// The value that `bytes` encode as `data_type`.
    pub fn decode(data_type: DataType, bytes: &[u8]) -> Result<Value, ValueError> {
        if let Some(want) = data_type.size_bytes() {
            if bytes.len() != want {
                return Err(ValueError::Length {
                    data_type,
                    want,
                    got: bytes.len(),
                });
            }
        }
        let mut raw = [0u8; 8];
        let n = bytes.len().min(8);
        raw[..n].copy_from_slice(&bytes[..n]);
        let u = u64::from_le_bytes(raw);
        Ok(match data_type {
            DataType::Boolean => Value::Bool(bytes[0] != 0),
            t if t.signed() => {
                let shift = 64 - 8 * n as u32;
                Value::Int(((u << shift) as i64) >> shift)
            }
            t if t.unsigned() => Value::Uint(u),
            DataType::TimeOfDay | DataType::TimeDifference => Value::Uint(u),
            DataType::Real32 => Value::F32(f32::from_le_bytes([raw[0], raw[1], raw[2], raw[3]])),
            DataType::Real64 => Value::F64(f64::from_le_bytes(raw)),
            DataType::VisibleString => Value::Text(String::from_utf8_lossy(bytes).into_owned()),
            DataType::UnicodeString => {
                let units: Vec<u16> = bytes
                    .chunks_exact(2)
                    .map(|c| u16::from_le_bytes([c[0], c[1]]))
                    .collect();
                Value::Text(String::from_utf16_lossy(&units))
            }
            _ => Value::Bytes(bytes.to_vec()),
        })
    }

    /// The value as a signed number, if it is an integer or boolean.
    pub fn as_i64(&self) -> Option<i64> {
        match *self {
            Value::Int(v) => Some(v),
            Value::Uint(v) => i64::try_from(v).ok(),
            Value::Bool(b) => Some(i64::from(b)),
            _ => None,
        }
    }

    /// The value as an unsigned number, if it is a non-negative integer or boolean.
    pub fn as_u64(&self) -> Option<u64> {
        match *self {
            Value::Uint(v) => Some(v),
            Value::Int(v) => u64::try_from(v).ok(),
            Value::Bool(b) => Some(u64::from(b)),
            _ => None,
        }
    }

    /// The value as a real, for the numeric kinds.
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::F32(v) => Some(f64::from(v)),
            Value::F64(v) => Some(v),
            Value::Int(v) => Some(v as f64),
            Value::Uint(v) => Some(v as f64),
            Value::Bool(b) => Some(f64::from(u8::from(b))),
            _ => None,
        }
    }
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Bool(b) => write!(f, "{b}"),
            Value::Int(v) => write!(f, "{v}"),
            Value::Uint(v) => write!(f, "0x{v:X}"),
            Value::F32(v) => write!(f, "{v}"),
            Value::F64(v) => write!(f, "{v}"),
            Value::Text(s) => write!(f, "{s:?}"),
            Value::Bytes(b) => {
                for x in b {
                    write!(f, "{x:02X}")?;
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip() {
        for (code, t, name) in TYPES {
            assert_eq!(DataType::from_code(code), Some(t));
            assert_eq!(t.code(), code);
            assert_eq!(t.name(), name);
        }
        assert_eq!(DataType::from_code(0x000E), None);
    }

    #[test]
    fn encode_decode_widths() {
        let b = Value::Int(-2).encode(DataType::Integer24).unwrap();
        assert_eq!(b, vec![0xFE, 0xFF, 0xFF]);
        assert_eq!(
            Value::decode(DataType::Integer24, &b).unwrap(),
            Value::Int(-2)
        );
        assert!(Value::Int(32768).encode(DataType::Integer16).is_err());
        assert!(Value::Uint(256).encode(DataType::Unsigned8).is_err());
        assert!(Value::Int(-1).encode(DataType::Unsigned32).is_err());
        assert!(Value::Text("x".into()).encode(DataType::Unsigned8).is_err());
        assert!(Value::decode(DataType::Unsigned16, &[1]).is_err());
        assert_eq!(
            Value::decode(DataType::Unsigned32, &[0x92, 0x01, 0x98, 0x01]).unwrap(),
            Value::Uint(0x0198_0192)
        );
    }

    #[test]
    fn pdo_direction_by_access() {
        assert!(AccessType::Ro.tpdo_ok() && !AccessType::Ro.rpdo_ok());
        assert!(AccessType::Rww.rpdo_ok() && !AccessType::Rww.tpdo_ok());
        assert!(AccessType::Rw.rpdo_ok() && AccessType::Rw.tpdo_ok());
        assert!(!AccessType::Const.writable() && !AccessType::Wo.readable());
    }
}
