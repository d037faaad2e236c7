//! Bad clients cannot hurt a run in progress: a real loopback bench (release daemon, core and
//! emulator; CAN over UDP) runs a scenario while `daemon::flood` floods the control API for most
//! of its duration — slowloris connections holding most connection slots, a burst beyond the
//! cap, and workers sending forged, unauthenticated, malformed, oversized, slow and garbage
//! requests back to back. Asserted from counts, never from timings (the host is shared): every
//! bad request got its own refusal (or 503 from a full connection table, or nothing when even
//! the refusal lane was full), each kind at least once; the burst met 503s; the daemon closed
//! slowloris connections itself; the owner's `GET /status` was answered every time outside the
//! burst; the run ran to its end (completed, neither core nor valve lost) and nothing the flood
//! sent reached the bridge (no run stopped, none started). The loop-timing comparison with and
//! without the flood is the benchmark `daemon/examples/api_flood.rs` (BENCHMARKS.md).

use std::path::{Path, PathBuf};
use std::time::Duration;

use daemon::flood::{self, FloodPlan};
use daemon::launch::build_release_bins;
use daemon::orchestrate::{loopback_bench, BenchProcesses};
use daemon::Scenario;

const RATE_HZ: f64 = 1000.0;
const DELAY_PERIODS: f64 = 1.0;
const RUN_S: f64 = 10.0;
const FLOOD_S: u64 = 7;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("daemon/ is inside the workspace")
        .to_owned()
}

#[test]
fn a_flood_of_bad_clients_changes_nothing_in_a_run() {
    let bins = build_release_bins(&workspace_root()).expect("release binaries");
    let dir = std::env::temp_dir().join(format!("spoolbench-api-flood-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut cfg = loopback_bench(&format!("flood-{}", std::process::id()), &dir).unwrap();
    // a short header timeout: slowloris connections churn within the flood
    cfg.api_guard.header_timeout_ms = 2_000;
    cfg.api_guard.body_timeout_ms = 1_000;
    let max = cfg.api_guard.max_connections;
    let bench = BenchProcesses::start_from(&cfg, "flood", RATE_HZ, DELAY_PERIODS, Some(&bins))
        .expect("bench start");
    let before = bench.api.status().expect("status");
    let sc = Scenario {
        case: 3,
        controller: "C1-pred".into(),
        rate_hz: RATE_HZ,
        delay_periods: DELAY_PERIODS,
        duration_s: Some(RUN_S),
        name: Some("flooded".into()),
        stimulus: None,
        axes: vec![],
    };
    let name = bench.api.start(&sc).expect("the owner starts the run");
    // the run is under way before the flood begins
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while bench.api.status().expect("status").cycle.unwrap_or(0) < 500 {
        assert!(
            std::time::Instant::now() < deadline,
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let token = daemon::token::find(cfg.api).expect("token").0;
    let plan = FloodPlan {
        duration: Duration::from_secs(FLOOD_S),
        // most slots held, a few left for the workers and the owner
        slowloris: max - 6,
        workers: 3,
        burst: 2 * max,
        token: Some(token.expose().to_owned()),
    };
    let report = flood::run(cfg.api, &plan);
    println!("{}", report.table());
    let result = bench
        .api
        .wait_result(&name, Duration::from_secs(60))
        .expect("the run's result");
    let after = bench.api.status().expect("status after");
    let daemon_log = std::fs::read_to_string(&bench.daemon_log).unwrap_or_default();
    let _ = bench.stop();
    println!(
        "run {}: {} (verdict {}), {} of {} cycles logged, {} missed feedback, {} late, {} overruns; \
         {} bad requests",
        result.name,
        result.end_reason,
        result.verdict,
        result.cycles_logged,
        result.cycles_expected,
        result.missed_feedback,
        result.late_feedback,
        result.overruns,
        report.requests
    );
    assert!(
        report.unexpected().is_empty(),
        "unexpected answers: {:?}",
        report.unexpected()
    );
    for (kind, codes) in &report.answers {
        let want = report.expected[kind];
        assert!(
            codes.get(&want).copied().unwrap_or(0) > 0,
            "{kind}: never answered {want}: {codes:?}"
        );
    }
    assert!(
        report.burst.get(&503).copied().unwrap_or(0) > 0,
        "the burst met no 503: {:?}",
        report.burst
    );
    assert!(
        report.slowloris_closed_by_daemon > 0,
        "no slowloris connection was closed by the daemon"
    );
    assert!(report.owner_ok > 0, "the owner was never answered");
    assert!(
        report.owner_failed.is_empty(),
        "the owner was refused: {:?}",
        report.owner_failed
    );
    // the run: to its end, nothing lost, nothing stopped or started by the flood
    assert!(
        result.end_reason.starts_with("completed"),
        "{}\n{daemon_log}",
        result.end_reason
    );
    assert!(!result.core_lost && !result.valve_lost, "{result:?}");
    assert_ne!(result.verdict, "error");
    assert_eq!(after.runs_completed, before.runs_completed + 1);
    assert_eq!(after.last_result.map(|r| r.name), Some(name));
    assert!(!daemon_log.contains("panicked"), "{daemon_log}");
    let _ = std::fs::remove_dir_all(&dir);
}
