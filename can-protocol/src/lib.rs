//! spoolbench's CAN contract: the frames of `spoolbench.dbc`, their E2E protection, the transports
//! (SocketCAN, CAN over UDP), candump log files and the bus-load budget.

pub mod scale;
