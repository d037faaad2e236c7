//! The live feed's decimation, batching, run messages, lagging subscribers and bus load; and
//! a run of two axes: one sample per axis per kept cycle, each axis with its own error window,
//! the loop's timing once per cycle (axis 0's), the axes named at the start.

use super::*;

/// Cycle k of a run with the given error and wake-up latency.
fn push(feed: &mut LiveFeed, k: u64, period_s: f64, err_m: f64, wake_ns: u64) {
    let rec = CycleRecord {
        cycle: k,
        t_s: k as f64 * period_s,
        ref_position_m: 1e-3,
        ref_velocity_m_s: 0.0,
        position_m: 1e-3 + err_m,
        error_m: err_m,
        x2_hat_m_s: f64::NAN,
        x3_hat_m_s2: f64::NAN,
        x4_hat_m_s3: f64::NAN,
        true_disturbance_m_s3: f64::NAN,
        pilot_command_v: 0.5,
        enabled: true,
        stale: false,
        core: None,
        axis: 0,
    };
    feed.push_cycle(&rec, wake_ns, 1000, 0);
}

fn samples_of(rx: &mut broadcast::Receiver<LiveMsg>) -> Vec<LiveSample> {
    let mut out = Vec::new();
    while let Ok(m) = rx.try_recv() {
        if let LiveMsg::Samples { samples } = m {
            out.extend_from_slice(&samples);
        }
    }
    out
}

#[test]
fn decimation_is_the_ceiling_of_rate_over_limit() {
    let hub = LiveHub::new(1000.0);
    assert_eq!(hub.decimation(500.0), 1);
    assert_eq!(hub.decimation(1000.0), 1);
    assert_eq!(hub.decimation(2000.0), 2);
    assert_eq!(hub.decimation(2500.0), 3);
    assert_eq!(hub.decimation(10_000.0), 10);
    assert_eq!(LiveHub::new(f64::NAN).max_rate_hz(), MAX_LIVE_RATE_HZ);
    assert_eq!(LiveHub::new(5000.0).max_rate_hz(), MAX_LIVE_RATE_HZ);
}

#[test]
fn kept_samples_carry_the_peak_of_their_window() {
    let hub = LiveHub::new(1000.0);
    let mut rx = hub.subscribe();
    let rate_hz = 3000.0;
    let mut feed = hub.run_started("r", "C1", 3, rate_hz);
    assert_eq!(feed.decimation(), 3);
    // a single large error and a single late wake-up at cycles no multiple of 3
    let errs: Vec<(u64, f64, u64)> = (0..300u64)
        .map(|k| {
            let e = match k {
                100 => -5e-4,
                _ => 1e-6 * (k % 7) as f64,
            };
            (k, e, if k == 200 { 90_000 } else { 10_000 })
        })
        .collect();
    for &(k, e, w) in &errs {
        push(&mut feed, k, 1.0 / rate_hz, e, w);
    }
    feed.end("completed");
    let got = samples_of(&mut rx);
    assert_eq!(got.len(), 100);
    assert!(got.windows(2).all(|w| w[1].cycle == w[0].cycle + 3));
    // the sample closing each window has that window's largest |error|
    for s in &got {
        let window = errs
            .iter()
            .filter(|(k, _, _)| *k <= s.cycle && *k + 3 > s.cycle)
            .map(|(_, e, _)| *e)
            .fold(0.0_f64, |a: f64, e| if e.abs() > a.abs() { e } else { a });
        assert_eq!(s.error_m, window, "cycle {}", s.cycle);
    }
    // the peaks of the skipped cycles 100 and 200 are not hidden
    let peak = got.iter().find(|s| s.cycle == 102).unwrap();
    assert_eq!(peak.error_m, -5e-4);
    let late = got.iter().find(|s| s.cycle == 201).unwrap();
    assert_eq!(late.wake_latency_us, 90.0);
    // rate of kept samples on the bench clock
    let span = got.last().unwrap().t_s - got[0].t_s;
    assert!((got.len() - 1) as f64 / span <= hub.max_rate_hz() + 1e-9);
}

#[test]
fn gaps_in_cycle_numbers_keep_the_grid() {
    let hub = LiveHub::new(1000.0);
    let mut rx = hub.subscribe();
    let mut feed = hub.run_started("r", "C1", 3, 2000.0);
    for k in [0u64, 1, 3, 5, 6, 9, 10] {
        push(&mut feed, k, 5e-4, 0.0, 0);
    }
    feed.flush();
    let kept: Vec<u64> = samples_of(&mut rx).iter().map(|s| s.cycle).collect();
    assert_eq!(kept, vec![0, 3, 5, 6, 9, 10]);
}

#[test]
fn run_messages_frame_the_samples_and_late_joiners_see_the_run() {
    let hub = LiveHub::new(1000.0);
    assert!(hub.current_run().is_none());
    let mut feed = hub.run_started("name", "C4", 2, 1000.0);
    let mut late = hub.subscribe();
    assert!(matches!(
        hub.current_run(),
        Some(LiveMsg::RunStarted {
            decimation: 1,
            case: 2,
            ..
        })
    ));
    for k in 0..100 {
        push(&mut feed, k, 1e-3, 0.0, 0);
    }
    feed.end("stopped");
    assert!(hub.current_run().is_none());
    let mut n = 0;
    let mut batches = 0;
    let mut ended = false;
    while let Ok(m) = late.try_recv() {
        match m {
            LiveMsg::Samples { samples } => {
                assert!(!ended);
                batches += 1;
                n += samples.len();
            }
            LiveMsg::RunEnded { name, reason } => {
                assert_eq!((name.as_str(), reason.as_str()), ("name", "stopped"));
                ended = true;
            }
            LiveMsg::RunStarted { .. } => panic!("sent before subscribing"),
        }
    }
    assert!(ended);
    assert_eq!(n, 100);
    // 100 ms of bench time in batches of ~25 ms
    assert!((3..=5).contains(&batches), "{batches}");
    let json = serde_json::to_string(&LiveMsg::RunEnded {
        name: "a".into(),
        reason: "b".into(),
    })
    .unwrap();
    assert_eq!(json, r#"{"type":"run_ended","name":"a","reason":"b"}"#);
}

#[test]
fn a_lagging_subscriber_loses_old_batches_without_blocking_the_sender() {
    let hub = LiveHub::new(1000.0);
    let mut rx = hub.subscribe();
    let mut feed = hub.run_started("r", "C1", 3, 1000.0);
    let cycles = 1000 * 10;
    for k in 0..cycles {
        push(&mut feed, k, 1e-3, 0.0, 0);
    }
    feed.end("completed");
    let lost = match rx.try_recv() {
        Err(broadcast::error::TryRecvError::Lagged(n)) => n,
        other => panic!("expected a lag, got {other:?}"),
    };
    hub.note_lagged(lost);
    assert_eq!(hub.lagged_batches(), lost);
    let mut kept = 0;
    while rx.try_recv().is_ok() {
        kept += 1;
    }
    assert_eq!(kept, CHANNEL_CAPACITY);
}

#[test]
fn bus_load_is_bits_over_window_time() {
    let mut m = BusLoadMeter::new(1_000_000, 0.1);
    // 3 frames of 119 bits (11-bit id, 8 bytes) per 1 ms for 100 ms: 35.7 %
    let mut t = 0u64;
    for _ in 0..=100 {
        for _ in 0..3 {
            m.count_bits(t, can_protocol::budget::frame_bits(false, 8));
        }
        t += 1_000_000;
    }
    let expected =
        100.0 * 3.0 * 100.0 * f64::from(can_protocol::budget::frame_bits(false, 8)) / (0.1 * 1e6);
    assert!((m.load_pct() - expected).abs() < 1e-6, "{}", m.load_pct());
}

/// Axis `axis`'s record of cycle `k` with the error `err_m`.
fn rec(axis: u8, k: u64, err_m: f64) -> CycleRecord {
    CycleRecord {
        cycle: k,
        t_s: k as f64 * 5e-4,
        ref_position_m: 1e-3 * f64::from(axis + 1),
        ref_velocity_m_s: 0.0,
        position_m: 1e-3 * f64::from(axis + 1) + err_m,
        error_m: err_m,
        x2_hat_m_s: f64::NAN,
        x3_hat_m_s2: f64::NAN,
        x4_hat_m_s3: f64::NAN,
        true_disturbance_m_s3: f64::NAN,
        pilot_command_v: f64::from(axis) - 0.5,
        enabled: true,
        stale: false,
        core: None,
        axis,
    }
}

fn drain(rx: &mut broadcast::Receiver<LiveMsg>) -> (Vec<LiveMsg>, Vec<LiveSample>) {
    let (mut msgs, mut samples) = (Vec::new(), Vec::new());
    while let Ok(m) = rx.try_recv() {
        if let LiveMsg::Samples { samples: s } = &m {
            samples.extend_from_slice(s);
        }
        msgs.push(m);
    }
    (msgs, samples)
}

#[test]
fn each_axis_gets_its_samples_with_its_own_error_window() {
    let hub = LiveHub::new(1000.0);
    let mut rx = hub.subscribe();
    let names = ["hp".to_owned(), "lp".to_owned()];
    // 2 kHz: one kept cycle in 2
    let mut feed = hub.run_started_axes("two", "C1-pred", 3, 2000.0, &names);
    assert!(matches!(
        hub.current_run(),
        Some(LiveMsg::RunStarted { ref axes, decimation: 2, .. }) if axes == &names
    ));
    // axis 0's errors peak at odd cycles 11, axis 1's at 21; the loop's wake-up at cycle 31
    let err = |axis: u8, k: u64| match (axis, k) {
        (0, 11) => 7e-4,
        (1, 21) => -9e-4,
        (a, k) => 1e-6 * f64::from(a + 1) * (k % 2) as f64,
    };
    for k in 0..400u64 {
        let wake = if k == 31 { 80_000 } else { 10_000 };
        feed.push_cycle(&rec(0, k, err(0, k)), wake, 2_000, k / 100);
        feed.push_axis(&rec(1, k, err(1, k)));
    }
    // a record of an axis the run does not have is left out
    feed.push_axis(&rec(2, 400, 0.0));
    feed.end("completed");
    let (msgs, got) = drain(&mut rx);
    let of =
        |axis: u8| -> Vec<LiveSample> { got.iter().copied().filter(|s| s.axis == axis).collect() };
    let (a0, a1) = (of(0), of(1));
    assert_eq!((a0.len(), a1.len()), (200, 200));
    assert!(got.iter().all(|s| s.axis < 2));
    // the same kept cycles, axis 0 first in each
    for (i, pair) in got.chunks(2).enumerate() {
        assert_eq!((pair[0].axis, pair[1].axis), (0, 1), "pair {i}");
        assert_eq!(pair[0].cycle, pair[1].cycle);
        assert_eq!(pair[0].cycle, 2 * i as u64);
    }
    // each axis's own values and the peak of its own window
    for (axis, samples) in [(0u8, &a0), (1, &a1)] {
        for s in samples.iter() {
            assert_eq!(s.ref_position_m, 1e-3 * f64::from(axis + 1));
            assert_eq!(s.pilot_command_v, f64::from(axis) - 0.5);
            // kept cycle c closes the window c-1..=c (cycle 0 its own)
            let window = (s.cycle.saturating_sub(1)..=s.cycle)
                .map(|k| err(axis, k))
                .fold(f64::NAN, |a: f64, e| {
                    if a.is_nan() || e.abs() > a.abs() {
                        e
                    } else {
                        a
                    }
                });
            assert_eq!(s.error_m, window, "axis {axis} cycle {}", s.cycle);
        }
    }
    assert_eq!(a0.iter().find(|s| s.cycle == 12).unwrap().error_m, 7e-4);
    assert_eq!(a1.iter().find(|s| s.cycle == 22).unwrap().error_m, -9e-4);
    assert_ne!(a1.iter().find(|s| s.cycle == 12).unwrap().error_m, 7e-4);
    // the loop's timing: axis 1's sample carries axis 0's of the same cycle
    for (s0, s1) in a0.iter().zip(&a1) {
        assert_eq!(
            (s0.wake_latency_us, s0.exec_us, s0.overruns_total),
            (s1.wake_latency_us, s1.exec_us, s1.overruns_total)
        );
    }
    assert_eq!(
        a1.iter().find(|s| s.cycle == 32).unwrap().wake_latency_us,
        80.0
    );
    assert_eq!(
        a1.iter().find(|s| s.cycle == 300).unwrap().overruns_total,
        3
    );
    // a batch ends after a cycle's last axis: no cycle is split across two batches
    for m in &msgs {
        if let LiveMsg::Samples { samples } = m {
            assert_eq!(samples.len() % 2, 0, "{}", samples.len());
            assert_eq!(samples[0].axis, 0);
        }
    }
}

#[test]
fn a_one_axis_run_is_announced_with_its_one_axis() {
    let hub = LiveHub::new(1000.0);
    let mut rx = hub.subscribe();
    let mut feed = hub.run_started("one", "C1", 3, 1000.0);
    for k in 0..50 {
        feed.push_cycle(&rec(0, k, 1e-6), 0, 0, 0);
        // a stray further axis in a one-axis run shows nowhere
        feed.push_axis(&rec(1, k, 1e-6));
    }
    feed.end("completed");
    let (msgs, got) = drain(&mut rx);
    let json = serde_json::to_value(&msgs[0]).unwrap();
    assert_eq!(json["type"], "run_started");
    assert_eq!(json["axes"], serde_json::json!(["axis0"]));
    assert_eq!(got.len(), 50);
    assert!(got.iter().all(|s| s.axis == 0));
    let sample = serde_json::to_value(got[0]).unwrap();
    assert_eq!(sample["axis"], 0);
}
