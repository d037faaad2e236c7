//! Round-trip and logging-load bench (issue 8 items 2 and 5; not a test): runs the three-process
//! bench on UDP loopback and breaks the round trip down by hop from the stamps in the run log's
//! `/timing` records and the emulator's own stamps; or runs it with and without per-cycle logging.
//!
//! `cargo build --release --workspace --bins && cargo build --release -p daemon
//! --example round_trip`, then (binaries found next to `target/release/examples/`):
//! - `target/release/examples/round_trip run [--rate-hz 1000] [--duration-s 10]`: one run, the
//!   hop table (p50/p99/p99.9/max), the software share against the 50 us target, the wire time.
//! - `... analyse RUN.mcap [--emulator-timestamps CSV] [--emulator-stats JSON]`: the same table
//!   for a run made elsewhere (the VM's `tests/vm/bench.sh` output).
//! - `... logging [--duration-s 150]`: the same run twice, per-cycle logging on, then off
//!   (`[log] per_cycle = false`); the core's wake-up latency and execution time side by side, the
//!   daemon's resident memory and CPU at the start and end of each run.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use can_protocol::budget::frame_bits;
use can_protocol::spec;
use clap::{Parser, Subcommand};
use daemon::launch::rss_kib;
use daemon::orchestrate::{loopback_bench, BenchProcesses};
use daemon::Scenario;
use mcap_log::{read_run, HistogramKind, HistogramRecord, HopStamps, RunFile};

/// The target for what the software adds to the round trip, p99, ns.
const TARGET_P99_NS: u64 = 50_000;
/// Bit rate of the real bus the wire time is computed for.
const BUS_BIT_RATE: f64 = 1e6;

#[derive(Debug, Parser)]
struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, clap::Args, Clone)]
struct RunArgs {
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Run length, s.
    #[arg(long, default_value_t = 10.0)]
    duration_s: f64,
    #[arg(long, default_value_t = 1.0)]
    delay_periods: f64,
    #[arg(long, default_value = "C1-pred")]
    controller: String,
    #[arg(long, default_value_t = 3)]
    case: u8,
    /// Where the run's files go (kept).
    #[arg(long, default_value = "/tmp/spoolbench-round-trip")]
    log_dir: PathBuf,
    /// `[hot_path] core_spin_us` of the bench (0: the core blocks at once).
    #[arg(long, default_value_t = 0)]
    core_spin_us: u32,
    /// `[hot_path] daemon_spin_us` of the bench (0: the daemon blocks at once).
    #[arg(long, default_value_t = 0)]
    daemon_spin_us: u32,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// One loopback run and its hop breakdown.
    Run(RunArgs),
    /// The hop breakdown of an existing run log.
    Analyse {
        mcap: PathBuf,
        /// The emulator's per-cycle stamps (`spoolbench-plant-emulator --timestamps`).
        #[arg(long)]
        emulator_timestamps: Option<PathBuf>,
        /// The emulator's exit counters (their `round_trip` summary).
        #[arg(long)]
        emulator_stats: Option<PathBuf>,
    },
    /// The same run with per-cycle logging on, then off.
    Logging(RunArgs),
}

/// The emulator's stamps of one cycle (CLOCK_MONOTONIC ns, 0 = none).
#[derive(Debug, Clone, Copy)]
struct EmuCycle {
    sync_rx: u64,
    feedback_tx: u64,
    command_rx: u64,
}

fn read_emulator_csv(path: &Path) -> anyhow::Result<HashMap<u64, EmuCycle>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = HashMap::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<u64> = line
            .split(',')
            .map(str::parse)
            .collect::<Result<_, _>>()
            .with_context(|| format!("{} line {}: {line:?}", path.display(), i + 1))?;
        let [cycle, sync_rx, feedback_tx, command_rx] = f[..] else {
            bail!("{} line {}: expected 4 fields", path.display(), i + 1);
        };
        out.insert(
            cycle,
            EmuCycle {
                sync_rx,
                feedback_tx,
                command_rx,
            },
        );
    }
    Ok(out)
}

/// Nearest-rank quantile of sorted `v`.
fn rank(v: &[u64], q: f64) -> u64 {
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

/// `| name | n | p50 | p99 | p99.9 | max |` of the spans in `v` (ns); returns the p99.
fn row(name: &str, v: &mut [u64]) -> Option<u64> {
    if v.is_empty() {
        println!("| {name} | 0 | | | | |");
        return None;
    }
    v.sort_unstable();
    println!(
        "| {name} | {} | {} | {} | {} | {} |",
        v.len(),
        us(rank(v, 0.5)),
        us(rank(v, 0.99)),
        us(rank(v, 0.999)),
        us(*v.last().unwrap())
    );
    Some(rank(v, 0.99))
}

/// p50 and p99 of the two totals, ns: the round trip at the emulator, the bench software.
#[derive(Debug, Default)]
struct Totals {
    round_trip: Option<(u64, u64)>,
    software: Option<(u64, u64)>,
}

/// The hop table of one run.
fn analyse(
    run: &RunFile,
    emu: Option<&HashMap<u64, EmuCycle>>,
    emu_stats: Option<&serde_json::Value>,
) -> Totals {
    let mut totals = Totals::default();
    let rate = run.metadata.as_ref().map_or(0.0, |m| m.run.rate_hz);
    let hops: Vec<(u64, HopStamps)> = run
        .timing
        .iter()
        .filter(|t| t.cycles_in_batch == 1 && t.hops.complete())
        .map(|t| (t.cycle, t.hops))
        .collect();
    println!(
        "# {} ({rate} Hz): {} per-cycle /timing records, {} with every hop stamp{}",
        run.path.display(),
        run.timing.len(),
        hops.len(),
        emu.map_or(String::new(), |e| format!(
            ", {} emulator cycles joined",
            e.len()
        ))
    );
    if hops.is_empty() {
        println!(
            "(no cycle with hop stamps: a log of a daemon without them, or per-cycle logging off)"
        );
    }
    type Span = fn(&HopStamps, Option<&EmuCycle>) -> Option<u64>;
    let spans: Vec<(&str, Span)> = vec![
        ("core wake-up: t_k -> core awake", |h, _| {
            Some(h.t_wake_ns.saturating_sub(h.t_sched_ns))
        }),
        (
            "core CycleStart -> daemon sent Sync (iceoryx2, daemon, CAN send)",
            |h, _| Some(h.t_sync_tx_ns.saturating_sub(h.t_wake_ns)),
        ),
        ("Sync: daemon sent -> emulator received", |h, e| {
            e.and_then(|e| (e.sync_rx != 0).then(|| e.sync_rx.saturating_sub(h.t_sync_tx_ns)))
        }),
        (
            "emulator's own work: Sync received -> ValveFeedback sent",
            |_, e| {
                e.and_then(|e| {
                    (e.sync_rx != 0 && e.feedback_tx != 0).then(|| e.feedback_tx - e.sync_rx)
                })
            },
        ),
        ("ValveFeedback: emulator sent -> daemon CAN rx", |h, e| {
            e.and_then(|e| {
                (e.feedback_tx != 0).then(|| h.t_can_rx_ns.saturating_sub(e.feedback_tx))
            })
        }),
        (
            "Sync sent -> ValveFeedback CAN rx (bus x2 + valve)",
            |h, _| Some(h.t_can_rx_ns.saturating_sub(h.t_sync_tx_ns)),
        ),
        (
            "daemon: CAN rx -> Feedback published (decode, iceoryx2 send)",
            |h, _| Some(h.t_ipc_tx_ns.saturating_sub(h.t_can_rx_ns)),
        ),
        ("iceoryx2 -> core (core wake-up + receive)", |h, _| {
            Some(h.t_feedback_rx_ns.saturating_sub(h.t_ipc_tx_ns))
        }),
        ("core: controller step -> Command published", |h, _| {
            Some(h.t_cmd_tx_ns.saturating_sub(h.t_feedback_rx_ns))
        }),
        ("iceoryx2 -> daemon (daemon wake-up + receive)", |h, _| {
            Some(h.t_cmd_rx_ns.saturating_sub(h.t_cmd_tx_ns))
        }),
        (
            "daemon: Command -> PilotCommand sent (encode, CAN send)",
            |h, _| Some(h.t_pilot_tx_ns.saturating_sub(h.t_cmd_rx_ns)),
        ),
        ("PilotCommand: daemon sent -> emulator received", |h, e| {
            e.and_then(|e| {
                (e.command_rx != 0).then(|| e.command_rx.saturating_sub(h.t_pilot_tx_ns))
            })
        }),
        (
            "**bench software: CAN rx -> CAN tx** (daemon, iceoryx2 x2, core)",
            |h, _| Some(h.t_pilot_tx_ns.saturating_sub(h.t_can_rx_ns)),
        ),
        (
            "**round trip at the emulator: ValveFeedback sent -> PilotCommand received**",
            |_, e| {
                e.and_then(|e| {
                    (e.feedback_tx != 0 && e.command_rx != 0).then(|| e.command_rx - e.feedback_tx)
                })
            },
        ),
    ];
    println!("| span (cycle k) | n | p50 us | p99 us | p99.9 us | max us |");
    println!("|---|---:|---:|---:|---:|---:|");
    let mut p99 = HashMap::new();
    for (name, f) in &spans {
        let mut v: Vec<u64> = hops
            .iter()
            .filter_map(|(k, h)| f(h, emu.and_then(|m| m.get(k))))
            .collect();
        if emu.is_none() && v.is_empty() {
            continue;
        }
        if let Some(p) = row(name, &mut v) {
            p99.insert(*name, p);
            let p50_p99 = Some((rank(&v, 0.5), p));
            if name.contains("round trip at the emulator") {
                totals.round_trip = p50_p99;
            } else if name.contains("bench software") {
                totals.software = p50_p99;
            }
        }
    }
    if let Some(s) = emu_stats.and_then(|s| s.get("round_trip")) {
        for (key, name) in [
            (
                "feedback_to_command",
                "emulator exit counters: ValveFeedback sent -> PilotCommand received",
            ),
            (
                "sync_to_feedback",
                "emulator exit counters: Sync received -> ValveFeedback sent",
            ),
        ] {
            let g = |f: &str| s[key][f].as_u64().unwrap_or(0);
            println!(
                "| {name} | {} | {} | {} | {} | {} |",
                g("count"),
                us(g("p50_ns")),
                us(g("p99_ns")),
                us(g("p999_ns")),
                us(g("max_ns"))
            );
            if key == "feedback_to_command" {
                p99.insert("emu", g("p99_ns"));
            }
        }
        println!(
            "(emulator: {} feedbacks without a command for the same cycle before the next Sync)",
            s["feedback_without_command"]
        );
    }
    let verdict = |p: Option<&u64>| match p {
        Some(&p) if p < TARGET_P99_NS => format!("{} us: met", us(p)),
        Some(&p) => format!("{} us: NOT met", us(p)),
        None => "not measured".into(),
    };
    let round = p99
        .iter()
        .find(|(k, _)| k.contains("round trip at the emulator"))
        .map(|(_, v)| v)
        .or(p99.get("emu"));
    let sw = p99
        .iter()
        .find(|(k, _)| k.contains("bench software"))
        .map(|(_, v)| v);
    println!(
        "target (software adds < 50 us to the round trip, p99): whole round trip at the emulator {}; \
         bench software alone (CAN rx -> CAN tx) {}",
        verdict(round),
        verdict(sw)
    );
    let fb_bits = frame_bits(false, spec::VALVE_FEEDBACK.dlc as usize);
    let pc_bits = frame_bits(false, spec::PILOT_COMMAND.dlc as usize);
    let sync_bits = frame_bits(false, spec::SYNC.dlc as usize);
    let t = |b: u32| b as f64 / BUS_BIT_RATE * 1e6;
    println!(
        "wire time at 1 Mbit/s (worst-case stuffing, inter-frame space): Sync {sync_bits} bits = {:.0} us, \
         ValveFeedback {fb_bits} bits = {:.0} us, PilotCommand {pc_bits} bits = {:.0} us; \
         ValveFeedback + PilotCommand = {:.0} us of wire per round trip",
        t(sync_bits),
        t(fb_bits),
        t(pc_bits),
        t(fb_bits) + t(pc_bits)
    );
    totals
}

/// User + system CPU time of `pid` (all threads), s.
fn cpu_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // fields after the parenthesised command name; utime and stime are fields 14 and 15
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some(ticks / hz)
}

#[derive(Debug)]
struct Outcome {
    mcap: PathBuf,
    emulator_csv: PathBuf,
    emulator_stats: Option<serde_json::Value>,
    /// Daemon VmRSS at the start and the end, KiB.
    rss_kib: (Option<u64>, Option<u64>),
    /// Daemon CPU over the measured part of the run, % of one core.
    daemon_cpu_pct: Option<f64>,
    /// The core's and the emulator's, the same way.
    core_cpu_pct: Option<f64>,
    emulator_cpu_pct: Option<f64>,
    missed: u64,
    late: u64,
    measured_s: f64,
    logged: u64,
    expected: u64,
    dropped: u64,
    overruns: u64,
}

fn run_bench(a: &RunArgs, tag: &str, per_cycle: bool) -> anyhow::Result<Outcome> {
    std::fs::create_dir_all(&a.log_dir)?;
    let log_dir = std::path::absolute(&a.log_dir)?;
    let id = format!("rtt-{}-{tag}", std::process::id());
    let mut cfg = loopback_bench(&id, &log_dir)?;
    // as in the earlier figures: a host stall must not leave the rest of the run disabled
    cfg.supervision.latch_safe_state = false;
    cfg.log.per_cycle = per_cycle;
    cfg.hot_path = daemon::hot_path::HotPathSettings {
        core_spin_us: a.core_spin_us,
        daemon_spin_us: a.daemon_spin_us,
    };
    cfg.hot_path
        .validate()
        .map_err(|(f, why)| anyhow::anyhow!("{f}: {why}"))?;
    let emulator_csv = log_dir.join(format!("{id}-emulator-timestamps.csv"));
    // the emulator this process starts inherits it (its --timestamps flag)
    std::env::set_var("SPOOLBENCH_EMULATOR_TIMESTAMPS", &emulator_csv);
    let bench = BenchProcesses::start(&cfg, &id, a.rate_hz, a.delay_periods)?;
    let sc = Scenario {
        case: a.case,
        controller: a.controller.clone(),
        rate_hz: a.rate_hz,
        delay_periods: a.delay_periods,
        duration_s: Some(a.duration_s),
        name: Some(id.clone()),
        stimulus: None,
        axes: vec![],
    };
    let name = bench.api.start(&sc).context("starting the run")?;
    // the run's cycle count and its timing, as the daemon computes them
    let timing = sc.validate(0)?.timing;
    let cycles = timing.cycles_unchecked(a.duration_s);
    let warm = timing.cycles_unchecked(2.0).min(cycles / 10);
    let end_at = cycles.saturating_sub(timing.cycles_unchecked(1.0).min(cycles / 10));
    let deadline = Instant::now() + Duration::from_secs_f64(a.duration_s + 60.0);
    let (mut rss0, mut cpu0, mut t0) = (None, None, None);
    let pid = bench.daemon_pid();
    let emu_pid = bench.emulator_pid();
    let mut core_pid = None;
    // CPU seconds of (daemon, core, emulator)
    let cpus = |core: Option<u32>| [pid, core, emu_pid].map(|p| p.and_then(cpu_s));
    let (rss1, cpu1, t1) = loop {
        let st = bench.api.status()?;
        let c = st.cycle.unwrap_or(0);
        if t0.is_none() && c >= warm {
            core_pid = st.core_pid;
            rss0 = pid.and_then(rss_kib);
            cpu0 = Some(cpus(core_pid));
            t0 = Some(Instant::now());
        }
        if c >= end_at || st.current.is_none() || Instant::now() > deadline {
            break (pid.and_then(rss_kib), cpus(core_pid), Instant::now());
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let r = bench
        .api
        .wait_result(&name, Duration::from_secs(120))
        .context("the run's result")?;
    let emulator_stats = bench.stop();
    let measured_s = t0.map_or(0.0, |t0| (t1 - t0).as_secs_f64());
    let pct = |i: usize| match (cpu0.and_then(|c| c[i]), cpu1[i]) {
        (Some(a), Some(b)) if measured_s > 0.0 => Some(100.0 * (b - a) / measured_s),
        _ => None,
    };
    let (daemon_cpu_pct, core_cpu_pct, emulator_cpu_pct) = (pct(0), pct(1), pct(2));
    Ok(Outcome {
        mcap: r.mcap.clone(),
        emulator_csv,
        emulator_stats,
        rss_kib: (rss0, rss1),
        daemon_cpu_pct,
        core_cpu_pct,
        emulator_cpu_pct,
        missed: r.missed_feedback,
        late: r.late_feedback,
        measured_s,
        logged: r.cycles_logged,
        expected: r.cycles_expected,
        dropped: r.log_records_dropped,
        overruns: r.overruns,
    })
}

/// p50 / p99 / p99.9 / max of the last (whole-run) histogram of `kind`, ns: the upper edge of
/// the bucket holding each rank (the core's buckets are up to 3 % wide), the exact maximum.
fn hist_quantiles(run: &RunFile, kind: HistogramKind) -> Option<(u64, [u64; 4])> {
    let h: &HistogramRecord = run.histograms.iter().rev().find(|h| h.kind == kind)?;
    let total: u64 = h.counts.iter().sum();
    let q = |p| h.quantile_upper_ns(p);
    Some((total, [q(0.5), q(0.99), q(0.999), h.max_ns]))
}

fn mib(k: Option<u64>) -> String {
    k.map_or("?".into(), |k| format!("{:.1}", k as f64 / 1024.0))
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    match args.cmd {
        Cmd::Analyse {
            mcap,
            emulator_timestamps,
            emulator_stats,
        } => {
            let run = read_run(&mcap)?;
            let emu = emulator_timestamps
                .as_deref()
                .map(read_emulator_csv)
                .transpose()?;
            let stats = emulator_stats
                .as_deref()
                .map(|p| -> anyhow::Result<serde_json::Value> {
                    let text = std::fs::read_to_string(p)
                        .with_context(|| format!("reading {}", p.display()))?;
                    Ok(serde_json::from_str(&text)?)
                })
                .transpose()?;
            analyse(&run, emu.as_ref(), stats.as_ref());
        }
        Cmd::Run(a) => {
            let o = run_bench(&a, "run", true)?;
            println!(
                "# round_trip run: {} Hz, {} s, case {} {}, delay {}, UDP loopback; cycles logged {} of {}, \
                 overruns {}, log records dropped {}",
                a.rate_hz, a.duration_s, a.case, a.controller, a.delay_periods, o.logged, o.expected,
                o.overruns, o.dropped
            );
            let run = read_run(&o.mcap)?;
            let emu = read_emulator_csv(&o.emulator_csv).ok();
            let t = analyse(&run, emu.as_ref(), o.emulator_stats.as_ref());
            let w = run.summary.as_ref().map(|s| s.waits).unwrap_or_default();
            let pct = |c: Option<f64>| c.map_or("?".into(), |c| format!("{c:.1}"));
            let pair = |p: Option<(u64, u64)>| {
                p.map_or("? ?".into(), |(a, b)| format!("{} {}", us(a), us(b)))
            };
            // one line for scripts/bench/hot_path.sh: key=value, times in us
            println!(
                "# summary: rate_hz={} core_spin_us={} daemon_spin_us={} expected={} logged={} \
                 missed={} late={} overruns={} rt_p50_p99=\"{}\" sw_p50_p99=\"{}\" \
                 cpu_daemon={} cpu_core={} cpu_emulator={} core_spun={} core_blocked={} \
                 daemon_spun={} daemon_blocked={}",
                a.rate_hz,
                a.core_spin_us,
                a.daemon_spin_us,
                o.expected,
                o.logged,
                o.missed,
                o.late,
                o.overruns,
                pair(t.round_trip),
                pair(t.software),
                pct(o.daemon_cpu_pct),
                pct(o.core_cpu_pct),
                pct(o.emulator_cpu_pct),
                w.core_spun,
                w.core_blocked,
                w.daemon_spun,
                w.daemon_blocked
            );
        }
        Cmd::Logging(a) => {
            let on = run_bench(&a, "log-on", true)?;
            let off = run_bench(&a, "log-off", false)?;
            println!(
                "# logging on vs off: {} Hz, {} s each, case {} {}, delay {}, UDP loopback",
                a.rate_hz, a.duration_s, a.case, a.controller, a.delay_periods
            );
            println!(
                "| per-cycle logging | what | samples | p50 us | p99 us | p99.9 us | max us |"
            );
            println!("|---|---|---:|---:|---:|---:|---:|");
            let runs = [("on", read_run(&on.mcap)?), ("off", read_run(&off.mcap)?)];
            for (kind, what) in [
                (HistogramKind::WakeLatency, "core wake-up latency"),
                (HistogramKind::Exec, "core execution (wake -> command sent)"),
                (
                    HistogramKind::FeedbackRoundTrip,
                    "core CycleStart sent -> Feedback taken",
                ),
            ] {
                for (label, run) in &runs {
                    match hist_quantiles(run, kind) {
                        Some((n, [p50, p99, p999, max])) => println!(
                            "| {label} | {what} | {n} | {} | {} | {} | {} |",
                            us(p50),
                            us(p99),
                            us(p999),
                            us(max)
                        ),
                        None => println!("| {label} | {what} | 0 | | | | |"),
                    }
                }
            }
            println!();
            println!("| per-cycle logging | cycles logged / expected | overruns | log records dropped | MCAP MiB | daemon VmRSS start -> end MiB (over s) | daemon CPU % of one core |");
            println!("|---|---:|---:|---:|---:|---:|---:|");
            for (label, o) in [("on", &on), ("off", &off)] {
                let bytes = std::fs::metadata(&o.mcap).map_or(0, |m| m.len());
                println!(
                    "| {label} | {} / {} | {} | {} | {:.1} | {} -> {} ({:.0} s) | {} |",
                    o.logged,
                    o.expected,
                    o.overruns,
                    o.dropped,
                    bytes as f64 / (1 << 20) as f64,
                    mib(o.rss_kib.0),
                    mib(o.rss_kib.1),
                    o.measured_s,
                    o.daemon_cpu_pct.map_or("?".into(), |c| format!("{c:.1}"))
                );
            }
        }
    }
    Ok(())
}
