//! A synthetic run for the MCAP log tests: case-3-like tracking with a deterministic "error",
//! frames, timing, histograms and events, and the metrics computed directly from it.
#![allow(dead_code)]

use std::path::PathBuf;

use analysis::{Metrics, MetricsAccumulator};
use ipc_contract::DurationHistogram;
use mcap_log::{
    ClockAnchor, CycleRecord, Direction, EventCode, EventLevel, EventRecord, FrameFlags,
    FrameRecord, HistogramKind, HistogramRecord, HopStamps, RunInfo, RunLog, RunMetadata,
    RunSummary, TimingRecord, Verdict,
};

/// Frequency of the paper's disturbance d2 = 18000 sin(3.14 t): the paper writes 3.14, not pi.
#[allow(clippy::approx_constant)]
const DIST_FREQ_RAD_S: f64 = 3.14;

/// A fresh path under cargo's per-target temp dir (removed first if left by an earlier run).
pub fn temp_path(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("mcap_log_tests");
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(format!("{name}-{}.mcap", std::process::id()));
    let _ = std::fs::remove_file(&path);
    path
}

/// Small deterministic generator so that the data is not trivially regular.
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }
    pub fn next_u8(&mut self) -> u8 {
        (self.next_f64().to_bits() >> 7) as u8
    }
}

pub struct SyntheticRun {
    pub meta: RunMetadata,
    pub cycles: Vec<CycleRecord>,
    pub timing: Vec<TimingRecord>,
    pub histograms: Vec<HistogramRecord>,
    pub frames: Vec<FrameRecord>,
    pub events: Vec<EventRecord>,
    pub metrics: Metrics,
    pub summary: RunSummary,
}

pub fn metadata(rate_hz: f64, duration_s: f64) -> RunMetadata {
    let timing = timing::RunTiming::new(rate_hz).expect("a rate of the bench");
    let mut meta = RunMetadata::new(RunInfo::new("synthetic", 3, "C1", &timing, 1.0, duration_s));
    // A fixed anchor keeps the expected stamps computable in the tests.
    meta.clock = ClockAnchor {
        cycle0_monotonic_ns: 5_000_000_000,
        cycle0_unix_ns: 1_765_000_000_123_456_789,
    };
    meta.config_toml = "[bench]\nrate_hz = 1000.0\ntransport = \"udp\"\n".to_owned();
    meta.controller_params = serde_json::json!({
        "name": "C1",
        "observer": { "omega_o_rad_s": 2500.0, "omega_i_rad_s": 0.1 + 0.2 },
        "gains": [1.5e3, 2.0, -3.25e-7]
    });
    meta.plant_params = serde_json::json!({ "mass_kg": 1.05, "area_m2": 4e-4 });
    meta.extra
        .insert("transport".to_owned(), "udp:127.0.0.1:4700".to_owned());
    meta
}

/// Builds a run of `duration_s` at `rate_hz`: three frames per cycle (SYNC tx, feedback rx,
/// command tx), a timing record every 10 cycles, histograms every 500, events now and then.
pub fn synthetic_run(rate_hz: f64, duration_s: f64) -> SyntheticRun {
    let meta = metadata(rate_hz, duration_s);
    let timing = timing::RunTiming::new(rate_hz).expect("a rate of the bench");
    let period_ns = meta.run.period_ns;
    let n = meta.run.cycles;
    let mut rng = Lcg(42);
    let mut acc = MetricsAccumulator::new(meta.run.transient_s);
    let mut run = SyntheticRun {
        meta,
        cycles: Vec::new(),
        timing: Vec::new(),
        histograms: Vec::new(),
        frames: Vec::new(),
        events: Vec::new(),
        metrics: MetricsAccumulator::new(0.0).finish(),
        summary: RunSummary {
            metrics: MetricsAccumulator::new(0.0).finish(),
            verdict: Verdict::Pass,
            end_reason: "completed".to_owned(),
            lost_frames: 0,
            late_frames: 0,
            rejected_frames: 0,
            overruns: 0,
            missed_feedback: 0,
            cycles_expected: n,
            cycles_logged: n,
            foreign_frames: 3,
            sensor_stuck: 1,
            sensor_saturated: 2,
            alive_mismatches: 2,
            refused_commands: 1,
            triggers_sent: 5,
            missed_triggers_unsent: 1,
            missed_core_late: 2,
            missed_feedback_rejected: 3,
            missed_feedback_missing: 4,
            missed_at_end: 6,
            waits: mcap_log::HotPathWaits {
                core_spun: 7,
                core_blocked: 8,
                daemon_spun: 9,
                daemon_blocked: 10,
            },
        },
    };
    let mut wake_hist = DurationHistogram::new();
    let mut overruns = 0;
    let mut missed = 0;
    let mut late = 0;
    for k in 0..n {
        let t_s = timing.t_s(k);
        let t_mono = 5_000_000_000 + k * period_ns;
        let r = 0.006 * (1.57 * t_s).sin();
        let y = r + 2e-6 * rng.next_f64() + 1e-5 * (-t_s * 20.0).exp();
        let d = 18_000.0 * (DIST_FREQ_RAD_S * t_s).sin();
        let stale = k % 997 == 500;
        // A missed feedback: the core reports no position for the cycle (as `Command` does).
        let y = if stale { f64::NAN } else { y };
        let c = CycleRecord {
            cycle: k,
            t_s,
            ref_position_m: r,
            ref_velocity_m_s: 0.006 * 1.57 * (1.57 * t_s).cos(),
            position_m: y,
            error_m: y - r,
            x2_hat_m_s: 0.01 * rng.next_f64(),
            x3_hat_m_s2: if k == 0 { f64::NAN } else { rng.next_f64() },
            x4_hat_m_s3: d * (1.0 + 0.01 * rng.next_f64()),
            true_disturbance_m_s3: d,
            pilot_command_v: 10.0 * rng.next_f64(),
            enabled: k > 3,
            stale,
            core: Some(mcap_log::CoreCycle {
                flags: u32::from(stale),
                skipped_total: k / 1000,
                consecutive_missed: u32::from(stale),
            }),
            axis: 0,
        };
        // The documented rule: a cycle without a measurement stays out of the metrics.
        if !(c.stale && c.position_m.is_nan()) {
            acc.push(c.t_s, c.ref_position_m, c.position_m, c.disturbance_pair());
        }
        run.cycles.push(c);
        if stale {
            missed += 1;
        }

        let payload: Vec<u8> = (0..8).map(|_| rng.next_u8()).collect();
        run.frames.push(
            FrameRecord::new(
                t_mono,
                Direction::Tx,
                0x080,
                FrameFlags::default(),
                1,
                &[k as u8],
            )
            .unwrap(),
        );
        run.frames.push(
            FrameRecord::new(
                t_mono + 180_000,
                Direction::Rx,
                0x18FF_0102,
                FrameFlags {
                    extended: true,
                    ..Default::default()
                },
                8,
                &payload,
            )
            .unwrap(),
        );
        // An FD frame with a 12-byte payload (DLC code 9) now and then, to cover long data.
        let (flags, dlc, data) = if k % 250 == 0 {
            (
                FrameFlags {
                    fd: true,
                    ..Default::default()
                },
                9,
                vec![0xA5; 12],
            )
        } else {
            (FrameFlags::default(), 4, payload[..4].to_vec())
        };
        run.frames.push(
            FrameRecord::new(t_mono + 250_000, Direction::Tx, 0x200, flags, dlc, &data).unwrap(),
        );

        if k % 400 == 399 {
            overruns += 1;
        }
        wake_hist.record(20_000 + (rng.next_f64().abs() * 3e4) as u64);
        if k % 10 == 9 {
            run.timing.push(TimingRecord {
                t_monotonic_ns: t_mono + 300_000,
                cycle: k,
                cycles_in_batch: 10,
                wake_latency_ns: 20_000 + (rng.next_f64().abs() * 1e4) as u64,
                wake_latency_max_ns: 60_000,
                exec_ns: 4_000,
                exec_max_ns: 9_000 + k,
                overruns_total: overruns,
                missed_feedback_total: missed,
                // stamps along the round trip, each after the one before
                hops: HopStamps {
                    t_sched_ns: t_mono,
                    t_wake_ns: t_mono + 20_000,
                    t_sync_tx_ns: t_mono + 30_000,
                    t_can_rx_ns: t_mono + 90_000 + k,
                    t_ipc_tx_ns: t_mono + 95_000,
                    t_feedback_rx_ns: t_mono + 110_000,
                    t_cmd_tx_ns: t_mono + 112_000,
                    t_cmd_rx_ns: t_mono + 130_000,
                    t_pilot_tx_ns: t_mono + 140_000 + k,
                },
            });
        }
        if k % 500 == 499 {
            run.histograms
                .push(HistogramRecord::from_duration_histogram(
                    t_mono + 310_000,
                    k,
                    HistogramKind::WakeLatency,
                    &wake_hist,
                ));
            run.histograms.push(HistogramRecord {
                t_monotonic_ns: t_mono + 310_000,
                cycle: k,
                kind: HistogramKind::Exec,
                total_count: k + 1,
                sum_ns: 4_000 * (k + 1),
                min_ns: 3_000,
                max_ns: 9_000 + k,
                bin_lower_ns: (0..16).map(|i| i * 1_000).collect(),
                bin_upper_ns: (0..16).map(|i| (i + 1) * 1_000).collect(),
                counts: (0..16).map(|i| (k + 1) / (i + 1)).collect(),
            });
        }
        if k % 333 == 100 {
            late += 1;
            run.events.push(EventRecord {
                t_monotonic_ns: t_mono + 400_000,
                cycle: k,
                level: EventLevel::Warning,
                code: EventCode::LateFrame,
                text: format!("PilotCommand of cycle {k} arrived 12 us late"),
            });
        }
    }
    run.events.insert(
        0,
        EventRecord {
            t_monotonic_ns: 4_999_000_000,
            cycle: 0,
            level: EventLevel::Info,
            code: EventCode::StateChange,
            text: "valve: standby -> enabled (unicode ok: µm)".to_owned(),
        },
    );
    run.events.push(EventRecord {
        t_monotonic_ns: 5_000_000_000 + n * period_ns,
        cycle: n.saturating_sub(1),
        level: EventLevel::Error,
        code: EventCode::Other("custom_thing".to_owned()),
        text: String::new(),
    });
    run.metrics = acc.finish();
    run.summary.metrics = run.metrics;
    run.summary.late_frames = late;
    run.summary.overruns = overruns;
    run.summary.missed_feedback = missed;
    run
}

/// Logs the run in the order a daemon would (per cycle: frames, cycle, then timing/events).
pub fn log_all(log: &RunLog, run: &SyntheticRun) {
    let mut frames = run.frames.iter();
    let mut timing = run.timing.iter().peekable();
    let mut hist = run.histograms.iter().peekable();
    let mut events = run.events.iter().peekable();
    for c in &run.cycles {
        for f in frames.by_ref().take(3) {
            assert!(log.log_frame(f), "queue full in a test");
        }
        assert!(log.log_cycle(c));
        while let Some(t) = timing.next_if(|t| t.cycle <= c.cycle) {
            assert!(log.log_timing(t));
        }
        while let Some(h) = hist.next_if(|h| h.cycle <= c.cycle) {
            assert!(log.log_histogram(h));
        }
        while let Some(e) = events.next_if(|e| e.cycle <= c.cycle) {
            assert!(log.log_event(e));
        }
    }
    for e in events {
        assert!(log.log_event(e));
    }
}
