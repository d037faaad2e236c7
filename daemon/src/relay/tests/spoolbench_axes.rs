//! Our own profile with both spools: ValveFeedback2 to the core as two positions, the core's two
//! pilots out as one PilotCommand2, and the relay's supervision on it (a CRC error, a lost
//! frame, a 1-axis frame in a 2-axis run, a stuck sensor on one axis only, a pilot out of range
//! on one axis).

use can_protocol::{PilotCommand2, ValveFeedback2};

use super::super::spoolbench::SpoolbenchProfile;
use super::*;

fn two_spools() -> Harness {
    let mut h = Harness::of(
        SpoolbenchProfile::with_axes(2).unwrap(),
        Supervision::default(),
    );
    let req = RunRequest {
        axes: 2,
        ..request(1.0)
    };
    h.relay.start_run(h.now, req).unwrap();
    h.drain();
    h.answer_config(ConfigResult::Accepted, 1000.0);
    assert!(
        matches!(h.actions.last(), Some(Action::StartCore)),
        "{:?}",
        h.actions
    );
    h.relay.core_started(h.now);
    h.drain();
    h
}

/// The valve's answer to Sync(`k`).
fn feedback2(h: &mut Harness, k: u64, positions_m: [f64; 2]) -> CanFrame {
    let fb = ValveFeedback2::new(k, ValveState::Active, positions_m).unwrap();
    h.valve.encode(&Message::ValveFeedback2(fb)).unwrap()
}

fn command2(k: u64, pilots_v: [f64; 2], positions_m: [f64; 2]) -> Command {
    let mut cmd = command(k, positions_m[0], pilots_v[0]);
    cmd.axes = 2;
    cmd.axis[1].pilot_v = pilots_v[1];
    cmd.axis[1].position_m = positions_m[1];
    cmd
}

/// The 2-axis commands sent, decoded, with their kind.
fn commands2(h: &Harness) -> Vec<(TxKind, PilotCommand2)> {
    h.sent
        .iter()
        .filter_map(|t| match decode_unchecked(&t.frame) {
            Ok((Message::PilotCommand2(c), _)) => Some((t.kind, c)),
            _ => None,
        })
        .collect()
}

#[test]
fn both_spools_travel_in_one_frame_each_way() {
    let mut h = two_spools();
    let axes = h.relay.profile().axes();
    let names: Vec<&str> = axes.as_slice().iter().map(|a| a.name).collect();
    assert_eq!(names, ["spool0", "spool1"]);
    for k in 0..3u64 {
        h.cycle_start(k);
        let y = [1e-3 * k as f64, -2.5e-3];
        let f = feedback2(&mut h, k, y);
        h.frame(f);
        let fb = *h.fed.last().expect("feedback forwarded");
        assert_eq!((fb.cycle, fb.axes, fb.measured), (k, 2, 0b11));
        let sent = ValveFeedback2::new(k, ValveState::Active, y).unwrap();
        assert_eq!(fb.position_of(0), Some(sent.positions_m()[0]));
        assert_eq!(fb.position_of(1), Some(sent.positions_m()[1]));
        h.core_sends(&command2(k, [2.0, -3.0 + k as f64], y));
    }
    let cmds = commands2(&h);
    let cycle: Vec<&(TxKind, PilotCommand2)> = cmds
        .iter()
        .filter(|(kind, _)| matches!(kind, TxKind::Command { .. }))
        .collect();
    assert_eq!(cycle.len(), 3);
    for (k, (_, c)) in cycle.iter().enumerate() {
        let want = PilotCommand2::new(k as u64, true, [2.0, -3.0 + k as f64]).unwrap();
        assert_eq!(*c, want);
        assert_eq!(c.cycle_mod8, k as u8);
    }
    // no 1-axis command went out in the 2-axis run
    assert!(h.pilot_commands().is_empty());
    let end = h.finish();
    assert_eq!(end.summary.rejected_frames, 0);
    // the last frame of the run is the disabled 2-axis command
    let last = commands2(&h).last().copied().unwrap();
    assert_eq!(last.1, PilotCommand2::disabled(last.1.cycle_mod8.into()));
}

#[test]
fn a_corrupt_or_one_axis_feedback_is_rejected_and_a_lost_one_counted() {
    let mut h = two_spools();
    h.cycle_start(0);
    let f = feedback2(&mut h, 0, [0.0, 0.0]);
    h.frame(f);
    assert_eq!(h.fed.len(), 1);
    h.core_sends(&command2(0, [0.0, 0.0], [0.0, 0.0]));
    h.cycle_start(1);
    let good = feedback2(&mut h, 1, [1e-3, 2e-3]);
    let mut data = good.data().to_vec();
    data[6] ^= 0x10; // a bit of the second spool's position
    h.frame(CanFrame::new_data(good.id(), &data).unwrap());
    assert_eq!(h.fed.len(), 1, "a corrupt frame is never handed over");
    h.core_sends(&held(1, 0.0, false, 1));
    // a 1-axis ValveFeedback (a valve configured for one spool): valid, but not this run's
    h.cycle_start(2);
    let one = h.feedback_frame(2, 1e-3);
    h.frame(one);
    assert_eq!(h.fed.len(), 1);
    h.core_sends(&held(2, 0.0, false, 2));
    // cycle 3's frame is lost on the way: its alive counter is skipped
    h.cycle_start(3);
    let _lost = feedback2(&mut h, 3, [0.0, 0.0]);
    h.core_sends(&held(3, 0.0, false, 3));
    h.cycle_start(4);
    let f = feedback2(&mut h, 4, [3e-3, -3e-3]);
    h.frame(f);
    let fb = *h.fed.last().expect("the next good frame is used");
    assert_eq!((fb.cycle, fb.axes, fb.measured), (4, 2, 0b11));
    h.core_sends(&command2(4, [1.0, 1.0], [3e-3, -3e-3]));
    let end = h.finish();
    assert_eq!(end.summary.rejected_frames, 2);
    // cycles 1 and 2 answered (rejected), cycle 3's never came
    assert_eq!(end.summary.lost_frames, 1);
}

#[test]
fn a_late_two_axis_feedback_is_counted_late_not_taken_for_the_next_sync() {
    let mut h = two_spools();
    let y = [1e-3, -2e-3];
    h.cycle_start(0);
    let f = feedback2(&mut h, 0, y);
    h.frame(f);
    h.core_sends(&command2(0, [0.0, 0.0], y));
    // cycle 1's answer arrives after Sync(2) went
    h.cycle_start(1);
    let late = feedback2(&mut h, 1, [5e-3, 5e-3]);
    h.core_sends(&held(1, 0.0, false, 1));
    h.cycle_start(2);
    h.frame(late);
    assert_eq!(
        h.fed.last().unwrap().cycle,
        0,
        "not handed over as cycle 2's"
    );
    let f = feedback2(&mut h, 2, y);
    h.frame(f);
    let fb = *h.fed.last().unwrap();
    let sent = ValveFeedback2::new(2, ValveState::Active, y).unwrap();
    assert_eq!(
        (fb.cycle, fb.position_of(0)),
        (2, Some(sent.positions_m()[0]))
    );
    h.core_sends(&command2(2, [0.0, 0.0], y));
    let end = h.finish();
    assert_eq!((end.summary.late_frames, end.summary.lost_frames), (1, 0));
    assert_eq!(h.events("late_frame").len(), 1);
}

#[test]
fn a_stuck_sensor_on_one_spool_latches_the_whole_valve_safe_naming_the_axis() {
    let mut h = two_spools();
    let window = Supervision::default().stuck_params(&timing()).demand_cycles as u64;
    for k in 0..window + 3 {
        h.cycle_start(k);
        // axis 0 moves, axis 1 stays frozen under a 5 V demand
        let y = [1e-5 * k as f64, 2e-3];
        let f = feedback2(&mut h, k, y);
        h.frame(f);
        h.core_sends(&command2(k, [0.1, 5.0], y));
    }
    let stuck = h.events("sensor_stuck");
    assert_eq!(stuck.len(), 1, "{stuck:?}");
    assert!(stuck[0].starts_with("axis 1: "), "{}", stuck[0]);
    let (_, last) = commands2(&h).last().copied().unwrap();
    assert_eq!((last.enable, last.pilot_raw), (false, [0, 0]));
}

#[test]
fn a_pilot_out_of_range_on_one_axis_sends_the_safe_command_for_both() {
    let mut h = two_spools();
    h.cycle_start(0);
    let f = feedback2(&mut h, 0, [0.0, 0.0]);
    h.frame(f);
    h.core_sends(&command2(0, [1.0, 10.5], [0.0, 0.0]));
    let (kind, c) = commands2(&h).last().copied().unwrap();
    assert_eq!(kind, TxKind::Command { cycle: 0 });
    assert_eq!((c.enable, c.pilot_raw), (false, [0, 0]));
    let refused = h.events("command_refused");
    assert!(refused[0].contains("PilotVoltage1"), "{refused:?}");
}

#[test]
fn our_profile_carries_one_or_two_axes_and_says_so() {
    for axes in [0, 3] {
        let e = SpoolbenchProfile::with_axes(axes).unwrap_err().to_string();
        assert!(e.contains("1 or 2") && e.contains(&axes.to_string()), "{e}");
    }
    assert_eq!(
        SpoolbenchProfile::with_axes(1).unwrap().axes(),
        SpoolbenchProfile::new().axes()
    );
}
