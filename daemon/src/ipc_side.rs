//! The daemon's iceoryx2 side, driven by the bridge's own single-threaded tokio runtime: the
//! core's event socket is registered with tokio (`AsyncFd`), so one thread waits for the core
//! and the CAN transport at once and nobody spins.
//!
//! Why not `DaemonPorts::wait` on a thread of its own bridged with channels: that design costs
//! two more thread wake-ups per cycle (core -> iceoryx2 thread -> tokio, and back), measured at
//! ~200 us median round trip on the 2-core bench host against far less without them, and its
//! timeout is rounded up to whole jiffies. Waiting for readability of the same descriptor and
//! then taking the events with `DaemonPorts::poll` (non-blocking) is the same wait.

use std::os::fd::RawFd;
use std::time::Duration;

use crate::daemon_ports::{CoreLiveness, DaemonPorts};
use ipc_contract::monotonic_ns;
use ipc_contract::{Command, CoreStats, CycleStart, Feedback};
use tokio::io::unix::AsyncFd;

/// What the core's side produced.
#[derive(Debug)]
pub enum FromIpc {
    /// `t_rx_ns`: CLOCK_MONOTONIC when the daemon took the sample.
    CycleStart(CycleStart, u64),
    Command(Box<Command>, u64),
    Stats(Box<CoreStats>),
    CoreConnected,
    CoreDisconnected,
    CoreDied,
    /// No sample from the core for `silent_for`, and what the node list says about it.
    CoreSilent {
        silent_for: Duration,
        liveness: CoreLiveness,
    },
    Error(String),
}

/// The daemon's ports plus the readiness of the core's event socket.
pub struct IpcSide {
    // declared (so dropped) before `ports`: deregistered while the descriptor is still open
    fd: AsyncFd<RawFd>,
    ports: DaemonPorts,
    /// `supervision.core_silence_ms` as configured.
    silence_configured: Duration,
    /// What the current run allows: see [`silence_limit`].
    silence_limit: Duration,
    silence_reported: bool,
}

/// How long the core may be silent in a run at `period`: the configured silence beyond the one
/// period between two of its samples (a fixed 250 ms declared a healthy core lost between the
/// cycles of any run below 4 Hz, a rate the bench accepts).
pub fn silence_limit(configured: Duration, period: Duration) -> Duration {
    configured.saturating_add(period)
}

impl IpcSide {
    /// Opens the ports (cleaning up dead nodes first). Call inside the runtime that will drive
    /// it.
    pub fn open(bench_id: &str, silence_limit: Duration) -> Result<Self, String> {
        let ports = DaemonPorts::open(bench_id).map_err(|e| e.to_string())?;
        // SAFETY: the descriptor belongs to the listener inside `ports`, which lives in the same
        // struct and is dropped after the AsyncFd (field order), and is never replaced.
        let fd = unsafe {
            AsyncFd::register_with_interest(ports.raw_fd(), tokio::io::Interest::READABLE)
        }
        .map_err(|e| format!("cannot register the iceoryx2 listener with tokio: {e}"))?;
        Ok(Self {
            ports,
            fd,
            silence_configured: silence_limit,
            silence_limit,
            silence_reported: false,
        })
    }

    /// A run at `period` starts: the core's silence is measured against its sampling period.
    pub fn expect_period(&mut self, period: Duration) {
        self.silence_limit = silence_limit(self.silence_configured, period);
    }

    /// Waits until the core notified. The readiness is cleared at once: events arriving after
    /// this point mark the descriptor ready again, those before are taken by [`Self::drain`].
    pub async fn notified(&self) -> std::io::Result<()> {
        let mut guard = self.fd.readable().await?;
        guard.clear_ready();
        Ok(())
    }

    /// Takes every pending event and sample, in the order CycleStart, Command, Stats, events.
    pub fn drain(&mut self, out: &mut Vec<FromIpc>) {
        let wake = match self.ports.poll() {
            Ok(w) => w,
            Err(e) => {
                out.push(FromIpc::Error(e.to_string()));
                return;
            }
        };
        let mut got = false;
        loop {
            match self.ports.recv_cycle_start() {
                Ok(Some(cs)) => {
                    got = true;
                    out.push(FromIpc::CycleStart(cs, monotonic_ns()));
                }
                Ok(None) => break,
                Err(e) => {
                    out.push(FromIpc::Error(e.to_string()));
                    break;
                }
            }
        }
        loop {
            match self.ports.recv_command() {
                Ok(Some(c)) => {
                    got = true;
                    out.push(FromIpc::Command(Box::new(c), monotonic_ns()));
                }
                Ok(None) => break,
                Err(e) => {
                    out.push(FromIpc::Error(e.to_string()));
                    break;
                }
            }
        }
        loop {
            match self.ports.recv_stats() {
                Ok(Some(s)) => {
                    got = true;
                    out.push(FromIpc::Stats(s));
                }
                Ok(None) => break,
                Err(e) => {
                    out.push(FromIpc::Error(e.to_string()));
                    break;
                }
            }
        }
        if got {
            self.silence_reported = false;
        }
        if wake.core_connected {
            out.push(FromIpc::CoreConnected);
        }
        if wake.core_disconnected {
            out.push(FromIpc::CoreDisconnected);
        }
        if wake.core_died {
            // removes the dead core's remains so that the next core starts cleanly
            let _ = self.ports.check_core();
            out.push(FromIpc::CoreDied);
        }
    }

    /// Polls for the core's next Command (a non-blocking receive: iceoryx2's
    /// `Subscriber::receive`) until `budget` has passed; the Command with the time it was
    /// taken, or None. Only Commands are taken: the rest waits for [`Self::drain`], and so do
    /// the events (the Command's notification then wakes the ordinary wait once, for nothing).
    pub fn spin_for_command(&mut self, budget: Duration) -> Option<(Box<Command>, u64)> {
        let end_ns = monotonic_ns() + budget.as_nanos() as u64;
        loop {
            match self.ports.recv_command() {
                Ok(Some(c)) => {
                    self.silence_reported = false;
                    return Some((Box::new(c), monotonic_ns()));
                }
                Ok(None) => {}
                // the ordinary wait reports it
                Err(_) => return None,
            }
            if monotonic_ns() >= end_ns {
                return None;
            }
            std::hint::spin_loop();
        }
    }

    /// Publishes Feedback(k) to the core, with the send stamp the relay gave it.
    pub fn send_feedback(&mut self, fb: Feedback) -> Result<(), String> {
        self.ports
            .send_feedback(fb)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }

    /// Once per silence episode: the core sent nothing for longer than the limit.
    pub fn check_silence(&mut self) -> Option<FromIpc> {
        if self.silence_reported {
            return None;
        }
        let silent_for = self.ports.core_silent_for()?;
        if silent_for <= self.silence_limit {
            return None;
        }
        self.silence_reported = true;
        Some(match self.ports.check_core() {
            Ok(liveness) => FromIpc::CoreSilent {
                silent_for,
                liveness,
            },
            Err(e) => FromIpc::Error(e.to_string()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_silence_limit_covers_the_period_between_two_samples() {
        let configured = Duration::from_millis(250);
        // 1 kHz: practically the configured limit
        assert_eq!(
            silence_limit(configured, Duration::from_millis(1)),
            Duration::from_millis(251)
        );
        // 2 Hz (500 ms between samples): a healthy core is never silent past the limit
        let at_2_hz = Duration::from_millis(500);
        assert!(silence_limit(configured, at_2_hz) > at_2_hz);
        assert_eq!(silence_limit(configured, at_2_hz) - at_2_hz, configured);
    }
}
