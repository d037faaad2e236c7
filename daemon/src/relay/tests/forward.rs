//! The per-cycle path: forwarding both ways, and the counting of late, lost, rejected and
//! foreign frames, the E2E cross-check, refused commands, the latch, the re-arm and the
//! stuck-sensor trip.

use can_protocol::{CanFrame, CanId, FaultCode, Message, ValveState, ValveStatus};
use ipc_contract::feedback_flags;

use super::super::{LogRecord, TxKind};
use super::*;

#[test]
fn feedback_goes_to_the_core_and_the_command_to_the_valve() {
    let mut h = Harness::new();
    h.start(1.0);
    h.cycle_start(0);
    assert!(matches!(
        decode_unchecked(&h.sent.last().unwrap().frame).unwrap().0,
        Message::Sync(s) if s.cycle == 0
    ));
    let t_sync = h.now;
    h.pressures(0);
    let f = h.feedback_frame(0, 1.25e-3);
    h.frame(f);
    let fb = *h.fed.last().expect("feedback forwarded");
    assert_eq!(
        (fb.cycle, fb.position_m[0]),
        (
            0,
            ValveFeedback::new(0, ValveState::Active, 1.25e-3)
                .unwrap()
                .position_m()
        )
    );
    assert_eq!(
        (fb.t_sync_tx_ns, fb.t_can_rx_ns, fb.t_ipc_tx_ns),
        (t_sync, h.now, h.now)
    );
    assert_eq!((fb.supply_pa, fb.load_pa), (5e6, 1e6));
    h.core_sends(&command(0, fb.position_m[0], -2.5));
    let (kind, cmd) = *h.pilot_commands().last().unwrap();
    assert_eq!(kind, TxKind::Command { cycle: 0 });
    assert_eq!((cmd.enable, cmd.pilot_v(), cmd.cycle_low), (true, -2.5, 0));
    // the cycle is logged once its command has left: every hop stamped, in order
    let (rec, timing) = h
        .log
        .iter()
        .find_map(|r| match r {
            LogRecord::Cycle(c, t) => Some((*c, *t)),
            _ => None,
        })
        .unwrap();
    assert_eq!(
        (rec.cycle, rec.pilot_command_v, rec.enabled),
        (0, -2.5, true)
    );
    assert_eq!(timing.hops.t_pilot_tx_ns, h.now);
    assert_eq!(timing.hops.t_sync_tx_ns, t_sync);
    // the same feedback again is not forwarded twice
    h.frame(f);
    assert_eq!(h.fed.len(), 1);
    let end = h.finish();
    assert_eq!(end.summary.cycles_logged, 1);
    assert_eq!(
        end.summary.rejected_frames, 1,
        "the repeated frame's alive counter"
    );
}

#[test]
fn late_lost_rejected_and_foreign_frames_are_counted_exactly() {
    let mut h = Harness::new();
    h.start(1.0);
    h.full_cycle(0, 0.0, 0.1);
    // cycle 1's feedback arrives after Sync(2): late, not forwarded
    h.cycle_start(1);
    let late = h.feedback_frame(1, 0.0);
    h.core_sends(&held(1, 0.1, false, 1));
    h.cycle_start(2);
    h.frame(late);
    assert_eq!(h.fed.last().unwrap().cycle, 0);
    let f = h.feedback_frame(2, 0.0);
    h.frame(f);
    h.core_sends(&command(2, 0.0, 0.1));
    // cycles 3..=7: the valve sends, the bus loses them (its alive counter moves on)
    for k in 3..8 {
        h.cycle_start(k);
        let _lost = h.feedback_frame(k, 0.0);
        h.core_sends(&held(k, 0.1, false, k - 2));
    }
    // cycle 8: a frame with a broken CRC, then the valve's next is good
    h.cycle_start(8);
    let good = h.feedback_frame(8, 0.0);
    let mut data = good.data().to_vec();
    data[0] ^= 0xFF;
    h.frame(CanFrame::new_data(good.id(), &data).unwrap());
    h.core_sends(&held(8, 0.1, false, 7));
    h.full_cycle(9, 0.0, 0.1);
    // another node's frame, and the bench's own Sync from another node
    h.frame(CanFrame::new_data(CanId::Standard(0x123), &[1]).unwrap());
    h.valve_sends(Message::Sync(can_protocol::Sync { cycle: 9 }));
    let end = h.finish();
    let s = &end.summary;
    assert_eq!(s.late_frames, 1);
    // cycle 1's frame came (late), 8's came (rejected): 3..=7 were lost
    assert_eq!(s.lost_frames, 5);
    assert_eq!(s.rejected_frames, 1);
    // each of the core's 7 misses has its cause: 1 late, 1 rejected, 5 never came
    assert_eq!(s.missed_feedback, 7);
    assert_eq!(
        (
            s.missed_triggers_unsent,
            s.missed_core_late,
            s.missed_feedback_rejected,
            s.missed_feedback_missing
        ),
        (0, 0, 1, 5)
    );
    assert!(h.events("missed_unexplained").is_empty());
    assert_eq!(s.alive_mismatches, 0);
    assert_eq!(s.foreign_frames, 2);
    assert_eq!(h.events("late_frame").len(), 1);
    assert_eq!(h.events("rejected_frame").len(), 1);
    assert_eq!(h.relay.status().foreign_frames_total, 2);
}

#[test]
fn an_alive_counter_that_disagrees_with_the_cycle_is_an_e2e_mismatch() {
    let mut h = Harness::new();
    h.start(1.0);
    h.full_cycle(0, 0.0, 0.0);
    h.cycle_start(1);
    // the valve's counter jumps by 3 with no frame missing
    for _ in 0..3 {
        h.feedback_frame(99, 0.0);
    }
    let f = h.feedback_frame(1, 0.0);
    h.frame(f);
    assert_eq!(h.fed.last().unwrap().cycle, 1, "the frame is used");
    let end = h.finish();
    assert_eq!(
        (end.summary.lost_frames, end.summary.alive_mismatches),
        (0, 1)
    );
}

#[test]
fn a_trigger_the_transport_refused_leaves_no_answer_due() {
    let mut h = Harness::new();
    h.start(1.0);
    h.full_cycle(0, 0.0, 0.0);
    h.refuse_sends = 1;
    h.cycle_start(1);
    h.core_sends(&held(1, 0.0, false, 1));
    h.full_cycle(2, 0.0, 0.0);
    let s = h.finish().summary;
    assert_eq!(s.lost_frames, 0);
    assert_eq!(
        (s.missed_triggers_unsent, s.missed_feedback_missing),
        (1, 0)
    );
    assert!(h.events("missed_unexplained").is_empty());
}

/// Feedback the relay handed over in time, which the core had given up on (before or after
/// its command): the host was too late, nothing was lost on the bus.
#[test]
fn feedback_the_core_was_too_late_for_is_told_from_a_lost_frame() {
    let mut h = Harness::new();
    h.start(1.0);
    h.full_cycle(0, 0.0, 0.0);
    // cycle 1: forwarded, yet the core's command says it missed it
    h.cycle_start(1);
    let f = h.feedback_frame(1, 0.0);
    h.frame(f);
    assert_eq!(h.fed.last().unwrap().cycle, 1);
    h.core_sends(&held(1, 0.0, false, 1));
    // cycle 2: the command first, its feedback before the next trigger
    h.cycle_start(2);
    let f = h.feedback_frame(2, 0.0);
    h.core_sends(&held(2, 0.0, false, 2));
    h.frame(f);
    // cycle 3: never answered
    h.cycle_start(3);
    let _lost = h.feedback_frame(3, 0.0);
    h.core_sends(&held(3, 0.0, false, 3));
    h.full_cycle(4, 0.0, 0.0);
    // cycle 5: the run ends before its answer comes
    h.cycle_start(5);
    h.core_sends(&held(5, 0.0, false, 4));
    let s = h.finish().summary;
    assert_eq!(s.missed_feedback, 4);
    assert_eq!((s.missed_core_late, s.late_frames), (2, 0));
    assert_eq!((s.missed_feedback_missing, s.missed_at_end), (1, 1));
    assert!(h.events("missed_unexplained").is_empty());
}

#[test]
fn a_command_that_does_not_fit_is_refused_and_the_valve_gets_the_safe_command() {
    let mut h = Harness::new();
    h.start(1.0);
    h.full_cycle(0, 0.0, 12.0);
    let (kind, cmd) = *h.pilot_commands().last().unwrap();
    assert_eq!(kind, TxKind::Command { cycle: 0 });
    assert_eq!((cmd.enable, cmd.pilot_raw), (false, 0));
    assert!(!h.cycles_logged()[0].enabled);
    let end = h.finish();
    assert_eq!(end.summary.refused_commands, 1);
    assert_eq!(h.events("command_refused").len(), 1);
}

#[test]
fn the_core_safe_state_latches_until_rearmed_and_the_controller_is_reset() {
    let mut h = Harness::new();
    h.start(1.0);
    h.full_cycle(0, 0.0, 0.3);
    assert!(matches!(
        h.relay.rearm(h.now),
        Err(super::super::RearmError::NotLatched(_))
    ));
    // the core goes safe after its misses
    h.cycle_start(1);
    h.core_sends(&held(1, 0.0, true, 10));
    assert_eq!(
        h.events("safe_state")
            .iter()
            .filter(|t| t.starts_with("safe state latched"))
            .count(),
        1
    );
    assert!(matches!(
        h.relay.rearm(h.now),
        Err(super::super::RearmError::StillSafe(_))
    ));
    // feedback returns, the core re-enables by itself: the valve stays disabled
    h.full_cycle(2, 0.0, 0.3);
    let (_, cmd) = *h.pilot_commands().last().unwrap();
    assert!(!cmd.enable && cmd.pilot_raw == 0);
    assert_eq!(
        h.events("safe_state")
            .iter()
            .filter(|t| t.contains("left the safe state"))
            .count(),
        1
    );
    assert_eq!(h.relay.rearm(h.now).unwrap(), "unit");
    h.drain();
    assert_eq!(h.events("rearm").len(), 1);
    // the next feedback asks the core to reset its controller; the valve follows again
    h.full_cycle(3, 0.0, 0.3);
    assert_eq!(
        h.fed.last().unwrap().flags,
        feedback_flags::RESET_CONTROLLER
    );
    let (_, cmd) = *h.pilot_commands().last().unwrap();
    assert!(cmd.enable);
    h.full_cycle(4, 0.0, 0.3);
    assert_eq!(h.fed.last().unwrap().flags, 0);
    let end = h.finish();
    // the core's one, the relay's at its FINAL command and at the run's end
    assert_eq!(end.result.safe_commands, 3);
}

#[test]
fn without_the_latch_the_valve_follows_the_core_out_of_its_safe_state() {
    let mut h = Harness::with(Supervision {
        latch_safe_state: false,
        ..Supervision::default()
    });
    h.start(1.0);
    h.cycle_start(0);
    h.core_sends(&held(0, 0.0, true, 10));
    h.full_cycle(1, 0.0, 0.3);
    assert!(h.pilot_commands().last().unwrap().1.enable);
    assert!(h
        .events("safe_state")
        .iter()
        .all(|t| !t.contains("latched")));
}

#[test]
fn a_position_frozen_under_demand_trips_the_stuck_sensor_check_once() {
    let mut h = Harness::new();
    h.start(1.0);
    // 50 ms of commands >= 0.5 V at 1 kHz: the 50th frozen cycle trips
    let window = Supervision::default().stuck_params(&timing()).demand_cycles as u64;
    h.full_cycle(0, 1e-3, 2.0);
    for k in 1..=window + 20 {
        h.full_cycle(k, 1e-3, 2.0);
        let tripped = !h.events("sensor_stuck").is_empty();
        assert_eq!(tripped, k >= window, "cycle {k}");
    }
    assert_eq!(h.events("sensor_stuck").len(), 1);
    let (_, cmd) = *h.pilot_commands().last().unwrap();
    assert!(!cmd.enable, "latched");
    let end = h.finish();
    assert_eq!(end.summary.sensor_stuck, 1);
    assert_eq!(end.summary.sensor_saturated, 0);
}

/// The same freeze at the sensor's full scale is a spool beyond the range (a loop gone
/// unstable), not a stuck sensor: its own count and event, the same latch.
#[test]
fn a_position_frozen_at_full_scale_is_counted_saturated_not_stuck() {
    let mut h = Harness::new();
    h.start(1.0);
    let window = Supervision::default().stuck_params(&timing()).demand_cycles as u64;
    let full_scale_m = crate::relay::spoolbench::SpoolbenchProfile::axis()
        .sensor
        .limit_m;
    for k in 0..=window + 20 {
        h.full_cycle(k, full_scale_m, 2.0);
    }
    let trips = h.events("sensor_saturated");
    assert_eq!(trips.len(), 1, "{trips:?}");
    assert!(trips[0].contains("full scale"), "{}", trips[0]);
    assert!(h.events("sensor_stuck").is_empty());
    let (_, cmd) = *h.pilot_commands().last().unwrap();
    assert!(!cmd.enable, "latched");
    let end = h.finish();
    assert_eq!(
        (end.summary.sensor_stuck, end.summary.sensor_saturated),
        (0, 1)
    );
}

#[test]
fn the_valves_state_and_fault_are_reported_once_per_change() {
    let mut h = Harness::new();
    h.start(1.0);
    h.full_cycle(0, 0.0, 0.0);
    let status = ValveStatus {
        state: ValveState::Fault,
        fault: FaultCode::CommandWatchdog,
        cycle_low: 0,
    };
    h.valve_sends(Message::ValveStatus(status));
    h.valve_sends(Message::ValveStatus(status));
    assert_eq!(
        h.events("fault"),
        vec!["valve Fault (fault CommandWatchdog)".to_owned()]
    );
    assert_eq!(
        h.relay.status().valve,
        Some((ValveState::Fault, "CommandWatchdog"))
    );
}
