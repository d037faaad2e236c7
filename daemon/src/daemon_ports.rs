//! The daemon's half of the iceoryx2 ports ([`DaemonPorts`]): subscribers to the core's cycle
//! starts, commands and statistics, the feedback publisher, and the core's liveness.
//!
//! The bridge (the relay's shell) drives these from its tokio runtime (`super::ipc_side`: the
//! listener's descriptor in an `AsyncFd`, then the non-blocking [`DaemonPorts::poll`]). A stand-in daemon without tokio
//! (a test, `examples/echo_daemon.rs`) blocks in [`DaemonPorts::wait`] on a thread of its own
//! instead (the ports are not `Send`: create them on that thread):
//!
//! ```no_run
//! use std::time::Duration;
//! use daemon::daemon_ports::{CoreLiveness, DaemonPorts};
//! use ipc_contract::{command_flags, Axes, Feedback};
//!
//! let mut ports = DaemonPorts::open("bench0")?;
//! loop {
//!     let wake = ports.wait(Duration::from_millis(20))?;
//!     while let Some(cs) = ports.recv_cycle_start()? {
//!         // send Sync(cs.cycle) on the bus; when ValveFeedback(cs.cycle) arrives:
//!         ports.send_feedback(Feedback::measured(cs.cycle, &Axes::one(0.0)))?;
//!     }
//!     while let Some(cmd) = ports.recv_command()? {
//!         // PilotCommand(cmd.cycle) with cmd.pilots_v() / cmd.enable; log it
//!         if cmd.flags & command_flags::FINAL != 0 { /* run over: valve to safe state */ }
//!     }
//!     while let Some(_stats) = ports.recv_stats()? { /* to the MCAP log */ }
//!     // a core that stops answering (hung, or dead) gets the valve put in its safe state;
//!     // check_core tells the two apart for the log (and removes a dead core's remains)
//!     let silent = ports.core_silent_for().is_some_and(|d| d > Duration::from_millis(50));
//!     if wake.core_died || silent {
//!         let why = ports.check_core()?; // Alive: hung; Died/Absent: gone
//!         # let _ = why == CoreLiveness::Alive;
//!     }
//! }
//! # Ok::<(), ipc_contract::IpcError>(())
//! ```

use core::time::Duration;
use std::os::fd::RawFd;
use std::time::Instant;

use iceoryx2::node::{NodeCleanupFailure, NodeView};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ipc_contract::{
    core_node_name, create_node, daemon_node_name, event, monotonic_ns, wait_listener, Command,
    CoreStats, CycleStart, Feedback, Ipc, IpcError, Services, DAEMON_BUFFER, STATS_BUFFER,
};

/// What woke [`DaemonPorts::wait`]. Several flags can be set at once; after a wake the daemon
/// drains the subscribers (`recv_*`) whose flag is set (draining all three is also fine).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DaemonWake {
    pub cycle_start: bool,
    pub command: bool,
    pub stats: bool,
    /// A core's notifier appeared (the core opened its ports).
    pub core_connected: bool,
    /// A core's notifier was dropped (the core exited cleanly).
    pub core_disconnected: bool,
    /// A dead core's resources were cleaned up (the core crashed).
    pub core_died: bool,
    /// Nothing arrived within the timeout.
    pub timed_out: bool,
}

/// State of the bench's core node, from the iceoryx2 node registry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CoreLiveness {
    /// A process with the core's node name is alive.
    Alive,
    /// The core's node was dead (its process is gone); this call removed its resources.
    Died,
    /// No core node is registered: none started yet, it exited cleanly, or it died and another
    /// process already removed its remains (every iceoryx2 node start cleans dead nodes). A
    /// death is announced to the listeners either way: [`DaemonWake::core_died`].
    Absent,
}

/// All ports of the daemon. Create it on the thread that will use it (iceoryx2 `ipc::Service`
/// ports are single-threaded); [`DaemonPorts::wait`] blocks that thread, never spins.
pub struct DaemonPorts {
    bench: String,
    core_node: String,
    cycle_sub: Subscriber<Ipc, CycleStart, ()>,
    command_sub: Subscriber<Ipc, Command, ()>,
    stats_sub: Subscriber<Ipc, CoreStats, ()>,
    feedback_pub: Publisher<Ipc, Feedback, ()>,
    to_core: Notifier<Ipc>,
    from_core: Listener<Ipc>,
    last_core_sample: Option<Instant>,
    node: Node<Ipc>,
}

impl DaemonPorts {
    /// Creates the daemon's node (cleaning up dead nodes first, e.g. a killed previous daemon),
    /// every service and every port. Works whether or not the core is already running.
    pub fn open(bench_id: &str) -> Result<DaemonPorts, IpcError> {
        let node = create_node(bench_id, &daemon_node_name(bench_id))?;
        let services = Services::open(bench_id, &node)?;
        let port_err = |what: &str, e: &dyn core::fmt::Debug| services.port_error(what, e);
        let Services {
            cycle,
            feedback,
            command,
            stats,
            to_daemon,
            to_core,
            ..
        } = &services;

        let cycle_sub = cycle
            .subscriber_builder()
            .buffer_size(DAEMON_BUFFER)
            .create()
            .map_err(|e| port_err("cycle subscriber", &e))?;
        let command_sub = command
            .subscriber_builder()
            .buffer_size(DAEMON_BUFFER)
            .create()
            .map_err(|e| port_err("command subscriber", &e))?;
        let stats_sub = stats
            .subscriber_builder()
            .buffer_size(STATS_BUFFER)
            .create()
            .map_err(|e| port_err("stats subscriber", &e))?;
        let feedback_pub = feedback
            .publisher_builder()
            .create()
            .map_err(|e| port_err("feedback publisher", &e))?;
        let from_core = to_daemon
            .listener_builder()
            .create()
            .map_err(|e| port_err("to_daemon listener", &e))?;
        let to_core = to_core
            .notifier_builder()
            .create()
            .map_err(|e| port_err("to_core notifier", &e))?;
        Ok(DaemonPorts {
            bench: bench_id.to_string(),
            core_node: core_node_name(bench_id),
            cycle_sub,
            command_sub,
            stats_sub,
            feedback_pub,
            to_core,
            from_core,
            last_core_sample: None,
            node,
        })
    }

    pub fn bench_id(&self) -> &str {
        &self.bench
    }

    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    fn runtime_err(&self, step: &'static str, detail: impl core::fmt::Debug) -> IpcError {
        IpcError::Runtime {
            bench: self.bench.clone(),
            step,
            detail: format!("{detail:?}"),
        }
    }

    /// The listener's file descriptor, readable when the core has notified: for registering
    /// with an async reactor (e.g. tokio `AsyncFd`) instead of a blocking thread. After it
    /// becomes readable call `wait(Duration::ZERO)`-like [`DaemonPorts::poll`].
    pub fn raw_fd(&self) -> RawFd {
        // SAFETY: the descriptor is owned by the listener and lives as long as `self`.
        unsafe { self.from_core.file_descriptor().native_handle() }
    }

    /// Blocks until the core notifies or `timeout` passes (ppoll on the iceoryx2 listener, see
    /// [`wait_listener`]: precise timeouts, no spinning). `timed_out` is set when nothing came.
    pub fn wait(&mut self, timeout: Duration) -> Result<DaemonWake, IpcError> {
        let mut wake = DaemonWake::default();
        let woke = wait_listener(&self.from_core, timeout, |id| Self::mark(&mut wake, id))
            .map_err(|e| self.runtime_err("wait on the to_daemon listener", e))?;
        wake.timed_out = !woke;
        Ok(wake)
    }

    /// Like [`DaemonPorts::wait`] without blocking.
    pub fn poll(&mut self) -> Result<DaemonWake, IpcError> {
        let mut wake = DaemonWake::default();
        let n = self
            .from_core
            .try_wait(|a| Self::mark(&mut wake, a.id.as_value()))
            .map_err(|e| self.runtime_err("Listener::try_wait", e))?;
        wake.timed_out = n == 0;
        Ok(wake)
    }

    fn mark(wake: &mut DaemonWake, id: usize) {
        match id {
            event::CYCLE_START => wake.cycle_start = true,
            event::COMMAND => wake.command = true,
            event::STATS => wake.stats = true,
            event::NOTIFIER_CREATED => wake.core_connected = true,
            event::NOTIFIER_DROPPED => wake.core_disconnected = true,
            event::NOTIFIER_DEAD => wake.core_died = true,
            _ => {}
        }
    }

    fn note_core_sample(&mut self) {
        self.last_core_sample = Some(Instant::now());
    }

    /// Oldest pending CycleStart.
    pub fn recv_cycle_start(&mut self) -> Result<Option<CycleStart>, IpcError> {
        let s = self
            .cycle_sub
            .receive()
            .map_err(|e| self.runtime_err("cycle receive", e))?
            .map(|s| *s);
        if s.is_some() {
            self.note_core_sample();
        }
        Ok(s)
    }

    /// Oldest pending Command.
    pub fn recv_command(&mut self) -> Result<Option<Command>, IpcError> {
        let s = self
            .command_sub
            .receive()
            .map_err(|e| self.runtime_err("command receive", e))?
            .map(|s| *s);
        if s.is_some() {
            self.note_core_sample();
        }
        Ok(s)
    }

    /// Oldest pending statistics snapshot (boxed: it is ~16 KiB).
    pub fn recv_stats(&mut self) -> Result<Option<Box<CoreStats>>, IpcError> {
        let s = self
            .stats_sub
            .receive()
            .map_err(|e| self.runtime_err("stats receive", e))?
            .map(|s| Box::new(*s));
        if s.is_some() {
            self.note_core_sample();
        }
        Ok(s)
    }

    /// Publishes Feedback and notifies the core. `t_ipc_tx_ns` is stamped here unless the
    /// caller stamped it (the relay does, so that its log and the core see the same stamp).
    pub fn send_feedback(&self, mut sample: Feedback) -> Result<Feedback, IpcError> {
        if sample.t_ipc_tx_ns == 0 {
            sample.t_ipc_tx_ns = monotonic_ns();
        }
        self.feedback_pub
            .send_copy(sample)
            .map_err(|e| self.runtime_err("feedback send", e))?;
        self.to_core
            .notify_with_custom_event_id(EventId::new(event::FEEDBACK))
            .map_err(|e| self.runtime_err("to_core notify", e))?;
        Ok(sample)
    }

    /// Time since the last sample of any kind from the core (None: none seen yet).
    pub fn core_silent_for(&self) -> Option<Duration> {
        self.last_core_sample.map(|t| t.elapsed())
    }

    /// Looks the core up in the iceoryx2 node registry; a dead core's stale resources are
    /// removed on the way (which also emits `NOTIFIER_DEAD` to the listeners). Not for a hot
    /// loop: it lists the nodes directory.
    pub fn check_core(&self) -> Result<CoreLiveness, IpcError> {
        let mut found = CoreLiveness::Absent;
        let mut dead = Vec::new();
        Node::<Ipc>::list(self.node.config(), |state| {
            match state {
                NodeState::Alive(v) => {
                    if v.details().as_ref().map(|d| d.name().as_str())
                        == Some(self.core_node.as_str())
                    {
                        found = CoreLiveness::Alive;
                    }
                }
                NodeState::Dead(v) => {
                    if v.details().as_ref().map(|d| d.name().as_str())
                        == Some(self.core_node.as_str())
                    {
                        dead.push(v);
                    }
                }
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        })
        .map_err(|e| self.runtime_err("Node::list", e))?;
        let any_dead = !dead.is_empty();
        for v in dead {
            match v.try_remove_stale_resources() {
                // someone else (any iceoryx2 node start cleans dead nodes) got there first
                Ok(())
                | Err(NodeCleanupFailure::ResourcesAlreadyCleanedUp)
                | Err(NodeCleanupFailure::AnotherInstanceIsCleaningUpTheNode) => {}
                Err(e) => return Err(self.runtime_err("remove stale resources of dead core", e)),
            }
        }
        if found == CoreLiveness::Absent && any_dead {
            found = CoreLiveness::Died;
        }
        Ok(found)
    }
}
