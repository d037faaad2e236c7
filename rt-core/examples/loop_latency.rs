//! The core's bare periodic loop (same timer, RT setup and histogram as `spoolbench-core`, no
//! iceoryx2, no controller) at each requested rate; prints the wake-up latency distribution, one
//! line per rate, in the shape cyclictest's numbers are compared with (issue 8).
//!
//! `cargo run --release -p rt-core --example loop_latency -- --rate 1000 --rate 10000
//!  --duration 10 --priority 80 [--cpu 1]`
//!
//! Output: `loop_latency rate_hz=1000 priority=80 cpu=- samples=10000 overruns=0 skipped=0
//! min_us=.. p50_us=.. p99_us=.. p999_us=.. max_us=..` (latency = actual wake-up - t_k).

use std::sync::atomic::AtomicBool;

use clap::Parser;
use ipc_contract::{DurationHistogram, LatencySummary};
use rt_core::rt::PeriodicTimer;
use rt_setup::RtConfig;

#[derive(Debug, Parser)]
struct Args {
    /// Loop rate in Hz; repeat for several runs in sequence.
    #[arg(long = "rate", default_values_t = [1000.0, 10000.0])]
    rates: Vec<f64>,
    /// Seconds per rate.
    #[arg(long, default_value_t = 10.0)]
    duration: f64,
    /// SCHED_FIFO priority (0: SCHED_OTHER).
    #[arg(long, default_value_t = 80)]
    priority: i32,
    #[arg(long)]
    cpu: Option<usize>,
}

fn main() -> Result<(), String> {
    let args = Args::parse();
    let report = rt_setup::apply(&RtConfig {
        fifo_priority: (args.priority != 0).then_some(args.priority),
        cpu: args.cpu,
        ..RtConfig::default()
    });
    report.warn_if_degraded("loop_latency");
    let stop = AtomicBool::new(false);
    let mut hist = Box::new(DurationHistogram::new());
    for &rate_hz in &args.rates {
        let run = timing::RunTiming::for_field("--rate", rate_hz).map_err(|e| e.to_string())?;
        let cycles = run
            .cycles(args.duration)
            .map_err(|e| format!("--duration: {e}"))?;
        let period_ns = run.period_ns();
        *hist = DurationHistogram::new();
        let mut timer = PeriodicTimer::starting_in(10_000_000, period_ns);
        loop {
            let tick = timer.wait_next(&stop);
            if tick.cycle >= cycles {
                break;
            }
            hist.record(tick.wake_latency_ns());
        }
        let s = LatencySummary::of(&hist).ok_or("no samples")?;
        println!(
            "loop_latency rate_hz={rate_hz} priority={} cpu={} samples={} overruns={} skipped={} \
             min_us={:.3} p50_us={:.3} p99_us={:.3} p999_us={:.3} max_us={:.3}",
            args.priority,
            args.cpu.map_or("-".to_string(), |c| c.to_string()),
            s.samples,
            timer.overruns(),
            timer.skipped_total(),
            s.min_us,
            s.p50_us,
            s.p99_us,
            s.p999_us,
            s.max_us
        );
    }
    Ok(())
}
