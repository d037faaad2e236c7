//! A synthetic run written through `RunLog` and read back with `read_run`: every record, the
//! metadata, the summary and the recomputed metrics come back as they went in.

mod mcap_support;

use mcap_log::{read_run, LogError, LogOptions, RunLog, Topic, MESSAGE_ENCODING, SCHEMA_ENCODING};
use mcap_support::{log_all, synthetic_run, temp_path};

/// Floats compared by bits, so NaN markers must survive too.
fn same_f64(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits()
}

#[test]
fn every_record_and_the_metrics_come_back() {
    let run = synthetic_run(1000.0, 3.0);
    let path = temp_path("roundtrip");
    let log = RunLog::create(&path, &run.meta).expect("create");
    log_all(&log, &run);
    let stats = log.finish(&run.summary).expect("finish");

    assert_eq!(stats.dropped, 0);
    assert_eq!(stats.messages[&Topic::Control], run.cycles.len() as u64);
    assert_eq!(stats.messages[&Topic::Frames], run.frames.len() as u64);
    assert_eq!(stats.bytes, std::fs::metadata(&path).unwrap().len());

    let file = read_run(&path).expect("read");
    assert!(file.is_complete(), "{:?}", file.completeness);
    assert_eq!(file.unknown_messages, 0);
    assert_eq!(file.metadata.as_ref(), Some(&run.meta));
    assert_eq!(file.summary.as_ref(), Some(&run.summary));
    assert_eq!(file.writer_records_dropped, Some(0));
    let total = run.cycles.len()
        + run.frames.len()
        + run.timing.len()
        + run.histograms.len()
        + run.events.len();
    assert_eq!(file.writer_records_written, Some(total as u64));

    // CycleRecord holds NaNs: compare field by field on bits.
    assert_eq!(file.cycles.len(), run.cycles.len());
    for (got, want) in file.cycles.iter().zip(&run.cycles) {
        let pairs = [
            (got.t_s, want.t_s),
            (got.ref_position_m, want.ref_position_m),
            (got.ref_velocity_m_s, want.ref_velocity_m_s),
            (got.position_m, want.position_m),
            (got.error_m, want.error_m),
            (got.x2_hat_m_s, want.x2_hat_m_s),
            (got.x3_hat_m_s2, want.x3_hat_m_s2),
            (got.x4_hat_m_s3, want.x4_hat_m_s3),
            (got.true_disturbance_m_s3, want.true_disturbance_m_s3),
            (got.pilot_command_v, want.pilot_command_v),
        ];
        assert!(
            pairs.iter().all(|&(a, b)| same_f64(a, b)),
            "cycle {}: {got:?} != {want:?}",
            want.cycle
        );
        assert_eq!(
            (got.cycle, got.enabled, got.stale),
            (want.cycle, want.enabled, want.stale)
        );
    }
    assert_eq!(file.timing, run.timing);
    assert_eq!(file.histograms, run.histograms);
    assert_eq!(file.frames, run.frames);
    assert_eq!(file.events, run.events);

    // The report's path: metrics recomputed from the file equal those computed directly.
    let recomputed = file.recompute_metrics();
    assert_eq!(recomputed, run.metrics);
    assert!(recomputed.dist_est_err_pct.is_some());
    let cmp = file.compare_with_summary().expect("summary present");
    assert!(cmp.differing.is_empty(), "{:?}", cmp.differing);

    let cs = file.cycle_stats();
    assert_eq!(cs.logged, run.cycles.len() as u64);
    assert_eq!((cs.missing, cs.out_of_order), (0, 0));
    assert_eq!(
        cs.stale,
        run.cycles.iter().filter(|c| c.stale).count() as u64
    );
    let fs = file.frame_stats();
    assert_eq!(fs.rx + fs.tx, run.frames.len() as u64);
    assert_eq!(
        fs.fd_frames,
        run.frames.iter().filter(|f| f.fd).count() as u64
    );
    assert_eq!(
        file.event_counts().get("late_frame").copied(),
        Some(run.summary.late_frames)
    );

    // Schemas and channels as viewers see them, through the mcap crate's own indexed reader.
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("summary section");
    assert_eq!(summary.channels.len(), Topic::ALL.len());
    for channel in summary.channels.values() {
        let schema = channel.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, SCHEMA_ENCODING);
        assert_eq!(channel.message_encoding, MESSAGE_ENCODING);
        let topic = Topic::from_schema_name(&schema.name).expect("a known schema");
        assert_eq!(topic.topic(), channel.topic);
        let text = std::str::from_utf8(&schema.data).unwrap();
        assert!(text.contains("\nMSG: builtin_interfaces/Time\n"), "{text}");
    }
    let names: Vec<_> = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.as_str())
        .collect();
    assert_eq!(names.first(), Some(&"spoolbench.run"));
    assert_eq!(names.last(), Some(&"spoolbench.summary"));

    // Bytes per cycle for the report (printed, not asserted).
    println!(
        "bytes/cycle at 1 kHz with 3 frames/cycle: {:.1} ({} bytes, {} cycles, {} chunks)",
        stats.bytes as f64 / run.cycles.len() as f64,
        stats.bytes,
        run.cycles.len(),
        stats.chunks
    );
    std::fs::remove_file(&path).ok();
}

#[test]
fn a_run_log_is_never_overwritten() {
    let run = synthetic_run(1000.0, 0.01);
    let path = temp_path("no-overwrite");
    std::fs::write(&path, b"precious").unwrap();
    let err = RunLog::create(&path, &run.meta).expect_err("must refuse");
    assert!(matches!(err, LogError::Create { .. }));
    assert!(err.to_string().contains(&*path.to_string_lossy()), "{err}");
    assert_eq!(std::fs::read(&path).unwrap(), b"precious");
    std::fs::remove_file(&path).ok();
}

#[test]
fn missing_and_non_mcap_files_are_named_errors() {
    let missing = temp_path("does-not-exist");
    let err = read_run(&missing).expect_err("missing");
    assert!(matches!(err, LogError::Open { .. }));
    assert!(err.to_string().contains(&*missing.to_string_lossy()));

    let text = temp_path("not-mcap");
    std::fs::write(&text, b"[bench]\nrate_hz = 1000\n").unwrap();
    let err = read_run(&text).expect_err("not mcap");
    assert!(matches!(err, LogError::NotMcap { .. }), "{err}");
    assert!(err.to_string().contains(&*text.to_string_lossy()));

    let tiny = temp_path("tiny");
    std::fs::write(&tiny, [0x89, b'M', b'C']).unwrap();
    assert!(matches!(read_run(&tiny), Err(LogError::NotMcap { .. })));
    for p in [text, tiny] {
        std::fs::remove_file(p).ok();
    }
}

#[test]
fn dropping_the_log_without_finish_leaves_a_readable_incomplete_file() {
    let run = synthetic_run(1000.0, 0.5);
    let path = temp_path("dropped");
    let log = RunLog::create_with_options(&path, &run.meta, &LogOptions::default()).unwrap();
    log_all(&log, &run);
    drop(log);
    // The writer thread closes the file on its own once every sender is gone.
    let mut attempts = 0;
    let file = loop {
        let f = read_run(&path).expect("read");
        if f.completeness.footer_ok {
            break f;
        }
        attempts += 1;
        assert!(attempts < 3000, "the writer never closed the file");
        std::thread::sleep(std::time::Duration::from_millis(10));
    };
    assert!(!file.is_complete());
    assert!(file.summary.is_none());
    assert_eq!(file.cycles.len(), run.cycles.len());
    std::fs::remove_file(&path).ok();
}

#[test]
fn a_core_command_maps_onto_a_cycle_record() {
    use ipc_contract::{command_flags, AxisCommand, Command};
    use mcap_log::CycleRecord;
    let axis0 = AxisCommand {
        pilot_v: 1.25,
        flags: command_flags::STALE,
        ref_position_m: 0.004,
        ref_vel_m_s: 0.002,
        position_m: 0.0041,
        err_m: 0.004 - 0.0041,
        est_vel_m_s: 0.5,
        est_acc_m_s2: -2.0,
        est_dist_m_s3: 17_000.0,
        ..AxisCommand::SAFE
    };
    let axis1 = AxisCommand {
        pilot_v: -3.0,
        flags: 0,
        position_m: 0.001,
        ref_position_m: 0.002,
        ..axis0
    };
    let cmd = Command {
        cycle: 1234,
        enable: true,
        flags: command_flags::STALE,
        axes: 2,
        axis: [axis0, axis1],
        ..Command::SAFE
    };
    let timing = timing::RunTiming::new(5000.0).unwrap();
    let c = CycleRecord::from_command(&cmd, &timing);
    assert_eq!(c.cycle, 1234);
    assert_eq!(c.t_s, timing.t_s(1234));
    assert_eq!(
        c.error_m,
        axis0.position_m - axis0.ref_position_m,
        "metrics sign: y - x1d"
    );
    assert_eq!(c.error_m, -axis0.err_m);
    assert_eq!((c.axis, c.pilot_command_v), (0, 1.25));
    // the second axis: its own values and stale flag, the valve's enable
    let c1 = CycleRecord::from_command_axis(&cmd, 1, &timing);
    assert_eq!((c1.axis, c1.pilot_command_v, c1.cycle), (1, -3.0, 1234));
    assert_eq!(c1.error_m, 0.001 - 0.002);
    assert!(!c1.stale && c1.enabled);
    // each axis's core view is its own (the command's flags are their union): a replay needs
    // to know which axis missed
    let core = |c: &CycleRecord| c.core.map(|k| (k.flags, k.consecutive_missed));
    let cmd1 = Command {
        axis: [
            AxisCommand {
                consecutive_missed: 2,
                ..axis0
            },
            axis1,
        ],
        consecutive_missed: 2,
        ..cmd
    };
    assert_eq!(
        core(&CycleRecord::from_command(&cmd1, &timing)),
        Some((command_flags::STALE, 2))
    );
    assert_eq!(
        core(&CycleRecord::from_command_axis(&cmd1, 1, &timing)),
        Some((0, 0))
    );
    assert_eq!(
        (c.x2_hat_m_s, c.x3_hat_m_s2, c.x4_hat_m_s3),
        (0.5, -2.0, 17_000.0)
    );
    assert!(c.stale && c.enabled);
    assert!(c.true_disturbance_m_s3.is_nan());
    assert_eq!(
        c.disturbance_pair(),
        None,
        "no true D, no disturbance metric"
    );
    let safe = CycleRecord::from_command(&Command::SAFE, &timing);
    assert!(!safe.stale && !safe.enabled);
}

#[test]
fn core_statistics_map_onto_sparse_histograms() {
    use ipc_contract::CoreStats;
    use ipc_contract::{DurationHistogram, LoopStats};
    use mcap_log::{HistogramKind, HistogramRecord};
    let mut stats = LoopStats::new();
    for ns in [1_000u64, 20_000, 20_100, 55_000, 1 << 30] {
        stats.wake_latency.record(ns);
    }
    stats.exec.record(4_000);
    let sample = CoreStats {
        run_id: 7,
        cycle: 99,
        period_ns: 100_000,
        rt_bits: 0,
        final_sample: false,
        stats,
    };
    let [wake, exec, rtt] = HistogramRecord::from_core_stats(42, &sample);
    assert_eq!(
        (wake.kind, exec.kind, rtt.kind),
        (
            HistogramKind::WakeLatency,
            HistogramKind::Exec,
            HistogramKind::FeedbackRoundTrip
        )
    );
    assert_eq!((wake.t_monotonic_ns, wake.cycle), (42, 99));
    assert_eq!(wake.total_count, 5);
    assert_eq!(wake.counts.iter().sum::<u64>(), 5);
    assert_eq!((wake.min_ns, wake.max_ns), (1_000, 1 << 30));
    for ((&lo, &hi), &n) in wake
        .bin_lower_ns
        .iter()
        .zip(&wake.bin_upper_ns)
        .zip(&wake.counts)
    {
        assert!(lo < hi && n > 0);
        let i = DurationHistogram::bucket_of(lo);
        assert_eq!(sample.stats.wake_latency.buckets[i], n);
    }
    assert_eq!(rtt.total_count, 0);
    assert!(rtt.counts.is_empty());
    assert_eq!(rtt.min_ns, 0, "an empty histogram reports 0, not u64::MAX");
}

#[test]
fn a_two_axis_run_logs_each_axis_and_reads_them_apart() {
    let mut run = synthetic_run(1000.0, 0.2);
    run.meta.run.axes = 2;
    let path = temp_path("two-axes");
    let log = RunLog::create(&path, &run.meta).expect("create");
    // one record per axis per cycle, axis 0 first (as the daemon logs them)
    let second = |c: &mcap_log::CycleRecord| mcap_log::CycleRecord {
        axis: 1,
        pilot_command_v: -c.pilot_command_v,
        position_m: c.ref_position_m + 2.0 * (c.position_m - c.ref_position_m),
        ..*c
    };
    for c in &run.cycles {
        assert!(log.log_cycle(c) && log.log_cycle(&second(c)));
    }
    log.finish(&run.summary).expect("finish");
    let file = read_run(&path).expect("read");
    assert_eq!(file.metadata.as_ref().map(|m| m.run.axes), Some(2));
    assert_eq!(file.cycles.len(), run.cycles.len());
    assert_eq!(file.other_axes.len(), run.cycles.len());
    for (got, want) in file.axis_cycles(1).zip(&run.cycles) {
        assert_eq!(got.axis, 1);
        assert_eq!(got.cycle, want.cycle);
        assert_eq!(
            got.pilot_command_v.to_bits(),
            (-want.pilot_command_v).to_bits()
        );
    }
    assert!(file.axis_cycles(0).all(|c| c.axis == 0));
    // axis 0 alone is what the one-axis readers see: the metrics are axis 0's
    assert_eq!(file.cycle_stats().logged, run.cycles.len() as u64);
    // each axis's metrics from its own records: axis 1's error is twice axis 0's
    let (m0, m1) = (file.axis_metrics(0), file.axis_metrics(1));
    assert_eq!(m0, file.recompute_metrics());
    assert_eq!(m1.samples, m0.samples);
    assert!(m0.max_abs_err_m > 0.0);
    assert!(
        (m1.max_abs_err_m / m0.max_abs_err_m - 2.0).abs() < 1e-9,
        "{m0:?} {m1:?}"
    );
    std::fs::remove_file(&path).ok();
}
