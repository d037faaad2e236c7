//! Each injector on its own, deterministic (seeded generator, explicit clock).

use std::path::Path;
use std::time::{Duration, Instant};

use can_protocol::codec::{DecodeError, Decoder, Encoder, Message, Sync};
use can_protocol::transport::MemoryTransport;
use can_protocol::{CanFrame, CanTransport, Received, ValveFeedback, ValveState};

use super::*;

fn feedback(cycle: u64, position_raw: i32) -> ValveFeedback {
    ValveFeedback {
        cycle_low: cycle as u8,
        state: ValveState::Active,
        position_raw,
    }
}

/// `n` consecutive feedback frames, one per cycle from 0, each sent at its cycle.
fn run(plan: FaultPlan, n: u64) -> (Vec<Verdict>, FaultStats) {
    let mut inj = FaultInjector::new(plan);
    let mut enc = Encoder::new();
    let t0 = Instant::now();
    let out = (0..n)
        .map(|k| {
            inj.set_cycle(k);
            let f = enc
                .encode(&Message::ValveFeedback(feedback(k, k as i32)))
                .unwrap();
            inj.on_send(&f, t0 + Duration::from_millis(k))
        })
        .collect();
    (out, inj.stats())
}

fn dropped(v: &[Verdict]) -> Vec<bool> {
    v.iter().map(|v| matches!(v, Verdict::Drop)).collect()
}

fn sent_frame(v: &Verdict) -> CanFrame {
    match v {
        Verdict::Send(f) | Verdict::Delay { frame: f, .. } => *f,
        Verdict::Drop => panic!("dropped"),
    }
}

#[test]
fn empty_plan_changes_nothing() {
    let plan = FaultPlan::parse("", Path::new("f.toml")).unwrap();
    assert!(plan.is_empty());
    let mut enc = Encoder::new();
    let mut inj = FaultInjector::new(plan);
    for k in 0..50 {
        let f = enc.encode(&Message::ValveFeedback(feedback(k, 3))).unwrap();
        assert_eq!(inj.on_send(&f, Instant::now()), Verdict::Send(f));
    }
    assert_eq!(inj.stats(), FaultStats::default());
}

#[test]
fn unknown_fields_and_bad_values_are_named() {
    let err = FaultPlan::parse("[loss]\nrate = 0.1\nratee = 2\n", Path::new("faults.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("faults.toml"), "{err}");
    assert!(err.contains("ratee"), "{err}");
    assert!(err.contains("line 3"), "{err}");
    for (text, field) in [
        ("[loss]\nrate = 1.5", "faults.loss.rate"),
        ("[loss]\nburst_frames = 0", "faults.loss.burst_frames"),
        ("[skip_alive]\nskip = 15", "faults.skip_alive.skip"),
        ("[silence]\ncycles = 0", "faults.silence.cycles"),
        ("[noise]\nstd_m = -1e-6", "faults.noise.std_m"),
        ("[delay]\ndelay_us = 5000000", "faults.delay.delay_us"),
        ("[foreign]\nid = 0x181", "faults.foreign.id"),
        ("[foreign]\nid = 0x800", "faults.foreign.id"),
    ] {
        let err = FaultPlan::parse(text, Path::new("f.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains(field), "{text}: {err}");
    }
    let err = FaultPlan::parse("[crash]\nmode = \"explode\"", Path::new("f.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("explode") && err.contains("kill"), "{err}");
}

#[test]
fn random_loss_follows_its_rate_and_its_seed() {
    let n = 20_000;
    let plan = |seed| FaultPlan {
        seed,
        loss: Some(LossFault {
            rate: 0.2,
            ..Default::default()
        }),
        ..Default::default()
    };
    let (a, stats) = run(plan(7), n);
    let lost = dropped(&a).iter().filter(|&&d| d).count() as f64;
    // binomial: mean n p, sd sqrt(n p (1-p)); 5 sd
    let (mean, sd) = (n as f64 * 0.2, (n as f64 * 0.2 * 0.8).sqrt());
    assert!((lost - mean).abs() < 5.0 * sd, "lost {lost} of {n}");
    assert_eq!(stats.lost_random as f64, lost);
    assert_eq!(stats.lost_burst, 0);
    let (b, _) = run(plan(7), n);
    assert_eq!(dropped(&a), dropped(&b), "same seed, same losses");
    let (c, _) = run(plan(8), n);
    assert_ne!(dropped(&a), dropped(&c), "another seed, other losses");
}

#[test]
fn bursts_lose_consecutive_frames() {
    let plan = FaultPlan {
        seed: 3,
        loss: Some(LossFault {
            burst_rate: 0.01,
            burst_frames: 6,
            ..Default::default()
        }),
        ..Default::default()
    };
    let (v, stats) = run(plan, 20_000);
    let d = dropped(&v);
    assert!(stats.bursts > 50, "{stats:?}");
    assert_eq!(stats.lost_burst, d.iter().filter(|&&x| x).count() as u64);
    // every maximal run of losses is a whole number of bursts (bursts may chain)
    let mut runs = vec![];
    let mut len = 0;
    for &x in &d {
        if x {
            len += 1;
        } else if len > 0 {
            runs.push(len);
            len = 0;
        }
    }
    assert!(!runs.is_empty());
    assert!(runs.iter().all(|r| r % 6 == 0), "{runs:?}");
}

#[test]
fn windows_bound_the_fault_in_cycles() {
    let plan = FaultPlan {
        loss: Some(LossFault {
            from_cycle: 10,
            cycles: Some(5),
            rate: 1.0,
            ..Default::default()
        }),
        ..Default::default()
    };
    let (v, _) = run(plan, 30);
    let expect: Vec<bool> = (0..30).map(|k| (10..15).contains(&k)).collect();
    assert_eq!(dropped(&v), expect);
}

#[test]
fn silence_drops_everything_in_its_window_and_only_there() {
    let plan = FaultPlan {
        silence: Some(SilenceFault {
            from_cycle: 100,
            cycles: Some(50),
            ..Default::default()
        }),
        ..Default::default()
    };
    let (v, stats) = run(plan, 300);
    let d = dropped(&v);
    assert!(d[100..150].iter().all(|&x| x));
    assert!(d[..100].iter().chain(&d[150..]).all(|&x| !x));
    assert_eq!(stats.silenced, 50);
}

#[test]
fn targets_pick_the_message() {
    let plan = FaultPlan {
        silence: Some(SilenceFault {
            target: Target::Feedback,
            ..Default::default()
        }),
        ..Default::default()
    };
    let mut inj = FaultInjector::new(plan);
    let mut enc = Encoder::new();
    let fb = enc.encode(&Message::ValveFeedback(feedback(0, 1))).unwrap();
    let st = enc
        .encode(&Message::ValveStatus(can_protocol::ValveStatus {
            state: ValveState::Active,
            fault: can_protocol::FaultCode::None,
            cycle_low: 0,
        }))
        .unwrap();
    assert_eq!(inj.on_send(&fb, Instant::now()), Verdict::Drop);
    assert_eq!(inj.on_send(&st, Instant::now()), Verdict::Send(st));
}

#[test]
fn delay_and_jitter_are_bounded_and_keep_the_order() {
    let plan = FaultPlan {
        seed: 11,
        delay: Some(DelayFault {
            cycles: Some(1000),
            delay_us: 500,
            jitter_us: 2000,
            ..Default::default()
        }),
        ..Default::default()
    };
    let mut inj = FaultInjector::new(plan);
    let mut enc = Encoder::new();
    let t0 = Instant::now();
    let mut last = t0;
    let mut added = vec![];
    for k in 0..1001u64 {
        inj.set_cycle(k);
        let now = t0 + Duration::from_millis(k);
        let f = enc.encode(&Message::ValveFeedback(feedback(k, 0))).unwrap();
        match inj.on_send(&f, now) {
            Verdict::Delay { frame, at } if k < 1000 => {
                assert_eq!(frame, f, "a delayed frame is not altered");
                assert!(at >= last, "order kept");
                assert!(at >= now + Duration::from_micros(500));
                last = at;
                added.push((at - now).as_micros());
            }
            other if k == 1000 => {
                // past the window: sent at once, or behind the last delayed frame
                if let Verdict::Delay { at, .. } = other {
                    assert!(at <= now + Duration::from_micros(2500));
                }
            }
            other => panic!("cycle {k}: {other:?}"),
        }
    }
    assert_eq!(inj.stats().delayed, 1000);
    // jitter within [0, 2000) us on top of 500, except where a frame queued behind an earlier one
    let own: Vec<_> = added.iter().filter(|&&us| us < 2500).collect();
    assert!(own.len() > 900, "{}", own.len());
    let spread = own.iter().copied().max().unwrap() - own.iter().copied().min().unwrap();
    assert!(spread > 1500, "jitter spread {spread} us");
}

#[test]
fn corrupted_crc_is_rejected_by_the_bench_decoder() {
    let plan = FaultPlan {
        corrupt_crc: Some(RateFault {
            from_cycle: 3,
            cycles: Some(1),
            ..Default::default()
        }),
        ..Default::default()
    };
    let (v, stats) = run(plan, 6);
    let mut dec = Decoder::new();
    for (k, verdict) in v.iter().enumerate() {
        let r = dec.decode(&sent_frame(verdict));
        if k == 3 {
            assert!(matches!(r, Err(DecodeError::BadCrc { .. })), "{r:?}");
        } else if k == 4 {
            // the checker never saw cycle 3's counter: one frame lost, value still delivered
            assert!(
                matches!(r, Err(DecodeError::SkippedCounter { lost: 1, .. })),
                "{r:?}"
            );
        } else {
            assert!(r.is_ok(), "cycle {k}: {r:?}");
        }
    }
    assert_eq!(stats.crc_corrupted, 1);
}

#[test]
fn foreign_frames_follow_hit_frames_in_their_window_and_decode_as_unknown() {
    let plan = FaultPlan::parse(
        "[foreign]\nid = 0x123\ntarget = \"feedback\"\nfrom_cycle = 2\ncycles = 3\n",
        Path::new("f.toml"),
    )
    .unwrap();
    let mut inj = FaultInjector::new(plan);
    let mut enc = Encoder::new();
    let mut dec = Decoder::new();
    let mut foreign = vec![];
    for k in 0..8 {
        inj.set_cycle(k);
        let f = enc.encode(&Message::ValveFeedback(feedback(k, 1))).unwrap();
        if let Some(other) = inj.foreign_after(&f) {
            assert!(matches!(
                dec.decode(&other),
                Err(DecodeError::UnknownId { id: 0x123, .. })
            ));
            foreign.push(k);
        }
    }
    assert_eq!(foreign, vec![2, 3, 4]);
    assert_eq!(inj.stats().foreign_sent, 3);
}

#[test]
fn repeated_alive_counter_is_one_repeat_then_in_sequence() {
    let plan = FaultPlan {
        repeat_alive: Some(RateFault {
            from_cycle: 20,
            cycles: Some(1),
            ..Default::default()
        }),
        ..Default::default()
    };
    let (v, stats) = run(plan, 40);
    let mut dec = Decoder::new();
    for (k, verdict) in v.iter().enumerate() {
        let r = dec.decode(&sent_frame(verdict));
        if k == 20 {
            assert!(
                matches!(r, Err(DecodeError::RepeatedCounter { .. })),
                "{r:?}"
            );
        } else {
            assert!(r.is_ok(), "cycle {k}: {r:?}");
        }
    }
    assert_eq!(stats.alive_repeated, 1);
}

#[test]
fn skipped_alive_counter_reports_the_skip_then_in_sequence() {
    let plan = FaultPlan {
        skip_alive: Some(SkipAliveFault {
            from_cycle: 5,
            cycles: Some(1),
            skip: 4,
            ..Default::default()
        }),
        ..Default::default()
    };
    let (v, stats) = run(plan, 40);
    let mut dec = Decoder::new();
    for (k, verdict) in v.iter().enumerate() {
        let r = dec.decode(&sent_frame(verdict));
        if k == 5 {
            assert!(
                matches!(r, Err(DecodeError::SkippedCounter { lost: 4, .. })),
                "{r:?}"
            );
        } else {
            assert!(r.is_ok(), "cycle {k}: {r:?}");
        }
    }
    assert_eq!(stats.alive_skipped, 1);
}

#[test]
fn stuck_lvdt_freezes_from_its_cycle_and_recovers_after() {
    let plan = FaultPlan {
        stuck_lvdt: Some(StuckLvdtFault {
            from_cycle: 10,
            cycles: Some(20),
            axis: 0,
        })
        .into(),
        ..Default::default()
    };
    let mut vf = ValveFaults::new(plan);
    let out: Vec<i32> = (0..40u64)
        .map(|k| {
            let mut fb = feedback(k, 100 * k as i32);
            vf.apply_feedback(k, &mut fb);
            fb.position_raw
        })
        .collect();
    for (k, &raw) in out.iter().enumerate() {
        let expect = if (10..30).contains(&k) {
            1000
        } else {
            100 * k as i32
        };
        assert_eq!(raw, expect, "cycle {k}");
    }
    assert_eq!(vf.stats().lvdt_stuck, 20);
}

#[test]
fn a_valve_fault_acts_on_the_spool_it_names_only() {
    let plan = FaultPlan::parse(
        "[stuck_lvdt]\nfrom_cycle = 5\naxis = 1\n[noise]\nstd_m = 1e-5\naxis = 0\n",
        Path::new("f"),
    )
    .unwrap();
    let mut vf = ValveFaults::new(plan);
    let mut noisy = 0;
    for k in 0..20u64 {
        let clean = [100 * k as i32, -50 * k as i32];
        let mut raw = clean;
        vf.apply_positions(k, &mut raw);
        // spool 1's LVDT frozen at its reading of cycle 5, spool 0 reads on (noisy)
        let expect_1 = if k >= 5 { -250 } else { clean[1] };
        assert_eq!(raw[1], expect_1, "cycle {k}");
        noisy += u64::from(raw[0] != clean[0]);
    }
    assert!(noisy > 10, "{noisy} noisy readings of spool 0");
    let st = vf.stats();
    assert_eq!((st.lvdt_stuck, st.noisy), (15, 20));
    assert_eq!(
        st.by_axis,
        [
            SpoolFaultStats {
                lvdt_stuck: 0,
                noisy: 20
            },
            SpoolFaultStats {
                lvdt_stuck: 15,
                noisy: 0
            }
        ]
    );
    // a plan without `axis` is axis 0's; a spool the valve lacks is an error naming the field
    let plain = FaultPlan::parse("[stuck_lvdt]\nfrom_cycle = 5\n", Path::new("f")).unwrap();
    assert_eq!(plain.stuck_lvdt.first().map(|s| s.axis), Some(0));
    plain.validate_axes(1).unwrap();
    let e = plan.validate_axes(1).unwrap_err().to_string();
    assert!(e.contains("faults.stuck_lvdt.axis"), "{e}");
    plan.validate_axes(2).unwrap();
}

#[test]
fn extra_noise_has_its_standard_deviation() {
    let std_m = 2e-6;
    let plan = FaultPlan {
        seed: 5,
        noise: Some(NoiseFault {
            std_m,
            ..Default::default()
        })
        .into(),
        ..Default::default()
    };
    let mut vf = ValveFaults::new(plan);
    let n = 20_000;
    let errs: Vec<f64> = (0..n)
        .map(|k| {
            let mut fb = feedback(k, 1234);
            vf.apply_feedback(k, &mut fb);
            f64::from(fb.position_raw - 1234) * can_protocol::scale::POSITION_LSB_M
        })
        .collect();
    let mean = errs.iter().sum::<f64>() / n as f64;
    let var = errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    // sd of the sample sd ~ sigma / sqrt(2n): 0.5 %; quantisation (0.1 um on 2 um) adds < 0.1 %
    assert!((var.sqrt() / std_m - 1.0).abs() < 0.03, "sd {}", var.sqrt());
    assert!(mean.abs() < 5.0 * std_m / (n as f64).sqrt(), "mean {mean}");
    assert_eq!(vf.stats().noisy, n);
}

#[test]
fn crash_is_due_from_its_cycle_on() {
    let plan =
        FaultPlan::parse("[crash]\nat_cycle = 250\nmode = \"exit\"", Path::new("f")).unwrap();
    let vf = ValveFaults::new(plan);
    assert_eq!(vf.crash_due(249), None);
    assert_eq!(vf.crash_due(250).map(|c| c.mode), Some(CrashMode::Exit));
    assert_eq!(vf.crash_due(251).map(|c| c.at_cycle), Some(250));
}

#[tokio::test]
async fn faulty_transport_follows_the_syncs_and_releases_delayed_frames_in_order() {
    let (bench, valve) = MemoryTransport::pair();
    let (mut bench, valve) = (bench, valve);
    let plan = FaultPlan {
        silence: Some(SilenceFault {
            from_cycle: 2,
            cycles: Some(1),
            ..Default::default()
        }),
        delay: Some(DelayFault {
            from_cycle: 3,
            cycles: Some(1),
            delay_us: 3000,
            ..Default::default()
        }),
        ..Default::default()
    };
    let mut valve = FaultyTransport::new(valve, plan);
    let mut bench_enc = Encoder::new();
    let mut valve_enc = Encoder::new();
    let mut got = vec![];
    for k in 0..5u32 {
        let sync = bench_enc.encode(&Message::Sync(Sync { cycle: k })).unwrap();
        bench.send(&sync).await.unwrap();
        let r = valve.recv().await.unwrap();
        assert!(matches!(r, Received::Frame { frame, .. } if frame == sync));
        let fb = valve_enc
            .encode(&Message::ValveFeedback(feedback(u64::from(k), k as i32)))
            .unwrap();
        valve.send(&fb).await.unwrap();
        if k == 3 {
            assert_eq!(valve.pending(), 1, "cycle 3's feedback is held back");
        }
    }
    // cycle 4's feedback queued behind cycle 3's; the valve's recv releases them
    let _ = tokio::time::timeout(Duration::from_millis(50), valve.recv()).await;
    assert_eq!(valve.pending(), 0);
    while let Ok(Ok(Received::Frame { frame, .. })) =
        tokio::time::timeout(Duration::from_millis(20), bench.recv()).await
    {
        let (msg, _) = can_protocol::decode_unchecked(&frame).unwrap();
        got.push(msg.cycle_low());
    }
    assert_eq!(
        got,
        vec![0, 1, 3, 4],
        "cycle 2 silenced, 3 and 4 late but in order"
    );
    assert_eq!(valve.stats().silenced, 1);
    assert_eq!(valve.stats().delayed, 1);
}
