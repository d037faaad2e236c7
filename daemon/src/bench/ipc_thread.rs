//! The daemon's iceoryx2 side on a dedicated std thread (the ports are not `Send`): it blocks
//! in `ppoll` on the core's event socket and an eventfd, forwards the core's samples to tokio
//! over a channel, and publishes the Feedback samples tokio hands it. No busy loop: it sleeps
//! until the core notifies, tokio has feedback, or the 10 ms liveness tick.
//!
//! Why not `DaemonPorts::wait`: it cannot be woken by tokio (feedback to publish would wait for
//! the next core event) and its timeout is rounded up to whole jiffies; `ppoll` on the same
//! descriptor plus `DaemonPorts::poll` (non-blocking) is the same wait with both problems gone.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::mpsc;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use spoolbench_core::ipc::{Command, CoreLiveness, CoreStats, CycleStart, DaemonPorts, Feedback};
use spoolbench_core::rt::monotonic_ns;
use tokio::sync::mpsc::UnboundedSender;

/// Liveness tick of the thread.
const TICK: Duration = Duration::from_millis(10);

/// What the thread reports to tokio.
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

/// tokio's handle to publish Feedback samples through the thread.
#[derive(Clone)]
pub struct FeedbackSender {
    tx: mpsc::Sender<Feedback>,
    wake: Arc<OwnedFd>,
}

impl FeedbackSender {
    /// Queues `fb` and wakes the thread. Never blocks.
    pub fn send(&self, fb: Feedback) {
        if self.tx.send(fb).is_ok() {
            let one: u64 = 1;
            // SAFETY: writing 8 bytes from a valid u64 to an eventfd we own.
            unsafe {
                libc::write(
                    self.wake.as_raw_fd(),
                    (&one as *const u64).cast(),
                    core::mem::size_of::<u64>(),
                );
            }
        }
    }
}

/// Starts the thread; it opens the ports itself and reports failure through the result.
pub fn spawn(
    bench_id: String,
    silence_limit: Duration,
    to_tokio: UnboundedSender<FromIpc>,
) -> std::io::Result<(FeedbackSender, JoinHandle<()>)> {
    // SAFETY: plain syscall; the descriptor is owned by the OwnedFd below.
    let efd = unsafe { libc::eventfd(0, libc::EFD_NONBLOCK | libc::EFD_CLOEXEC) };
    if efd < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: efd is a fresh descriptor nobody else owns.
    let wake = Arc::new(unsafe { OwnedFd::from_raw_fd(efd) });
    let (tx, rx) = mpsc::channel();
    let thread_wake = Arc::clone(&wake);
    let handle = std::thread::Builder::new()
        .name("ipc-bridge".into())
        .spawn(move || {
            if let Err(e) = serve(&bench_id, silence_limit, &to_tokio, &rx, &thread_wake) {
                let _ = to_tokio.send(FromIpc::Error(e));
            }
        })?;
    Ok((FeedbackSender { tx, wake }, handle))
}

fn serve(
    bench_id: &str,
    silence_limit: Duration,
    out: &UnboundedSender<FromIpc>,
    feedback: &mpsc::Receiver<Feedback>,
    wake: &OwnedFd,
) -> Result<(), String> {
    let mut ports = DaemonPorts::open(bench_id).map_err(|e| e.to_string())?;
    let mut silence_reported = false;
    loop {
        let mut pfd = [
            libc::pollfd {
                fd: ports.raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: wake.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        let ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: TICK.as_nanos() as libc::c_long,
        };
        // SAFETY: two valid pollfds and a valid timespec.
        let rc = unsafe { libc::ppoll(pfd.as_mut_ptr(), 2, &ts, core::ptr::null()) };
        if rc < 0 && std::io::Error::last_os_error().raw_os_error() != Some(libc::EINTR) {
            return Err(format!("ppoll: {}", std::io::Error::last_os_error()));
        }
        if pfd[1].revents != 0 {
            let mut n: u64 = 0;
            // SAFETY: reading 8 bytes into a valid u64 from our non-blocking eventfd.
            unsafe {
                libc::read(
                    wake.as_raw_fd(),
                    (&mut n as *mut u64).cast(),
                    core::mem::size_of::<u64>(),
                );
            }
        }
        // feedback first: the core is waiting for it
        while let Ok(fb) = feedback.try_recv() {
            if let Err(e) = ports.send_feedback(fb) {
                let _ = out.send(FromIpc::Error(e.to_string()));
            }
        }
        let wake_flags = ports.poll().map_err(|e| e.to_string())?;
        let mut got_sample = false;
        while let Some(cs) = ports.recv_cycle_start().map_err(|e| e.to_string())? {
            got_sample = true;
            if out.send(FromIpc::CycleStart(cs, monotonic_ns())).is_err() {
                return Ok(());
            }
        }
        while let Some(cmd) = ports.recv_command().map_err(|e| e.to_string())? {
            got_sample = true;
            let _ = out.send(FromIpc::Command(Box::new(cmd), monotonic_ns()));
        }
        while let Some(st) = ports.recv_stats().map_err(|e| e.to_string())? {
            got_sample = true;
            let _ = out.send(FromIpc::Stats(st));
        }
        if wake_flags.core_connected {
            let _ = out.send(FromIpc::CoreConnected);
        }
        if wake_flags.core_disconnected {
            let _ = out.send(FromIpc::CoreDisconnected);
        }
        if wake_flags.core_died {
            // removes the dead core's remains so the next core starts cleanly
            let _ = ports.check_core();
            let _ = out.send(FromIpc::CoreDied);
        }
        if got_sample {
            silence_reported = false;
        } else if !silence_reported {
            if let Some(silent_for) = ports.core_silent_for().filter(|d| *d > silence_limit) {
                silence_reported = true;
                let liveness = ports.check_core().map_err(|e| e.to_string())?;
                let _ = out.send(FromIpc::CoreSilent {
                    silent_for,
                    liveness,
                });
            }
        }
        if out.is_closed() {
            return Ok(());
        }
    }
}
