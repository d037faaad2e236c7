//! The hard-periodic loop: the absolute-time periodic timer with its skip-on-overrun policy and
//! the control loop that exchanges CycleStart / Feedback / Command samples with the daemon
//! (`ipc_contract` for the samples, `crate::ports` for the core's ports).
//!
//! What the loop does per cycle, and nothing else: `clock_nanosleep(TIMER_ABSTIME)` to t_k,
//! `clock_gettime` (vDSO, not a syscall), the iceoryx2 send/notify/receive calls, one `ppoll` +
//! `Listener::try_wait` while waiting for feedback, the controller step, histogram updates. Our
//! code makes no allocation, takes no lock and logs nothing; all buffers (statistics included)
//! exist before the first cycle. iceoryx2 0.10 itself allocates and frees one small `Rc` per
//! published sample (pinned by `tests/tests/ipc_no_alloc.rs`; `rt_setup` keeps that off the
//! kernel).
//!
//! System calls per cycle (checked with `strace -f` against the daemon's `echo_daemon` example):
//! `clock_nanosleep` once; `sendto` 0-2 times (iceoryx2 sends a wake-up datagram for CycleStart
//! and for Command only when the daemon has consumed the previous one); `ppoll` + `recvfrom`
//! only when Feedback(k) was not already there; one more `sendto` every `stats_every` cycles.
//! When a peer (re)connects, e.g. after a daemon restart, iceoryx2 maps its segments inside the
//! next send/receive (`openat`, `mmap`, ...): a one-off, visible as a long cycle.

pub mod axes;
pub mod core_loop;
pub mod timer;

pub use axes::AxisLoop;
pub use core_loop::{run, LoopConfig, LoopError, Reference, RunReport};
pub use timer::{PeriodicTimer, Tick};
