//! The run's life: the device's bring-up (ready, refused, silent), the core started, lost, hung,
//! exited early or silent, stop, the timers, and the verdict.

use can_protocol::ConfigResult;
use mcap_log::Verdict;

use super::super::lifecycle::{CoreEvent, FINAL_STATS_GRACE_NS};
use super::super::spoolbench::{CONFIG_ANSWER_TIMEOUT_NS, CONFIG_ATTEMPTS};
use super::super::{Action, CoreSignal, EndReason, StartError};
use super::*;

fn kills(h: &Harness) -> usize {
    h.actions
        .iter()
        .filter(|a| **a == Action::SignalCore(CoreSignal::Kill))
        .count()
}

/// A run of `n` cycles that tracks its reference exactly from cycle 0.
fn clean_cycles(h: &mut Harness, n: u64) {
    for k in 0..n {
        h.full_cycle(k, REF_M, 0.1);
    }
}

#[test]
fn a_clean_run_passes_and_its_end_is_the_last_frame_sent() {
    let mut h = Harness::new();
    h.start(0.2);
    assert!(h.relay.is_busy());
    clean_cycles(&mut h, 200);
    let end = h.finish();
    assert_eq!(
        (end.reason.clone(), end.started),
        (EndReason::Completed, true)
    );
    assert_eq!(end.summary.verdict, Verdict::Pass);
    assert_eq!(
        (end.summary.cycles_logged, end.summary.cycles_expected),
        (200, 200)
    );
    assert_eq!(end.result.summary.rate_hz, 1000.0);
    // the safe command that ends the run went out before the run was summarised
    assert_eq!(h.sent.last().unwrap().kind, TxKind::Final);
    assert_eq!(
        h.events("run_stop"),
        vec!["run ended: completed".to_owned()]
    );
    assert!(!h.relay.is_busy());
    assert_eq!(h.relay.status().runs_completed, 1);
}

#[test]
fn missed_or_missing_cycles_are_inconclusive_and_an_unstable_loop_fails() {
    let mut h = Harness::new();
    h.start(0.2);
    clean_cycles(&mut h, 199);
    assert_eq!(
        h.finish().summary.verdict,
        Verdict::Inconclusive,
        "one cycle short"
    );
    let mut h = Harness::new();
    h.start(0.2);
    clean_cycles(&mut h, 200);
    h.core_sends(&Command {
        run_id: RUN_ID,
        flags: command_flags::FINAL,
        ..Command::SAFE
    });
    let mut st = stats(true);
    st.stats.missed_feedback = 1;
    h.relay.on_stats(h.now, &st);
    h.drain();
    let end = h.run_end();
    assert_eq!(
        end.summary.verdict,
        Verdict::Inconclusive,
        "a missed feedback"
    );
    assert_eq!(end.summary.missed_feedback, 1);
    let mut h = Harness::new();
    h.start(0.2);
    for k in 0..200 {
        h.full_cycle(k, 3.0 * REF_M, 0.1);
    }
    assert_eq!(h.finish().summary.verdict, Verdict::Fail);
}

#[test]
fn the_run_waits_for_the_device_and_the_disabled_command_comes_first() {
    let mut h = Harness::new();
    h.start_bring_up(1.0);
    assert!(
        !h.actions.contains(&Action::StartCore),
        "no core before the device is ready"
    );
    assert!(h.relay.poll_timeout().is_some(), "the answer is due");
    h.answer_config(ConfigResult::Accepted, 1000.0);
    assert_eq!(h.actions, vec![Action::StartCore]);
    let (kind, cmd) = *h.pilot_commands().last().unwrap();
    assert_eq!((kind, cmd.enable, cmd.pilot_raw), (TxKind::Safe, false, 0));
    assert_eq!(
        h.events("device_ready"),
        vec!["device ready (spoolbench profile) for the run's 1000 Hz".to_owned()]
    );
    assert!(matches!(
        h.relay.start_run(h.now, request(1.0)),
        Err(StartError::Busy(name)) if name == "unit"
    ));
}

#[test]
fn a_valve_fixed_at_another_rate_ends_the_run_before_it_starts_naming_both_rates() {
    let mut h = Harness::new();
    h.start_bring_up(1.0);
    h.answer_config(ConfigResult::FixedRate, 2000.0);
    assert!(!h.actions.contains(&Action::StartCore));
    let end = h.run_end();
    assert!(!end.started);
    let text = end.reason.to_string();
    assert!(text.starts_with("error: the device is not ready"), "{text}");
    assert!(
        text.contains("2000 Hz") && text.contains("1000 Hz"),
        "{text}"
    );
    assert_eq!(end.summary.verdict, Verdict::Error);
    assert_eq!(h.events("device_not_ready").len(), 1);
    assert_eq!(h.relay.status().runs_completed, 0);
}

#[test]
fn a_silent_valve_is_asked_again_then_the_start_fails() {
    let mut h = Harness::new();
    h.start_bring_up(1.0);
    let configs = |h: &Harness| {
        h.sent
            .iter()
            .filter(|t| matches!(decode_unchecked(&t.frame), Ok((Message::CycleConfig(_), _))))
            .count()
    };
    for _ in 0..CONFIG_ATTEMPTS {
        let due = h.relay.poll_timeout().unwrap();
        h.now = due;
        h.relay.on_timeout(h.now);
        h.drain();
    }
    assert_eq!(configs(&h), CONFIG_ATTEMPTS as usize);
    assert_eq!(
        h.now,
        1_000_000_000 + u64::from(CONFIG_ATTEMPTS) * CONFIG_ANSWER_TIMEOUT_NS
    );
    let end = h.run_end();
    assert!(
        end.reason
            .to_string()
            .contains("no answer to CycleConfig (1000 Hz)"),
        "{:?}",
        end.reason
    );
}

#[test]
fn a_core_that_dies_or_hangs_while_cycling_is_lost() {
    for (event, hung) in [
        (CoreEvent::Died, false),
        (
            CoreEvent::Silent {
                silent_for_ms: 300,
                alive: true,
            },
            true,
        ),
    ] {
        let mut h = Harness::new();
        h.start(1.0);
        clean_cycles(&mut h, 5);
        h.relay.on_core(h.now, event);
        h.drain();
        let end = h.run_end();
        assert!(
            matches!(end.reason, EndReason::CoreLost(_)),
            "{:?}",
            end.reason
        );
        assert!(end.result.core_lost);
        assert_eq!(end.summary.verdict, Verdict::Error);
        // killed: at once when it hangs, and as the run ends (it has not exited)
        assert_eq!(kills(&h), if hung { 2 } else { 1 }, "{event:?}");
    }
}

#[test]
fn a_core_silent_before_its_first_cycle_is_starting_and_the_start_timeout_ends_it() {
    let mut h = Harness::new();
    h.start(1.0);
    h.relay.on_core(
        h.now,
        CoreEvent::Silent {
            silent_for_ms: 300,
            alive: false,
        },
    );
    h.drain();
    assert!(h.relay.is_busy());
    let due = h.relay.poll_timeout().unwrap();
    assert_eq!(
        due,
        h.now + Supervision::default().start_timeout_ms * 1_000_000 + 1
    );
    h.now = due;
    h.relay.on_timeout(h.now);
    h.drain();
    let end = h.run_end();
    assert_eq!(
        end.reason,
        EndReason::Error("the core did not start".into())
    );
    assert_eq!(
        h.events("core_lost"),
        vec!["the core sent no cycle within 10000 ms".to_owned()]
    );
    assert!(kills(&h) >= 1);
}

#[test]
fn a_core_that_exits_early_is_an_error_and_one_that_exits_after_its_final_command_completes() {
    let mut h = Harness::new();
    h.start(1.0);
    h.relay.on_core(
        h.now,
        CoreEvent::Exited {
            run: "unit",
            how: "exit status 2",
        },
    );
    h.drain();
    assert_eq!(
        h.run_end().reason.to_string(),
        "error: the core exited before the end of its run (exit status 2)"
    );
    assert_eq!(kills(&h), 0, "it is gone already");
    let mut h = Harness::new();
    h.start(1.0);
    clean_cycles(&mut h, 3);
    // another run's core is none of this run's business
    h.relay.on_core(
        h.now,
        CoreEvent::Exited {
            run: "other",
            how: "exit status 0",
        },
    );
    h.core_sends(&Command {
        run_id: RUN_ID,
        flags: command_flags::FINAL,
        ..Command::SAFE
    });
    assert!(h.relay.is_busy());
    h.relay.on_core(
        h.now,
        CoreEvent::Exited {
            run: "unit",
            how: "exit status 0",
        },
    );
    h.drain();
    assert_eq!(h.run_end().reason, EndReason::Completed);
}

#[test]
fn final_statistics_that_never_come_end_the_run_after_the_grace() {
    let mut h = Harness::new();
    h.start(1.0);
    clean_cycles(&mut h, 3);
    h.core_sends(&Command {
        run_id: RUN_ID,
        flags: command_flags::FINAL,
        ..Command::SAFE
    });
    let final_at = h.now;
    assert_eq!(
        h.relay.poll_timeout(),
        Some(final_at + FINAL_STATS_GRACE_NS + 1)
    );
    h.now = final_at + FINAL_STATS_GRACE_NS;
    h.relay.on_timeout(h.now);
    assert!(h.relay.is_busy(), "not yet");
    h.now += 1;
    h.relay.on_timeout(h.now);
    h.drain();
    assert_eq!(h.run_end().reason, EndReason::CompletedWithoutStats);
}

#[test]
fn a_silent_valve_is_reported_lost_once_and_back_when_it_answers() {
    let mut h = Harness::new();
    h.start(1.0);
    clean_cycles(&mut h, 3);
    // the last frame from the valve: cycle 2's feedback, before the core's command
    let heard = h.now - 1_000;
    let silence_ns = Supervision::default().valve_silence_ms * 1_000_000;
    assert_eq!(h.relay.poll_timeout(), Some(heard + silence_ns + 1));
    h.now = heard + silence_ns + 1;
    h.relay.on_timeout(h.now);
    h.now += 50_000_000;
    h.relay.on_timeout(h.now);
    h.drain();
    assert_eq!(
        h.events("valve_lost"),
        vec!["no frame from the valve for 200 ms".to_owned()]
    );
    h.full_cycle(3, REF_M, 0.1);
    assert_eq!(h.events("valve_back").len(), 1);
    // the result says whether the valve is lost at the end
    assert!(!h.finish().result.valve_lost);
}

#[test]
fn a_stop_asks_the_core_to_end_cleanly_and_one_during_bring_up_ends_the_run() {
    let mut h = Harness::new();
    h.start(1.0);
    clean_cycles(&mut h, 3);
    assert_eq!(h.relay.stop(h.now).as_deref(), Some("unit"));
    h.drain();
    assert!(h
        .actions
        .contains(&Action::SignalCore(CoreSignal::Terminate)));
    assert_eq!(h.finish().reason, EndReason::Stopped);
    let mut h = Harness::new();
    h.start_bring_up(1.0);
    h.relay.stop(h.now);
    h.drain();
    let end = h.run_end();
    assert_eq!((end.reason, end.started), (EndReason::Stopped, false));
    assert_eq!(h.relay.stop(h.now), None);
}

#[test]
fn datagrams_from_strangers_are_counted_from_the_runs_start() {
    let mut h = Harness::new();
    h.relay.on_foreign_datagrams(h.now, 7);
    h.start(1.0);
    h.relay.on_foreign_datagrams(h.now, 7);
    h.relay.on_foreign_datagrams(h.now, 9);
    h.relay.on_foreign_datagrams(h.now, 12);
    h.drain();
    assert_eq!(h.events("foreign_datagrams").len(), 1);
    assert_eq!(h.finish().result.foreign_datagrams, 5);
}

#[test]
fn a_run_that_overruns_its_duration_is_ended_and_its_core_killed() {
    let mut h = Harness::new();
    h.start(0.5);
    clean_cycles(&mut h, 2);
    let s = Supervision::default();
    // the valve keeps answering (a heartbeat), the core keeps cycling: only the overtime ends it
    let limit =
        500_000_000 + s.start_timeout_ms * 1_000_000 + super::super::lifecycle::RUN_OVERTIME_NS;
    let started = h.now - 2 * T_NS;
    let mut t = h.now;
    while t < started + limit + 2_000_000_000 && h.relay.is_busy() {
        t += 100_000_000;
        h.now = t;
        h.valve_sends(Message::ValveStatus(can_protocol::ValveStatus {
            state: can_protocol::ValveState::Active,
            fault: can_protocol::FaultCode::None,
            cycle_low: 0,
        }));
        h.relay.on_timeout(h.now);
        h.drain();
    }
    let end = h.run_end();
    assert_eq!(
        end.reason,
        EndReason::Error("the run overran its duration".into())
    );
    assert!(end.result.core_lost && kills(&h) >= 1);
}
