//! The polled waits of the hot path (issue 12) on a real loopback run: with no budget nothing
//! is taken while polling (today's blocking waits); with a budget the core's Feedback and the
//! daemon's Command are taken while polling, and every cycle with feedback is counted exactly
//! once, polled or blocked. Counts from the run's log, never times.

mod faults_support;

use daemon::hot_path::{HotPathSettings, MAX_SPIN_US};
use faults_support::{bins, serial, Bench};
use mcap_log::HotPathWaits;

/// One 1 s run on a fresh bench with `hot_path`; its waits and the cycles the core had
/// feedback for (None when the writer dropped records: then the log cannot say).
fn run_with(tag: &str, hot_path: HotPathSettings) -> (HotPathWaits, Option<u64>) {
    let mut bench = Bench::new(tag);
    bench.cfg.hot_path = hot_path;
    let mut emu = bench.emulator(tag, "");
    let daemon = bench.daemon(tag);
    let (r, log) = faults_support::run(&daemon, &faults_support::scenario(tag, 1.0));
    drop(daemon);
    let (status, _) = emu.stop();
    faults_support::assert_clean_exit("emulator", status);
    let summary = log.summary.expect("the run's summary");
    let fed = log.cycles.iter().filter(|c| !c.stale).count() as u64;
    assert!(fed > 0, "no cycle got feedback: {r:?}");
    (summary.waits, (r.log_records_dropped == 0).then_some(fed))
}

#[test]
fn polling_budgets_decide_how_the_waits_end_and_every_fed_cycle_counts_once() {
    let _serial = serial();
    let _ = bins();

    let (w, fed) = run_with("spin0", HotPathSettings::default());
    assert_eq!((w.core_spun, w.daemon_spun), (0, 0), "{w:?}");
    assert!(w.core_blocked > 0 && w.daemon_blocked > 0, "{w:?}");
    if let Some(fed) = fed {
        assert_eq!(w.core_blocked, fed, "{w:?}");
    }

    // the whole period: the core polls up to its feedback deadline
    let all = HotPathSettings {
        core_spin_us: MAX_SPIN_US,
        daemon_spin_us: MAX_SPIN_US,
    };
    let (w, fed) = run_with("spinall", all);
    assert!(w.core_spun > 0 && w.daemon_spun > 0, "{w:?}");
    if let Some(fed) = fed {
        assert_eq!(w.core_spun + w.core_blocked, fed, "{w:?}");
    }
}
