//! Bench binary (not a test): bytes per cycle and writer throughput of the MCAP run log for a
//! 10 kHz and a 1 kHz run with bus-like payloads, per compression. `cargo bench -p
//! mcap-log --bench mcap_log` (add `-- SECONDS` to change the 10 s default).
//!
//! `-- paced [SECONDS]`: instead, a real-time run at 10 kHz with every channel (4 frames, the
//! cycle and timing records per cycle, 3 histograms at 10 Hz) with the daemon's default
//! options (fsync on), records never retried: dropped records, bytes per cycle, and the CPU time
//! of the writer thread (getrusage: process minus the producing thread), issue 8. Add `none`,
//! `lz4` or `zstd` to run that compression only.
//!
//! `-- rtt RUN.mcap`: the round trip seen by the daemon in a run log (`spoolbench run`):
//! ValveFeedback(k) received -> PilotCommand(k) sent (daemon -> iceoryx2 -> core -> iceoryx2 ->
//! daemon), Sync(k) sent -> ValveFeedback(k) received (transport + emulator), the core's
//! wake-up latency and execution time, and the wire time of the frames at 1 Mbit/s.

use std::time::Instant;

use mcap_log::{
    ClockAnchor, CycleRecord, Direction, FrameFlags, FrameRecord, HistogramKind, HistogramRecord,
    HopStamps, LogCompression, LogOptions, RunInfo, RunLog, RunMetadata, RunSummary, TimingRecord,
    Verdict,
};

/// The paper's disturbance frequency (it writes 3.14 rad/s, not pi).
#[allow(clippy::approx_constant)]
const DIST_FREQ_RAD_S: f64 = 3.14;

fn run(rate_hz: f64, seconds: f64, timing_every: u64, comp: LogCompression) {
    let timing = timing::RunTiming::new(rate_hz).expect("a rate of the bench");
    let mut meta = RunMetadata::new(RunInfo::new("m", 3, "C1", &timing, 1.0, seconds));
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
    let n = timing.cycles_unchecked(seconds);
    let period = timing.period_ns();
    let t0 = Instant::now();
    let mut recs = 0u64;
    for k in 0..n {
        let t_s = timing.t_s(k);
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
            core: None,
            axis: 0,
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
                hops: HopStamps::default(),
            };
            while !log.log_timing(&tr) {
                std::thread::yield_now();
            }
            recs += 1;
        }
    }
    let dropped = log.dropped();
    let summary = RunSummary {
        metrics: analysis::MetricsAccumulator::new(0.1).finish(),
        verdict: Verdict::Pass,
        end_reason: "completed".into(),
        lost_frames: 0,
        late_frames: 0,
        rejected_frames: 0,
        overruns: 0,
        missed_feedback: 0,
        cycles_expected: n,
        cycles_logged: n,
        foreign_frames: 0,
        sensor_stuck: 0,
        sensor_saturated: 0,
        alive_mismatches: 0,
        refused_commands: 0,
        triggers_sent: 0,
        missed_triggers_unsent: 0,
        missed_core_late: 0,
        missed_feedback_rejected: 0,
        missed_feedback_missing: 0,
        missed_at_end: 0,
        waits: Default::default(),
    };
    let stats = log.finish(&summary).unwrap();
    let el = t0.elapsed().as_secs_f64();
    println!("{rate_hz} Hz timing/{timing_every} {comp:?}: {:.1} bytes/cycle, {:.2} MB/s of run time, writer {:.0} records/s ({:.1} x real time), dropped(retried) {dropped}, chunks {}",
        stats.bytes as f64 / n as f64, stats.bytes as f64 / seconds / 1e6, recs as f64 / el, seconds / el, stats.chunks);
    let _ = std::fs::remove_file(&path);
}

/// CPU time (user + system) of the process or of the calling thread, s.
fn cpu_s(who: libc::c_int) -> f64 {
    // SAFETY: `ru` is a valid, writable rusage; RUSAGE_SELF/RUSAGE_THREAD always exist on Linux.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(who, &mut ru) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid timespec, CLOCK_MONOTONIC exists.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: valid timespec; null remain pointer is allowed with TIMER_ABSTIME.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
}

/// A 10 kHz run in real time: what the daemon logs per cycle, never retried.
fn paced(rate_hz: f64, seconds: f64, comp: LogCompression) {
    let timing = timing::RunTiming::new(rate_hz).expect("a rate of the bench");
    let mut meta = RunMetadata::new(RunInfo::new("paced", 3, "C1", &timing, 1.0, seconds));
    meta.clock = ClockAnchor {
        cycle0_monotonic_ns: 0,
        cycle0_unix_ns: 1_765_000_000_000_000_000,
    };
    let path = std::env::temp_dir().join(format!(
        "spoolbench-bench-paced-{}-{comp:?}.mcap",
        std::process::id()
    ));
    let _ = std::fs::remove_file(&path);
    let opts = LogOptions {
        compression: comp,
        ..Default::default()
    };
    let n = timing.cycles_unchecked(seconds);
    let period = timing.period_ns();
    let (cpu0_all, cpu0_me) = (cpu_s(libc::RUSAGE_SELF), cpu_s(libc::RUSAGE_THREAD));
    let wall0 = Instant::now();
    let log = RunLog::create_with_options(&path, &meta, &opts).unwrap();
    let t0 = monotonic_ns() + 10_000_000;
    let mut refused = 0u64;
    let mut late = 0u64;
    for k in 0..n {
        let t = t0 + k * period;
        if monotonic_ns() > t + period {
            late += 1;
        }
        sleep_until_ns(t);
        let t_s = timing.t_s(k);
        let r = 0.006 * (1.57 * t_s).sin();
        let y = (r / 1e-7).round() * 1e-7;
        let d = 18000.0 * (DIST_FREQ_RAD_S * t_s).sin();
        let alive = (k % 16) as u8;
        let pos = ((y / 1e-7) as i32).to_le_bytes();
        let fb = [
            alive.wrapping_mul(37),
            alive,
            pos[0],
            pos[1],
            pos[2],
            pos[3],
            0x03,
            0,
        ];
        let pr = [alive.wrapping_mul(5), alive, 0x40, 0x52, 0x80, 0x0C, 65, 0];
        let u = ((2.0 * (1.57 * t_s).cos() * 1e5) as i32).to_le_bytes();
        let cmd = [alive.wrapping_mul(11), alive | 0x10, u[0], u[1], u[2], 0];
        let frames = [
            (
                0u64,
                Direction::Tx,
                0x080,
                &[alive.wrapping_mul(3), alive][..],
            ),
            (40_000, Direction::Rx, 0x181, &fb[..]),
            (42_000, Direction::Rx, 0x281, &pr[..]),
            (60_000, Direction::Tx, 0x201, &cmd[..]),
        ];
        let mut ok = true;
        for (dt, dir, id, data) in frames {
            let rec = FrameRecord::new(
                monotonic_ns().max(t + dt),
                dir,
                id,
                FrameFlags::default(),
                data.len() as u8,
                data,
            )
            .unwrap();
            ok &= log.log_frame(&rec);
        }
        ok &= log.log_cycle(&CycleRecord {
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
            core: None,
            axis: 0,
        });
        ok &= log.log_timing(&TimingRecord {
            t_monotonic_ns: t + 70_000,
            cycle: k,
            cycles_in_batch: 1,
            wake_latency_ns: 20_000 + (k * 7919 % 5000),
            wake_latency_max_ns: 60_000,
            exec_ns: 4_000 + (k * 31 % 900),
            exec_max_ns: 9_000,
            overruns_total: 0,
            missed_feedback_total: 0,
            // as the daemon logs them: every stamp of a cycle with feedback
            hops: HopStamps {
                t_sched_ns: t,
                t_wake_ns: t + 20_000,
                t_sync_tx_ns: t + 25_000,
                t_can_rx_ns: t + 60_000,
                t_ipc_tx_ns: t + 62_000,
                t_feedback_rx_ns: t + 64_000,
                t_cmd_tx_ns: t + 65_000,
                t_cmd_rx_ns: t + 67_000,
                t_pilot_tx_ns: t + 69_000,
            },
        });
        // The core publishes its histograms at 10 Hz (stats_every); ~60 occupied bins each.
        if k % (rate_hz as u64 / 10) == 0 {
            for kind in [
                HistogramKind::WakeLatency,
                HistogramKind::Exec,
                HistogramKind::FeedbackRoundTrip,
            ] {
                let lower: Vec<u64> = (0..60).map(|i| 10_000 + i * 1_000).collect();
                let upper: Vec<u64> = lower.iter().map(|l| l + 1_000).collect();
                let counts: Vec<u64> = (0..60).map(|i| (k + i) % 97).collect();
                ok &= log.log_histogram(&HistogramRecord {
                    t_monotonic_ns: t + 80_000,
                    cycle: k,
                    kind,
                    total_count: counts.iter().sum(),
                    sum_ns: 0,
                    min_ns: 10_000,
                    max_ns: 70_000,
                    bin_lower_ns: lower,
                    bin_upper_ns: upper,
                    counts,
                });
            }
        }
        refused += u64::from(!ok);
    }
    let summary = RunSummary {
        metrics: analysis::MetricsAccumulator::new(0.1).finish(),
        verdict: Verdict::Pass,
        end_reason: "completed".into(),
        lost_frames: 0,
        late_frames: 0,
        rejected_frames: 0,
        overruns: 0,
        missed_feedback: 0,
        cycles_expected: n,
        cycles_logged: n,
        foreign_frames: 0,
        sensor_stuck: 0,
        sensor_saturated: 0,
        alive_mismatches: 0,
        refused_commands: 0,
        triggers_sent: 0,
        missed_triggers_unsent: 0,
        missed_core_late: 0,
        missed_feedback_rejected: 0,
        missed_feedback_missing: 0,
        missed_at_end: 0,
        waits: Default::default(),
    };
    let stats = log.finish(&summary).unwrap();
    let wall = wall0.elapsed().as_secs_f64();
    let writer_cpu = (cpu_s(libc::RUSAGE_SELF) - cpu0_all) - (cpu_s(libc::RUSAGE_THREAD) - cpu0_me);
    println!(
        "paced {rate_hz} Hz {seconds} s {comp:?} fsync: dropped {} (cycles with a refused record {refused}), \
         producer late cycles {late}, {:.1} bytes/cycle, writer thread CPU {:.3} s = {:.2} % of one core",
        stats.dropped,
        stats.bytes as f64 / n as f64,
        writer_cpu,
        100.0 * writer_cpu / wall
    );
    let _ = std::fs::remove_file(&path);
}

/// p50 / p99 / max in us of a set of durations in ns (nearest rank).
fn quantiles_us(v: &mut [u64]) -> String {
    if v.is_empty() {
        return "no samples".into();
    }
    v.sort_unstable();
    let q = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1] as f64 / 1e3;
    format!(
        "n={} p50={:.1} us p99={:.1} us p99.9={:.1} us max={:.1} us",
        v.len(),
        q(0.5),
        q(0.99),
        q(0.999),
        q(1.0)
    )
}

fn rtt(path: &std::path::Path) {
    use can_protocol::{budget, decode_unchecked, CanFrame, CanId, Message};
    let run = mcap_log::read_run(path).expect("reading the run log");
    let mut sync_tx: [Option<u64>; 256] = [None; 256];
    let mut fb_rx: [Option<u64>; 256] = [None; 256];
    let (mut bus, mut sw) = (Vec::new(), Vec::new());
    let mut bits = std::collections::BTreeMap::new();
    for f in &run.frames {
        let Ok(id) = CanId::standard(f.id as u16) else {
            continue;
        };
        let Ok(frame) = CanFrame::new_data(id, f.data()) else {
            continue;
        };
        let Ok((msg, _)) = decode_unchecked(&frame) else {
            continue;
        };
        bits.insert(format!("{:?}", msg.kind()), budget::bits_of(&frame));
        let c = msg.cycle_low() as usize;
        match (msg, f.direction) {
            (Message::Sync(_), Direction::Tx) => sync_tx[c] = Some(f.t_monotonic_ns),
            (Message::ValveFeedback(_), Direction::Rx) => {
                if let Some(t) = sync_tx[c].take() {
                    bus.push(f.t_monotonic_ns.saturating_sub(t));
                }
                fb_rx[c] = Some(f.t_monotonic_ns);
            }
            (Message::PilotCommand(_), Direction::Tx) => {
                if let Some(t) = fb_rx[c].take() {
                    sw.push(f.t_monotonic_ns.saturating_sub(t));
                }
            }
            _ => {}
        }
    }
    let mut wake: Vec<u64> = run.timing.iter().map(|t| t.wake_latency_ns).collect();
    let mut exec: Vec<u64> = run.timing.iter().map(|t| t.exec_ns).collect();
    println!("rtt {}", path.display());
    println!(
        "  ValveFeedback rx -> PilotCommand tx (daemon+iceoryx2+core): {}",
        quantiles_us(&mut sw)
    );
    println!(
        "  Sync tx -> ValveFeedback rx (transport+emulator):           {}",
        quantiles_us(&mut bus)
    );
    println!(
        "  core wake-up latency:                                    {}",
        quantiles_us(&mut wake)
    );
    println!(
        "  core execution (wake to end of work):                    {}",
        quantiles_us(&mut exec)
    );
    for (kind, b) in bits {
        if let Some(b) = b {
            println!("  wire time at 1 Mbit/s, worst-case stuffing: {kind} {b} bits = {b} us");
        }
    }
}

fn main() {
    if let Some(i) = std::env::args().position(|a| a == "rtt") {
        let path = std::env::args().nth(i + 1).expect("rtt RUN.mcap");
        rtt(std::path::Path::new(&path));
        return;
    }
    // `cargo bench` passes `--bench`; any number on the command line is the run length.
    let seconds = std::env::args()
        .skip(1)
        .find_map(|a| a.parse::<f64>().ok())
        .unwrap_or(10.0);
    if std::env::args().any(|a| a == "paced") {
        // `none`, `lz4` or `zstd` on the command line: that compression only (for profiling).
        let only: Vec<String> = std::env::args()
            .map(|a| a.to_ascii_lowercase())
            .filter(|a| ["none", "lz4", "zstd"].contains(&a.as_str()))
            .collect();
        for comp in [
            LogCompression::None,
            LogCompression::Lz4,
            LogCompression::Zstd,
        ] {
            if only.is_empty() || only.contains(&format!("{comp:?}").to_ascii_lowercase()) {
                paced(10_000.0, seconds, comp);
            }
        }
        return;
    }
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
