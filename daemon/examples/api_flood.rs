//! Loop timing with and without a flood of bad clients on the control API (issue 13 item 3; not
//! a test): the three-process bench on UDP loopback runs the same scenario three times — quiet,
//! flooded (`daemon::flood` for the run's duration: slowloris, a burst beyond the connection cap,
//! workers sending bad requests back to back), quiet again — and prints, per run, the core's
//! wake-up latency and execution time (its own whole-run histograms from the MCAP), the cycles
//! logged, missed feedback and overruns, and the flood's tally of answers.
//!
//! `cargo build --release --workspace --bins && cargo run --release -p daemon --example api_flood
//! -- --duration-s 30`

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use daemon::flood::{self, FloodPlan, FloodReport};
use daemon::orchestrate::{loopback_bench, BenchProcesses};
use daemon::{RunResult, Scenario};
use mcap_log::{read_run, HistogramKind};

#[derive(Debug, Parser)]
struct Args {
    /// Length of each run, s.
    #[arg(long, default_value_t = 30.0)]
    duration_s: f64,
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    #[arg(long, default_value_t = 1.0)]
    delay_periods: f64,
    #[arg(long, default_value = "C1-pred")]
    controller: String,
    #[arg(long, default_value_t = 3)]
    case: u8,
    /// Slowloris connections (default: the connection cap less the workers and 2, so that the
    /// workers' requests and the owner's mostly find a slot and reach the guard's checks).
    #[arg(long)]
    slowloris: Option<usize>,
    /// Threads sending bad requests back to back.
    #[arg(long, default_value_t = 6)]
    workers: usize,
    /// Where the runs' files go (kept).
    #[arg(long, default_value = "/tmp/spoolbench-api-flood")]
    log_dir: PathBuf,
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1000.0)
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

struct Outcome {
    label: &'static str,
    result: RunResult,
    flood: Option<FloodReport>,
    load: String,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    std::fs::create_dir_all(&a.log_dir)?;
    let log_dir = std::path::absolute(&a.log_dir)?;
    let id = format!("flood-{}", std::process::id());
    let cfg = loopback_bench(&id, &log_dir)?;
    let bench = BenchProcesses::start(&cfg, &id, a.rate_hz, a.delay_periods)?;
    let token = daemon::token::find(cfg.api)?.0;
    let mut outcomes = Vec::new();
    for (i, label) in ["quiet", "flooded", "quiet again"].into_iter().enumerate() {
        let load = load_average();
        let sc = Scenario {
            case: a.case,
            controller: a.controller.clone(),
            rate_hz: a.rate_hz,
            delay_periods: a.delay_periods,
            duration_s: Some(a.duration_s),
            name: Some(format!("{id}-{i}")),
            stimulus: None,
            axes: vec![],
        };
        let name = bench.api.start(&sc).context("starting a run")?;
        let deadline = Instant::now() + Duration::from_secs(30);
        while bench.api.status()?.cycle.unwrap_or(0) < 200 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        let flood = (label == "flooded").then(|| {
            let max = cfg.api_guard.max_connections;
            flood::run(
                cfg.api,
                &FloodPlan {
                    duration: Duration::from_secs_f64((a.duration_s - 1.0).max(1.0)),
                    slowloris: a.slowloris.unwrap_or(max.saturating_sub(a.workers + 2)),
                    workers: a.workers,
                    burst: 2 * max,
                    token: Some(token.expose().to_owned()),
                },
            )
        });
        let result = bench.api.wait_result(&name, Duration::from_secs(120))?;
        outcomes.push(Outcome {
            label,
            result,
            flood,
            load,
        });
    }
    let _ = bench.stop();
    println!(
        "# api_flood: {} Hz, {} s per run, case {} {}, delay {}, UDP loopback, {} CPUs",
        a.rate_hz,
        a.duration_s,
        a.case,
        a.controller,
        a.delay_periods,
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    println!("| run | load avg at start | cycles logged / expected | missed feedback | late | overruns | wake p50 / p99 / p99.9 / max, us | exec p50 / p99 / p99.9 / max, us |");
    println!("|---|---|---:|---:|---:|---:|---|---|");
    for o in &outcomes {
        let run = read_run(&o.result.mcap)?;
        let q = |kind| {
            run.histograms
                .iter()
                .rev()
                .find(|h| h.kind == kind)
                .map_or("?".into(), |h| {
                    format!(
                        "{} / {} / {} / {}",
                        us(h.quantile_upper_ns(0.5)),
                        us(h.quantile_upper_ns(0.99)),
                        us(h.quantile_upper_ns(0.999)),
                        us(h.max_ns)
                    )
                })
        };
        let r = &o.result;
        println!(
            "| {} | {} | {} / {} | {} | {} | {} | {} | {} |",
            o.label,
            o.load,
            r.cycles_logged,
            r.cycles_expected,
            r.missed_feedback,
            r.late_feedback,
            r.overruns,
            q(HistogramKind::WakeLatency),
            q(HistogramKind::Exec)
        );
    }
    for o in &outcomes {
        if let Some(f) = &o.flood {
            println!();
            println!(
                "flood during \"{}\": {} bad requests in {:.0} s; unexpected answers: {:?}",
                o.label,
                f.requests,
                a.duration_s - 1.0,
                f.unexpected()
            );
            print!("{}", f.table());
        }
    }
    Ok(())
}
