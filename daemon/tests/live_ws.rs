//! The live dashboard's WebSocket on a real loopback bench: a client connects to `/live/ws`,
//! follows a 2 kHz run started through the control API, and checks that the samples are the run
//! log's own cycles decimated to <= 1 kHz on the announced grid, with increasing cycles, each
//! carrying the largest |error| of its decimation window. The page's assets are served too.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use daemon::client::ApiClient;
use daemon::launch::build_release_bins;
use daemon::live::LiveHub;
use daemon::orchestrate::{loopback_bench, BenchProcesses};
use daemon::{RunResult, Scenario};
use futures_util::StreamExt;
use mcap_log::read_run;
use serde_json::Value;
use tokio_tungstenite::tungstenite::Message;

/// Twice the hub's default limit: every other cycle reaches the browser.
const RATE_HZ: f64 = 2000.0;
const DELAY_PERIODS: f64 = 1.0;
const RUN_S: f64 = 1.5;
/// Generous: a loaded 2-core CI host starts processes and runs slowly.
const TIMEOUT: Duration = Duration::from_secs(120);

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("daemon/ is inside the workspace")
        .to_owned()
}

/// What the client saw of the run.
#[derive(Default)]
struct Seen {
    started: Option<Value>,
    ended: Option<Value>,
    samples: Vec<Value>,
    batches: usize,
    lagged: u64,
}

#[test]
fn the_live_websocket_streams_a_2khz_run_decimated_to_1khz() {
    let bins = build_release_bins(&workspace_root()).expect("release binaries");
    let dir = std::env::temp_dir().join(format!("spoolbench-live-ws-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = loopback_bench(&format!("livews-{}", std::process::id()), &dir).unwrap();
    assert!(cfg.live.web, "the page is served by default");
    let bench = BenchProcesses::start_from(&cfg, "livews", RATE_HZ, DELAY_PERIODS, Some(&bins))
        .expect("bench start");
    let api = cfg.api;

    // the page and its assets, from the daemon's embedded build
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into();
    for (path, kind, needle) in [
        ("/", "text/html", "/live/ws"),
        ("/live/app.js", "text/javascript", "/live/ws"),
        ("/live/app.css", "text/css", ".uplot"),
    ] {
        let mut r = agent.get(format!("http://{api}{path}")).call().unwrap();
        assert_eq!(r.status(), 200, "{path}");
        let ct = r.headers()["content-type"].to_str().unwrap().to_owned();
        assert!(ct.starts_with(kind), "{path}: {ct}");
        let body = r.body_mut().read_to_string().unwrap();
        // the page opens the socket from its script; the HTML loads the script
        let needle = if path == "/" { "/live/app.js" } else { needle };
        assert!(body.contains(needle), "{path} lacks {needle}");
    }

    let name = format!("livews-{}", std::process::id());
    let sc = Scenario {
        case: 3,
        controller: "C1-pred".into(),
        rate_hz: RATE_HZ,
        delay_periods: DELAY_PERIODS,
        duration_s: Some(RUN_S),
        name: Some(name.clone()),
        stimulus: None,
        axes: vec![],
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (seen, result): (Seen, RunResult) = rt.block_on(async {
        let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{api}/live/ws"))
            .await
            .expect("connect to /live/ws");
        // the run, started through the control API as the CLI and the page do, while this
        // task reads
        let run = tokio::task::spawn_blocking(move || {
            ApiClient::new(api).run(&sc, TIMEOUT).expect("the run")
        });
        let deadline = Instant::now() + TIMEOUT;
        let mut seen = Seen::default();
        while seen.ended.is_none() {
            let left = deadline.saturating_duration_since(Instant::now());
            let msg = tokio::time::timeout(left, ws.next())
                .await
                .expect("timed out waiting for live messages")
                .expect("the daemon closed the live socket")
                .expect("WebSocket error");
            let Message::Text(text) = msg else { continue };
            let v: Value = serde_json::from_str(text.as_str()).expect("JSON");
            match v["type"].as_str() {
                Some("run_started") if v["name"] == name.as_str() => seen.started = Some(v),
                Some("run_ended") if v["name"] == name.as_str() => seen.ended = Some(v),
                Some("samples") if seen.started.is_some() => {
                    seen.batches += 1;
                    seen.samples
                        .extend(v["samples"].as_array().expect("samples").iter().cloned());
                }
                Some("lagged") => seen.lagged += v["batches"].as_u64().unwrap(),
                _ => {}
            }
        }
        let result = run.await.unwrap();
        let _ = ws.close(None).await;
        (seen, result)
    });
    let _ = bench.stop();

    let started = seen.started.as_ref().expect("run_started");
    assert_eq!(started["controller"], "C1-pred");
    assert_eq!(started["case"], 3);
    assert_eq!(started["rate_hz"].as_f64(), Some(RATE_HZ));
    // the decimation the hub computes for this bench's limit, and it keeps <= 1 kHz
    let hub = LiveHub::new(cfg.live.max_rate_hz);
    let d = u64::from(hub.decimation(RATE_HZ));
    assert!(d >= 2, "a 2 kHz run must be decimated for a 1 kHz view");
    assert_eq!(started["decimation"].as_u64(), Some(d));
    let ended = seen.ended.as_ref().expect("run_ended");
    assert_eq!(ended["reason"].as_str(), Some(result.end_reason.as_str()));

    let s = &seen.samples;
    assert!(
        s.len() >= 2,
        "{} samples in {} batches",
        s.len(),
        seen.batches
    );
    let cycle = |v: &Value| v["cycle"].as_u64().expect("cycle");
    let t = |v: &Value| v["t_s"].as_f64().expect("t_s");
    for w in s.windows(2) {
        let (a, b) = (cycle(&w[0]), cycle(&w[1]));
        assert!(b > a, "cycles {a} then {b}");
        // at most one kept sample per window of d cycles
        assert!(b / d > a / d, "cycles {a} and {b} in one window of {d}");
    }
    // the rate on the bench clock
    let span_s = t(s.last().unwrap()) - t(&s[0]);
    let rate = (s.len() - 1) as f64 / span_s;
    assert!(
        rate <= hub.max_rate_hz() * (1.0 + 1e-9),
        "{rate} samples/s over {span_s} s"
    );
    // nothing was lost on the way unless the client lagged: then the gaps are whole batches
    if seen.lagged == 0 {
        assert!(
            s.len() as u64 >= result.cycles_logged / d,
            "{} samples of {} cycles",
            s.len(),
            result.cycles_logged
        );
    }

    // the run log's own values; each error is its window's largest |error|
    let log = read_run(&result.mcap).expect("the run's MCAP");
    let by_cycle: BTreeMap<u64, usize> = log
        .cycles
        .iter()
        .enumerate()
        .map(|(i, c)| (c.cycle, i))
        .collect();
    let complete = result.log_records_dropped == 0 && seen.lagged == 0;
    let mut checked_windows = 0;
    for (i, v) in s.iter().enumerate() {
        let k = cycle(v);
        let rec = &log.cycles[*by_cycle
            .get(&k)
            .unwrap_or_else(|| panic!("cycle {k} is not in the run log"))];
        let f = |key: &str| v[key].as_f64().unwrap_or(f64::NAN);
        let same = |a: f64, b: f64| a == b || (a.is_nan() && b.is_nan());
        assert!(same(f("t_s"), rec.t_s), "cycle {k}");
        assert!(same(f("ref_position_m"), rec.ref_position_m), "cycle {k}");
        assert!(same(f("position_m"), rec.position_m), "cycle {k}");
        assert!(same(f("pilot_command_v"), rec.pilot_command_v), "cycle {k}");
        assert!(
            same(f("disturbance_est_m_s3"), rec.x4_hat_m_s3),
            "cycle {k}"
        );
        assert_eq!(v["enabled"].as_bool(), Some(rec.enabled), "cycle {k}");
        if complete && i > 0 {
            let prev = cycle(&s[i - 1]);
            let peak = log
                .cycles
                .iter()
                .filter(|c| c.cycle > prev && c.cycle <= k && !c.error_m.is_nan())
                .map(|c| c.error_m)
                .fold(f64::NAN, |a: f64, e| if a.abs() >= e.abs() { a } else { e });
            assert!(same(f("error_m"), peak), "cycle {k}: window ({prev}, {k}]");
            checked_windows += 1;
        }
        assert!(f("bus_load_pct") >= 0.0, "cycle {k}");
        assert!(f("wake_latency_us") >= 0.0, "cycle {k}");
    }
    if complete {
        assert_eq!(checked_windows, s.len() - 1);
    }
    // a run of 1.5 s at 2 kHz puts frames on the bus: after its first 100 ms the load is > 0
    assert!(
        s.iter().any(|v| v["bus_load_pct"].as_f64() > Some(0.0)),
        "no bus load measured"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
