//! The core's periodic loop (the same `rt_setup::apply` setup and `PeriodicTimer` as
//! `spoolbench-core` and the `loop_latency` example) recording every wake-up latency exactly, in
//! ns, for the side-by-side comparison with `cyclictest -N -v` (issue 8,
//! `scripts/bench/latency_vs_cyclictest.sh`). `loop_latency` reports quantiles from the core's
//! log-linear histogram (buckets up to 3 % wide, upper edge); a 5 % comparison needs raw values.
//!
//! `cargo run --release -p rt-core --example latency_raw -- --rate 1000 --cycles 10000
//!  --priority 80 --cpu 1 --out lat.txt`
//!
//! Latency = actual wake-up (CLOCK_MONOTONIC read right after `clock_nanosleep(TIMER_ABSTIME)`
//! returns) - programmed wake-up t_k, exactly cyclictest's definition. The values are written
//! one per line after the run; nothing is printed or allocated during it.

use std::io::Write;
use std::sync::atomic::AtomicBool;

use clap::Parser;
use rt_core::rt::PeriodicTimer;
use rt_setup::RtConfig;

#[derive(Debug, Parser)]
struct Args {
    /// Loop rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// Cycles to record.
    #[arg(long, default_value_t = 10_000)]
    cycles: u64,
    /// SCHED_FIFO priority (0: SCHED_OTHER).
    #[arg(long, default_value_t = 80)]
    priority: i32,
    #[arg(long)]
    cpu: Option<usize>,
    /// File for the raw latencies (ns, one per line).
    #[arg(long)]
    out: std::path::PathBuf,
}

fn main() -> Result<(), String> {
    let args = Args::parse();
    let run = timing::RunTiming::for_field("--rate", args.rate).map_err(|e| e.to_string())?;
    // Reserved before `rt_setup::apply`: its mlockall(MCL_CURRENT) makes these pages resident, so no
    // page fault lands inside the loop.
    let mut latencies_ns: Vec<u64> = Vec::with_capacity(args.cycles as usize);
    let report = rt_setup::apply(&RtConfig {
        fifo_priority: (args.priority != 0).then_some(args.priority),
        cpu: args.cpu,
        ..RtConfig::default()
    });
    report.warn_if_degraded("latency_raw");
    let stop = AtomicBool::new(false);
    let period_ns = run.period_ns();
    let mut timer = PeriodicTimer::starting_in(10_000_000, period_ns);
    // Counted in cycles run, not grid points, as cyclictest's -l: after an overrun both skip the
    // missed grid points and go on until they have the same number of samples.
    while (latencies_ns.len() as u64) < args.cycles {
        let tick = timer.wait_next(&stop);
        latencies_ns.push(tick.wake_latency_ns());
    }
    let file = std::fs::File::create(&args.out)
        .map_err(|e| format!("--out {}: {e}", args.out.display()))?;
    let mut w = std::io::BufWriter::new(file);
    for v in &latencies_ns {
        writeln!(w, "{v}").map_err(|e| format!("--out {}: {e}", args.out.display()))?;
    }
    w.flush()
        .map_err(|e| format!("--out {}: {e}", args.out.display()))?;
    println!(
        "latency_raw rate_hz={} samples={} overruns={} skipped={} rt={}",
        args.rate,
        latencies_ns.len(),
        timer.overruns(),
        timer.skipped_total(),
        report.fully_real_time()
    );
    Ok(())
}
