//! Soak bench (not a test): runs the three-process bench (plant emulator, daemon, core; CAN over
//! UDP on loopback) for a long time (default 10 min) at 1 kHz and prints samples expected and
//! logged, lost and late frames, missed feedback, overruns, and the resident memory (VmRSS) of
//! each process at the start and the end of the run.
//!
//! `cargo build --release --workspace --bins && cargo run --release -p daemon
//! --example soak -- --duration-s 120`

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use daemon::launch::{children, rss_kib};
use daemon::orchestrate::{loopback_bench, BenchProcesses};
use daemon::Scenario;
use mcap_log::read_run;

#[derive(Debug, Parser)]
struct Args {
    /// Run length, s.
    #[arg(long, default_value_t = 600.0)]
    duration_s: f64,
    /// Control rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Actuation delay, periods.
    #[arg(long, default_value_t = 1.0)]
    delay_periods: f64,
    #[arg(long, default_value = "C1-pred")]
    controller: String,
    #[arg(long, default_value_t = 3)]
    case: u8,
    /// Where the run log goes (removed at the end unless --keep).
    #[arg(long, default_value = "/tmp/spoolbench-soak")]
    log_dir: PathBuf,
    /// Keep the MCAP.
    #[arg(long)]
    keep: bool,
    /// Also read the whole MCAP back and count its cycles (slow for long runs).
    #[arg(long)]
    verify: bool,
}

#[derive(Debug, Clone, Copy, Default)]
struct Rss {
    daemon_kib: Option<u64>,
    core_kib: Option<u64>,
    emulator_kib: Option<u64>,
}

fn sample(bench: &BenchProcesses) -> Rss {
    let daemon = bench.daemon_pid();
    Rss {
        daemon_kib: daemon.and_then(rss_kib),
        core_kib: daemon
            .map(children)
            .and_then(|c| c.first().copied())
            .and_then(rss_kib),
        emulator_kib: bench.emulator_pid().and_then(rss_kib),
    }
}

fn show(v: Option<u64>) -> String {
    v.map_or("?".into(), |k| format!("{:.1} MiB", k as f64 / 1024.0))
}

fn wait_cycle(bench: &BenchProcesses, cycle: u64, timeout: Duration) -> anyhow::Result<()> {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if bench.api.status()?.cycle.is_some_and(|c| c >= cycle) {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    anyhow::bail!("the run did not reach cycle {cycle}")
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    std::fs::create_dir_all(&args.log_dir)?;
    let cfg = loopback_bench(&format!("soak-{}", std::process::id()), &args.log_dir)?;
    let bench = BenchProcesses::start(&cfg, "soak", args.rate_hz, args.delay_periods)?;
    let sc = Scenario {
        case: args.case,
        controller: args.controller.clone(),
        rate_hz: args.rate_hz,
        delay_periods: args.delay_periods,
        duration_s: Some(args.duration_s),
        name: Some(format!("soak-{}", std::process::id())),
        stimulus: None,
        axes: vec![],
    };
    let t0 = Instant::now();
    let name = bench.api.start(&sc).context("starting the soak run")?;
    // the run's cycle count and its timing, as the daemon computes them
    let timing = sc.validate(0)?.timing;
    let cycles = timing.cycles_unchecked(args.duration_s);
    // "start": once the run is in its stride (2 s in, or 10 % of a short run)
    let warm = timing.cycles_unchecked(2.0).min(cycles / 10);
    wait_cycle(&bench, warm, Duration::from_secs(30))?;
    let start = sample(&bench);
    let end_at = cycles.saturating_sub(timing.cycles_unchecked(1.0).min(cycles / 10));
    let mut next_print = Instant::now() + Duration::from_secs(30);
    loop {
        let st = bench.api.status()?;
        if st.cycle.is_some_and(|c| c >= end_at) || st.current.is_none() {
            break;
        }
        if Instant::now() >= next_print {
            next_print += Duration::from_secs(30);
            let r = sample(&bench);
            eprintln!(
                "soak: cycle {:?}, RSS daemon {} core {} emulator {}",
                st.cycle,
                show(r.daemon_kib),
                show(r.core_kib),
                show(r.emulator_kib)
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let end = sample(&bench);
    let r = bench
        .api
        .wait_result(&name, Duration::from_secs(120))
        .context("the soak run's result")?;
    let wall_s = t0.elapsed().as_secs_f64();
    let mcap_bytes = std::fs::metadata(&r.mcap).map_or(0, |m| m.len());
    let verified = if args.verify {
        Some(read_run(&r.mcap)?.cycles.len())
    } else {
        None
    };
    let emu = bench.stop();

    println!(
        "soak: {} s at {} Hz, case {} {}, delay {} periods, UDP loopback",
        args.duration_s, args.rate_hz, args.case, args.controller, args.delay_periods
    );
    println!(
        "  end:                 {} (verdict {})",
        r.end_reason, r.verdict
    );
    println!("  wall time:           {wall_s:.1} s");
    println!("  samples expected:    {}", r.cycles_expected);
    println!("  samples logged:      {}", r.cycles_logged);
    if let Some(n) = verified {
        println!("  cycles read back:    {n}");
    }
    println!("  missed feedback:     {}", r.missed_feedback);
    println!("  late frames:         {}", r.late_feedback);
    println!("  lost frames:         {}", r.lost_frames);
    println!("  rejected frames:     {}", r.rejected_frames);
    println!("  overruns:            {}", r.overruns);
    println!("  log records dropped: {}", r.log_records_dropped);
    println!(
        "  MCAP size:           {:.1} MiB",
        mcap_bytes as f64 / (1 << 20) as f64
    );
    println!(
        "  VmRSS daemon:        {} -> {}",
        show(start.daemon_kib),
        show(end.daemon_kib)
    );
    println!(
        "  VmRSS core:          {} -> {}",
        show(start.core_kib),
        show(end.core_kib)
    );
    println!(
        "  VmRSS emulator:      {} -> {}",
        show(start.emulator_kib),
        show(end.emulator_kib)
    );
    if let Some(e) = emu {
        println!(
            "  emulator: commands late {}, missing {}, watchdog faults {}",
            e["commands_late"], e["commands_missing"], e["watchdog_faults"]
        );
    }
    if !args.keep {
        let _ = std::fs::remove_file(&r.mcap);
        remove_bench_files(&args.log_dir);
    }
    Ok(())
}

/// The soak's side files (configs, stderr logs, emulator counters).
fn remove_bench_files(dir: &Path) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let n = e.file_name();
        if n.to_string_lossy().starts_with("soak-") {
            let _ = std::fs::remove_file(e.path());
        }
    }
}
