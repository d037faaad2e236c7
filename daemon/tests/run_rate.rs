//! A standing valve and the run's control rate (issue 17, item 3): the emulator integrates at
//! the rate of the run it serves, or the run does not start. Before the rate handshake, an
//! emulator started at 1 kHz integrated 1 ms per Sync of a 2 kHz run, and the run "completed"
//! with plausible numbers.
//!
//! - an emulator started with `--rate 1000` refuses a 2 kHz run: the start fails with an error
//!   naming both rates, and the emulator integrated nothing;
//! - an emulator started without a rate serves a 2 kHz run, then a 1 kHz run, each at its own
//!   period (its exit counters name the rate it served last).

mod faults_support;

use std::time::Duration;

use faults_support::*;

#[test]
fn a_valve_fixed_at_another_rate_refuses_the_run_naming_both_rates() {
    let _g = serial();
    let tag = "ratefixed";
    let bench = Bench::new(tag);
    let mut emu = bench.emulator_at(tag, "", Some(1000.0));
    let daemon = bench.daemon(tag);
    let mut sc = scenario(tag, 1.0);
    sc.rate_hz = 2000.0;
    let err = daemon
        .api
        .run(&sc, Duration::from_secs(60))
        .expect_err("a 2 kHz run on a 1 kHz valve must not start");
    let text = format!("{err:#}");
    assert!(
        text.contains("1000 Hz") && text.contains("2000 Hz"),
        "the error must name both rates: {text}"
    );
    let daemon_log = daemon.daemon_log.clone();
    drop(daemon);
    let (status, stats) = emu.stop();
    assert_clean_exit("emulator", status);
    let stats = stats.expect("emulator exit counters");
    assert_eq!(stat(&stats, &["cycles_integrated"]), 0, "{stats}");
    assert_no_panic(&[&daemon_log, &emu.log]);
    let _ = std::fs::remove_dir_all(&bench.dir);
}

#[test]
fn a_valve_without_a_rate_takes_each_runs_rate() {
    let _g = serial();
    let tag = "ratelearn";
    let bench = Bench::new(tag);
    let mut emu = bench.emulator_at(tag, "", None);
    let daemon = bench.daemon(tag);
    let mut cycles = 0;
    for (i, rate_hz) in [2000.0, 1000.0].into_iter().enumerate() {
        let mut sc = scenario(&format!("{tag}{i}"), 0.5);
        sc.rate_hz = rate_hz;
        let (r, log) = run(&daemon, &sc);
        assert_eq!(r.end_reason, "completed", "{rate_hz} Hz: {r:?}");
        assert!(log.completeness.is_complete());
        let meta = log.metadata.as_ref().expect("metadata");
        assert_eq!(meta.run.rate_hz, rate_hz);
        assert!(
            log.events
                .iter()
                .any(|e| e.text.contains(&format!("{rate_hz} Hz"))
                    && e.code.as_str() == "device_ready"),
            "{rate_hz} Hz: no device_ready event naming the rate"
        );
        cycles += r.cycles_logged;
    }
    let daemon_log = daemon.daemon_log.clone();
    drop(daemon);
    let (status, stats) = emu.stop();
    assert_clean_exit("emulator", status);
    let stats = stats.expect("emulator exit counters");
    assert_eq!(stats["rate_hz"].as_f64(), Some(1000.0), "{stats}");
    assert_eq!(stat(&stats, &["runs"]), 2, "{stats}");
    assert!(
        stat(&stats, &["cycles_integrated"]) + 2 >= cycles,
        "{stats}"
    );
    assert_no_panic(&[&daemon_log, &emu.log]);
    let _ = std::fs::remove_dir_all(&bench.dir);
}
