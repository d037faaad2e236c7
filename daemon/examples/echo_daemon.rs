//! A stand-in daemon without CAN: answers every CycleStart(k) at once with Feedback(k) from a toy
//! first-order valve, and at the core's FINAL command prints the iceoryx2 hop latencies.
//!
//! `cargo run --release -p daemon --example echo_daemon -- --bench B [--priority P]`
//! then, in another shell, `spoolbench-core --bench B ...`. Exits after one run (or `--runs N`).

use std::time::Duration;

use clap::Parser;
use daemon::daemon_ports::DaemonPorts;
use ipc_contract::{command_flags, Feedback};
use ipc_contract::{monotonic_ns, DurationHistogram, LatencySummary};
use rt_setup::RtConfig;

#[derive(Debug, Parser)]
struct Args {
    #[arg(long)]
    bench: String,
    /// SCHED_FIFO priority of this thread (0: SCHED_OTHER).
    #[arg(long, default_value_t = 0)]
    priority: i32,
    /// Runs to serve before exiting.
    #[arg(long, default_value_t = 1)]
    runs: u32,
    /// Give up after this many seconds without any sample from a core.
    #[arg(long, default_value_t = 30.0)]
    idle_timeout: f64,
}

/// The toy valve: position follows pilot * gain with a first-order lag of `TAU_S`.
const GAIN_M_PER_V: f64 = 1e-4;
const TAU_S: f64 = 5e-3;

#[derive(Default)]
struct Hops {
    /// core sends CycleStart -> daemon has it
    cycle_to_daemon: DurationHistogram,
    /// daemon sends Feedback -> core has it
    feedback_to_core: DurationHistogram,
    /// core has Feedback -> core sends Command (controller + bookkeeping)
    core_compute: DurationHistogram,
    /// core sends Command -> daemon has it
    command_to_daemon: DurationHistogram,
    /// daemon has CycleStart -> daemon has Command (the whole software round trip seen here)
    daemon_round_trip: DurationHistogram,
}

fn print(name: &str, h: &DurationHistogram) {
    match LatencySummary::of(h) {
        Some(s) => println!(
            "{name:<18} n={} p50_us={:.2} p99_us={:.2} p999_us={:.2} max_us={:.2}",
            s.samples, s.p50_us, s.p99_us, s.p999_us, s.max_us
        ),
        None => println!("{name:<18} n=0"),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let mut ports = DaemonPorts::open(&args.bench)?;
    if args.priority != 0 {
        let r = rt_setup::apply(&RtConfig {
            fifo_priority: Some(args.priority),
            ..RtConfig::default()
        });
        r.warn_if_degraded("echo_daemon");
    }
    let mut hops = Box::<Hops>::default();
    let mut position_m = 0.0;
    let mut pilot_v = 0.0;
    let mut cycle_rx_ns = [0u64; 256];
    let mut feedback_tx_ns = [0u64; 256];
    let mut runs_done = 0;
    eprintln!("echo_daemon: serving bench {}", args.bench);
    while runs_done < args.runs {
        let wake = ports.wait(Duration::from_millis(200))?;
        if wake.timed_out
            && ports
                .core_silent_for()
                .is_some_and(|d| d.as_secs_f64() > args.idle_timeout)
        {
            eprintln!("echo_daemon: core silent, giving up");
            break;
        }
        while let Some(cs) = ports.recv_cycle_start()? {
            let t_rx = monotonic_ns();
            hops.cycle_to_daemon.record(t_rx.saturating_sub(cs.t_tx_ns));
            cycle_rx_ns[(cs.cycle % 256) as usize] = t_rx;
            let period_s = cs.period_ns as f64 * 1e-9;
            position_m += (GAIN_M_PER_V * pilot_v - position_m) * (period_s / TAU_S).min(1.0);
            let now = monotonic_ns();
            let sent = ports.send_feedback(Feedback {
                cycle: cs.cycle,
                position_m: [position_m, 0.0],
                t_sync_tx_ns: now,
                t_can_rx_ns: now,
                ..Feedback::default()
            })?;
            feedback_tx_ns[(cs.cycle % 256) as usize] = sent.t_ipc_tx_ns;
        }
        while let Some(cmd) = ports.recv_command()? {
            let t_rx = monotonic_ns();
            if cmd.flags & command_flags::FINAL != 0 {
                runs_done += 1;
                println!("run {:#x} ended at cycle {}", cmd.run_id, cmd.cycle);
                print("cycle->daemon", &hops.cycle_to_daemon);
                print("feedback->core", &hops.feedback_to_core);
                print("core compute", &hops.core_compute);
                print("command->daemon", &hops.command_to_daemon);
                print("daemon round trip", &hops.daemon_round_trip);
                *hops = Hops::default();
                continue;
            }
            pilot_v = cmd.axis[0].pilot_v;
            hops.command_to_daemon
                .record(t_rx.saturating_sub(cmd.t_cmd_tx_ns));
            if cmd.flags & command_flags::STALE == 0 && cmd.t_feedback_rx_ns != 0 {
                hops.core_compute
                    .record(cmd.t_cmd_tx_ns.saturating_sub(cmd.t_feedback_rx_ns));
                let tx = feedback_tx_ns[(cmd.feedback_cycle % 256) as usize];
                hops.feedback_to_core
                    .record(cmd.t_feedback_rx_ns.saturating_sub(tx));
                let rx = cycle_rx_ns[(cmd.cycle % 256) as usize];
                if rx != 0 {
                    hops.daemon_round_trip.record(t_rx.saturating_sub(rx));
                }
            }
        }
        while let Some(s) = ports.recv_stats()? {
            if s.final_sample {
                let st = &s.stats;
                println!(
                    "core: cycles={} missed={} stale={} overruns={} skipped={}",
                    st.cycles_run,
                    st.missed_feedback,
                    st.stale_feedback,
                    st.overruns,
                    st.skipped_cycles
                );
                print("core wake latency", &st.wake_latency);
                print("core feedback rtt", &st.feedback_rtt);
            }
        }
    }
    Ok(())
}
