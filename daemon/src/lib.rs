//! The bench server (`spoolbench-daemon`): the iceoryx2 <-> CAN bridge with its supervision and
//! MCAP log (`bridge`), the local control API (`api`) behind its guard (`guard`, `token`,
//! `listener`) and the live views of a running bench.
//!
//! Also here, for every process that starts a bench (the CLI, the tests, the benchmarks): the
//! bench configuration, the daemon's half of the iceoryx2 ports, the client of the API, and the
//! orchestration of emulator + daemon + core (`orchestrate`, `launch`).

pub mod api;
pub mod bridge;
pub mod client;
pub mod config;
pub mod daemon_ports;
pub mod flood;
pub mod foxglove_live;
pub mod fuzz_api;
pub mod guard;
pub mod ipc_side;
pub mod launch;
pub mod listener;
pub mod live;
pub mod live_web;
pub mod orchestrate;
pub mod relay;
pub mod run_metadata;
pub mod scenario;
pub mod server;
pub mod token;

pub use config::BenchConfig;
pub use scenario::{RunResult, Scenario, Status};
