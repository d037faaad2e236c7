//! The bench server (`spoolbench-daemon`): the iceoryx2 <-> CAN bridge with its supervision and
//! MCAP log (`bridge`), the local control API (`api`) behind its guard (`guard`, `token`,
//! `listener`) and the live views of a running bench.
//!
//! Also here, for every process that starts a bench (the CLI, the tests, the benchmarks): the
//! bench configuration, the daemon's half of the iceoryx2 ports, the client of the API, the
//! orchestration of emulator + daemon + core (`orchestrate`, `launch`), and the CANopen
//! master's async shell (`canopen_link`).

pub mod api;
pub mod axes_settings;
pub mod bridge;
pub mod canopen_link;
pub mod client;
pub mod config;
pub mod daemon_ports;
pub mod device_settings;
pub mod flood;
pub mod foxglove_live;
pub mod fuzz_api;
pub mod guard;
pub mod hot_path;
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

/// An error and its causes on one line, `a: b: c`, leaving out a cause whose text its parent
/// already shows (an error that formats its source into its own message, as many I/O wrappers
/// do, would otherwise print it twice: "Address already in use: Address already in use").
pub fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    let mut shown = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !shown.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
        shown = text;
    }
    out
}
