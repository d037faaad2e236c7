//! The valve's record of each time the bench's commands stopped (the wall-clock watchdog's
//! input): what state the valve was in and whether the watchdog tripped, reported at exit.

use serde::Serialize;

/// At most this many silences are kept (a bench that keeps stopping needs no longer list to
/// show it; the count goes on in `EmulatorCounters::command_silences`).
pub const MAX_SILENCES_KEPT: usize = 64;

/// One silence: no valid command for `watchdog_timeout_ms` after at least one had come.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct CommandSilence {
    /// The last Sync the valve had seen when it found the silence (None: none yet).
    pub after_sync: Option<u64>,
    /// The valve's state then (`ValveState::name`): only an enabled valve has a command to drop.
    pub state: &'static str,
    /// Whether the watchdog tripped (pilot 0, Fault): exactly when the valve was enabled.
    pub tripped: bool,
}
