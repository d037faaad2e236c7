//! spoolbench's CAN contract: the frames of `spoolbench.dbc`, their E2E protection, the transports
//! (SocketCAN, CAN over UDP), candump log files, the device profiles' quantisation and the
//! bus-load budget of each profile.

pub mod bench_rx;
pub mod budget;
pub mod candump;
pub mod codec;
pub mod e2e;
pub mod frame;
pub mod fuzzing;
pub mod profile;
pub mod scale;
pub mod spec;

pub use codec::{
    decode_unchecked, unwrap_cycle, unwrap_cycle64, unwrap_cycle64_mod8, ConfigResult, CycleConfig,
    CycleConfigAck, DecodeError, Decoder, EncodeError, Encoder, FaultCode, Message, MessageKind,
    PilotCommand, PilotCommand2, RangeError, Sync, ValveFeedback, ValveFeedback2, ValvePressures,
    ValveState, ValveStatus,
};
pub use frame::{CanFrame, CanId, FrameError, FrameKind};
pub mod transport;

pub use transport::{AnyTransport, CanTransport, Received, TransportConfig, TransportError};
