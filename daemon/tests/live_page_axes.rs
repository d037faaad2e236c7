//! The live page on a run of two axes, in headless Chromium: this test serves the page
//! (`live_web::router`) and feeds its hub a run of axes `hp` and `lp` at bench pace, as the
//! bridge does (axis 0's record with the loop's timing, then axis 1's), and runs
//! `dashboards/web/test/live-axes.test.mjs` (playwright-core), which checks that the page names
//! the axes, that every per-axis plot has a named series per axis and that each holds its own
//! axis's values; screenshot in `target/artifacts/live-dashboard-two-axes.png`.
//!
//! Needs `npm ci` in dashboards/web and Debian's chromium, so it is `#[ignore]`d in a plain
//! `cargo test` (`cargo test -p daemon --test live_page_axes -- --ignored`).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use daemon::live::LiveHub;
use mcap_log::CycleRecord;

const RATE_HZ: f64 = 1000.0;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("daemon/ is inside the workspace")
        .to_owned()
}

/// Axis `axis`'s record of cycle `k`: axis 0 on a 2 mm sine with +1 V pilot, axis 1 on a 1 mm
/// cosine with -1 V, each with an error and a disturbance estimate of its own.
fn record(axis: u8, k: u64) -> CycleRecord {
    let t_s = k as f64 / RATE_HZ;
    let (amp_m, phase, pilot_v) = if axis == 0 {
        (2e-3, 0.0, 1.0)
    } else {
        (1e-3, std::f64::consts::FRAC_PI_2, -1.0)
    };
    let r = amp_m * (3.0 * t_s + phase).sin();
    let e = amp_m * 1e-2 * (40.0 * t_s + phase).sin();
    CycleRecord {
        cycle: k,
        t_s,
        ref_position_m: r,
        ref_velocity_m_s: 0.0,
        position_m: r + e,
        error_m: e,
        x2_hat_m_s: f64::NAN,
        x3_hat_m_s2: f64::NAN,
        x4_hat_m_s3: 1e4 * f64::from(axis + 1) * (5.0 * t_s).sin(),
        true_disturbance_m_s3: f64::NAN,
        pilot_command_v: pilot_v * (1.0 + 0.1 * (7.0 * t_s).sin()),
        enabled: true,
        stale: false,
        core: None,
        axis,
    }
}

#[test]
#[ignore = "needs `npm ci` in dashboards/web and chromium"]
fn the_live_page_shows_both_axes_of_a_two_axis_run() {
    let root = workspace_root();
    let web = root.join("dashboards/web");
    assert!(
        web.join("node_modules/playwright-core").exists(),
        "run `npm ci` in {} first",
        web.display()
    );
    let rt = tokio::runtime::Runtime::new().unwrap();
    let hub = LiveHub::new(RATE_HZ);
    let addr = rt.block_on(async {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let app = daemon::live_web::router(hub.clone(), 4);
        tokio::spawn(async move { axum::serve(listener, app).await });
        addr
    });
    let names = ["hp".to_owned(), "lp".to_owned()];
    let mut feed = hub.run_started_axes("two-axes", "C1-pred", 3, RATE_HZ, &names);
    let stop = Arc::new(AtomicBool::new(false));
    // the bench's pace: 25 cycles of both axes every 25 ms until the page has seen enough
    let feeder = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let mut k = 0u64;
            while !stop.load(Ordering::Relaxed) {
                for _ in 0..25 {
                    feed.push_cycle(&record(0, k), 20_000, 5_000, 0);
                    feed.push_axis(&record(1, k));
                    k += 1;
                }
                std::thread::sleep(Duration::from_millis(25));
            }
            feed.end("completed");
            k
        })
    };
    let artifacts = root.join("target/artifacts");
    std::fs::create_dir_all(&artifacts).unwrap();
    let screenshot = artifacts.join("live-dashboard-two-axes.png");
    let _ = std::fs::remove_file(&screenshot);
    let out = std::process::Command::new("node")
        .current_dir(&web)
        .arg("test/live-axes.test.mjs")
        .env("LIVE_PAGE_URL", format!("http://{addr}/"))
        .env("LIVE_SCREENSHOT", &screenshot)
        .output()
        .expect("cannot run node");
    stop.store(true, Ordering::Relaxed);
    let cycles = feeder.join().unwrap();
    println!("{}", String::from_utf8_lossy(&out.stdout));
    let stderr = String::from_utf8_lossy(&out.stderr);
    eprintln!("{stderr}");
    assert!(
        out.status.success(),
        "the page test failed ({}) after {cycles} cycles: {stderr}",
        out.status
    );
    let png = std::fs::read(&screenshot).expect("the screenshot");
    assert!(png.starts_with(b"\x89PNG"), "not a PNG");
}
