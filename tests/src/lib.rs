//! The cross-crate and end-to-end tests of the bench (in `tests/tests/`): the three processes
//! together over CAN, and the core's loop against the daemon's half of the ports.

use mcap_log::RunFile;

/// The first cycle a run's `/control` records show disturbed on any of its first `axes` axes: a
/// cycle missing from the sequence (the core skipped it), or a record that is stale, disabled
/// or without a measurement. Up to it (and to what each test adds from the frame order), the
/// bench's records equal the offline run's.
pub fn first_disturbed_record(run: &RunFile, axes: u8) -> Option<u64> {
    let mut first: Option<u64> = None;
    let mut note = |k: u64| first = Some(first.map_or(k, |f: u64| f.min(k)));
    for axis in 0..axes {
        let mut expected = 0u64;
        for c in run.axis_cycles(axis) {
            if c.cycle != expected {
                note(expected);
            }
            if c.stale || !c.enabled || c.position_m.is_nan() {
                note(c.cycle);
            }
            expected = c.cycle + 1;
        }
    }
    first
}
