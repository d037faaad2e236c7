//! Bench binary (not a test): bytes per cycle and writer throughput of the MCAP run log for a
//! 10 kHz and a 1 kHz run with bus-like payloads, per compression. `cargo bench -p
//! spoolbench-daemon --bench mcap_log` (add `-- SECONDS` to change the 10 s default).

use std::time::Instant;

use spoolbench_daemon::mcap_log::{
    ClockAnchor, CycleRecord, Direction, FrameFlags, FrameRecord, LogCompression, LogOptions,
    RunInfo, RunLog, RunMetadata, RunSummary, TimingRecord, Verdict,
};

/// The paper's disturbance frequency (it writes 3.14 rad/s, not pi).
#[allow(clippy::approx_constant)]
const DIST_FREQ_RAD_S: f64 = 3.14;

fn run(rate_hz: f64, seconds: f64, timing_every: u64, comp: LogCompression) {
    let mut meta = RunMetadata::new(RunInfo {
        run_id: "m".into(),
        case: 3,
        controller: "C1".into(),
        rate_hz,
        delay_periods: 1.0,
        duration_s: seconds,
        transient_s: 0.1,
    });
    meta.clock = ClockAnchor {
        cycle0_monotonic_ns: 0,
        cycle0_unix_ns: 1_765_000_000_000_000_000,
    };
    let path = std::env::temp_dir().join(format!(
        "spoolbench-bench-{}-{rate_hz}-{timing_every}-{comp:?}.mcap",
        std::process::id()
    ));
    let _ = std::fs::remove_file(&path);
    let opts = LogOptions {
        compression: comp,
        fsync: false,
        queue_capacity: 1 << 20,
        ..Default::default()
    };
    let log = RunLog::create_with_options(&path, &meta, &opts).unwrap();
    let n = (rate_hz * seconds) as u64;
    let period = (1e9 / rate_hz) as u64;
    let t0 = Instant::now();
    let mut recs = 0u64;
    for k in 0..n {
        let t_s = k as f64 / rate_hz;
        let t = k * period;
        let r = 0.006 * (1.57 * t_s).sin();
        let y = (r / 1e-7).round() * 1e-7;
        let d = 18000.0 * (DIST_FREQ_RAD_S * t_s).sin();
        let c = CycleRecord {
            cycle: k,
            t_s,
            ref_position_m: r,
            ref_velocity_m_s: 0.006 * 1.57 * (1.57 * t_s).cos(),
            position_m: y,
            error_m: y - r,
            x2_hat_m_s: 0.0094 * (1.57 * t_s).cos(),
            x3_hat_m_s2: -0.0148 * (1.57 * t_s).sin(),
            x4_hat_m_s3: d * 1.003,
            true_disturbance_m_s3: d,
            pilot_command_v: 2.0 * (1.57 * t_s).cos(),
            enabled: true,
            stale: false,
        };
        let pos = ((y / 1e-7) as i32).to_le_bytes();
        let alive = (k % 16) as u8;
        let fb = [
            pos[0],
            pos[1],
            pos[2],
            pos[3],
            alive,
            0x01,
            0x00,
            alive.wrapping_mul(37),
        ];
        let u = ((2.0 * (1.57 * t_s).cos() * 1000.0) as i16).to_le_bytes();
        let cmd = [u[0], u[1], alive, alive.wrapping_mul(11)];
        let frames = [
            FrameRecord::new(t, Direction::Tx, 0x080, FrameFlags::default(), 1, &[alive]).unwrap(),
            FrameRecord::new(
                t + 40_000,
                Direction::Rx,
                0x181,
                FrameFlags::default(),
                8,
                &fb,
            )
            .unwrap(),
            FrameRecord::new(
                t + 60_000,
                Direction::Tx,
                0x201,
                FrameFlags::default(),
                4,
                &cmd,
            )
            .unwrap(),
        ];
        for f in &frames {
            while !log.log_frame(f) {
                std::thread::yield_now();
            }
            recs += 1;
        }
        while !log.log_cycle(&c) {
            std::thread::yield_now();
        }
        recs += 1;
        if k % timing_every == 0 {
            let tr = TimingRecord {
                t_monotonic_ns: t + 70_000,
                cycle: k,
                cycles_in_batch: timing_every as u32,
                wake_latency_ns: 20_000 + (k * 7919 % 5000),
                wake_latency_max_ns: 60_000,
                exec_ns: 4_000 + (k * 31 % 900),
                exec_max_ns: 9_000,
                overruns_total: 0,
                missed_feedback_total: 0,
            };
            while !log.log_timing(&tr) {
                std::thread::yield_now();
            }
            recs += 1;
        }
    }
    let dropped = log.dropped();
    let summary = RunSummary {
        metrics: spoolbench_core::metrics::MetricsAccumulator::new(0.1).finish(),
        verdict: Verdict::Pass,
        end_reason: "completed".into(),
        lost_frames: 0,
        late_frames: 0,
        rejected_frames: 0,
        overruns: 0,
        missed_feedback: 0,
        cycles_expected: n,
        cycles_logged: n,
    };
    let stats = log.finish(&summary).unwrap();
    let el = t0.elapsed().as_secs_f64();
    println!("{rate_hz} Hz timing/{timing_every} {comp:?}: {:.1} bytes/cycle, {:.2} MB/s of run time, writer {:.0} records/s ({:.1} x real time), dropped(retried) {dropped}, chunks {}",
        stats.bytes as f64 / n as f64, stats.bytes as f64 / seconds / 1e6, recs as f64 / el, seconds / el, stats.chunks);
    let _ = std::fs::remove_file(&path);
}

fn main() {
    // `cargo bench` passes `--bench`; any number on the command line is the run length.
    let seconds = std::env::args()
        .skip(1)
        .find_map(|a| a.parse::<f64>().ok())
        .unwrap_or(10.0);
    println!("MCAP run log, {seconds} s runs, 3 frames per cycle; timing/N = one timing record per N cycles");
    for comp in [
        LogCompression::Zstd,
        LogCompression::Lz4,
        LogCompression::None,
    ] {
        run(10_000.0, seconds, 1, comp);
        run(10_000.0, seconds, 100, comp);
    }
    run(1_000.0, seconds, 1, LogCompression::Zstd);
}
