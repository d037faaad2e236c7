//! CANopen (CiA 301) for spoolbench as pure, I/O-free state machines: EDS object dictionaries
//! (CiA 306), SDO, NMT, SYNC, EMCY and PDO, and the CiA 401 / CiA 408 device profiles.
//!
//! Every input is a method taking the time `now_ns` (the bench's CLOCK_MONOTONIC in ns, or a
//! virtual clock in tests); every output is polled: `poll_transmit()` for frames to send,
//! `poll_event()` for what happened, `poll_timeout()` for the next instant at which
//! `handle_timeout(now_ns)` must be called. Nothing here reads a clock, sleeps or does I/O.

#![warn(missing_docs)]

pub mod abort;
pub mod cia401;
pub mod cia408;
pub mod config;
pub mod device;
pub mod eds;
pub mod emcy;
pub mod frame;
pub mod ini;
pub mod nmt;
pub mod od;
pub mod pdo;
pub mod sdo;
pub mod shipped;
pub mod store;
pub mod sync;
pub mod types;

pub use abort::AbortCode;
pub use config::{
    plan, ConfigError, ConfigEvent, ConfigStep, Configurator, DeviceConfig, PdoConfig,
    TranscriptEntry,
};
pub use device::{Device, DeviceEvent, DeviceSettings, WriteSource};
pub use eds::EdsError;
pub use emcy::{Emcy, EmcyEvent, EmcyProducer, ErrorRegister};
pub use frame::{cob, Frame, FrameError, NodeId};
pub use nmt::{
    NmtCommand, NmtEvent, NmtMaster, NmtSlave, NmtState, ResetKind, Service, SlaveEvent,
};
pub use od::{DeviceInfo, EdsValue, Object, ObjectDictionary, ObjectKind, Variable};
pub use pdo::{check_mapping, Direction, MappingEntry, MappingError, PdoComm, PdoMapping};
pub use sdo::{
    SdoClient, SdoClientConfig, SdoDone, SdoError, SdoServer, SdoServerConfig, ServerEvent,
};
pub use store::ObjectStore;
pub use sync::{SyncConsumer, SyncEvent, SyncProducer};
pub use types::{AccessType, DataType, Value, ValueError};
