//! Our profile with ValvePressures on every N-th Sync only (`[device] pressures_every`): the
//! Syncs between are no lost frame and no E2E inconsistency, the feedback between carries the
//! last pressures, and a frame lost on the grid is still counted.

use can_protocol::ValvePressures;

use super::super::spoolbench::SpoolbenchProfile;
use super::*;

const CYCLES: u64 = 40;
const DROPPED: u64 = 20;

fn supply_pa(k: u64) -> f64 {
    5e6 + k as f64 * 1e3
}

/// A run of `CYCLES` cycles whose valve sends ValvePressures on cycles k % `every` == 0 but
/// `DROPPED` (lost on the bus), to a relay told `told`; the run's end and the feedback forwarded.
fn run(every: u64, told: u32) -> (RunEnd, Vec<Feedback>, u64) {
    let profile = SpoolbenchProfile::new().with_pressures_every(told);
    let mut h = Harness::of(profile, Supervision::default());
    h.start(1.0);
    let mut sent = 0;
    for k in 0..CYCLES {
        h.cycle_start(k);
        if k.is_multiple_of(every) {
            let p = ValvePressures::new(k as u32, supply_pa(k), 1e6, 45.0).unwrap();
            // encoded (its alive counter advances) and lost on the bus
            let frame = h.valve.encode(&Message::ValvePressures(p)).unwrap();
            if k != DROPPED {
                h.frame(frame);
                sent += 1;
            }
        }
        let f = h.feedback_frame(k, 1e-4);
        h.frame(f);
        h.core_sends(&command(k, 1e-4, 0.1));
    }
    let end = h.finish();
    (end, h.fed, sent)
}

#[test]
fn pressures_on_every_nth_sync_are_no_loss_and_carry_over() {
    let every = 4;
    let (end, fed, _) = run(every, every as u32);
    let s = &end.summary;
    assert_eq!(s.alive_mismatches, 0);
    // the one frame dropped on the grid, nothing for the Syncs between
    assert_eq!(s.lost_frames, 1);
    assert_eq!(s.missed_feedback, 0);
    assert_eq!(fed.len() as u64, CYCLES);
    for fb in &fed {
        // the last pressures received, the dropped one's predecessor's through its grid step
        let mut last = fb.cycle - fb.cycle % every;
        if last == DROPPED {
            last -= every;
        }
        assert_eq!(fb.supply_pa, supply_pa(last), "cycle {}", fb.cycle);
    }
}

#[test]
fn a_relay_told_every_cycle_counts_the_syncs_between_as_lost() {
    // today's relay (N = 1) on the same valve: every Sync without pressures is a lost frame
    let every = 4;
    let (end, _, sent) = run(every, 1);
    let last_sent = (CYCLES - 1) / every * every;
    assert_eq!(end.summary.lost_frames, last_sent + 1 - sent);
    // and with N = 1 on both sides, only the dropped frame is lost: today's accounting
    let (end, _, _) = run(1, 1);
    assert_eq!(end.summary.lost_frames, 1);
    assert_eq!(end.summary.alive_mismatches, 0);
}
