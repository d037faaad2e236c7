//! `spoolbench-core`: the hard-periodic core process. Started once per run (by the daemon or the
//! CLI), it runs one controller per axis against the bench's iceoryx2 services for `--duration`, prints
//! a JSON summary on stdout, and exits 0; SIGINT/SIGTERM end the run early, just as cleanly.

use std::io::Write;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use clap::Parser;
use ipc_contract::{CoreArgs, CoreSummary, LatencySummary};
use rt_core::ports::CorePorts;
use rt_core::rt::{self, AxisLoop, LoopConfig};
use rt_setup::RtConfig;

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    // only an atomic store: async-signal-safe
    STOP.store(true, Ordering::Relaxed);
}

fn install_signal_handlers() -> Result<(), String> {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction with a valid handler and an empty mask; no SA_RESTART so
        // that a blocking wait returns EINTR and the loop sees the flag at once.
        let rc = unsafe {
            let mut sa: libc::sigaction = core::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as libc::sighandler_t;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, core::ptr::null_mut())
        };
        if rc != 0 {
            return Err(format!(
                "sigaction({sig}): {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    Ok(())
}

fn run(args: CoreArgs) -> Result<(), String> {
    let (kind, case) = (args.controller, args.case);
    // the run's timing, built once from --rate; the cycle count as the offline simulation
    // computes it, so the two runs line up
    let plan = args.run_plan()?;
    let run = plan.timing;
    // each axis's case, or stimulus (a CSV trajectory is read here, before the loop)
    let trajectories = (0..plan.axes)
        .map(|i| args.axis_trajectory(i))
        .collect::<Result<Vec<_>, String>>()?;
    // one controller instance per axis, all built before the loop (nothing allocated in it);
    // t_k = k * T exactly as the offline simulation computes it (bit-for-bit comparisons)
    let mut axes = trajectories
        .iter()
        .enumerate()
        .map(|(i, trajectory)| {
            let sample = move |k: u64| trajectory.sample(run.t_s(k));
            Ok(AxisLoop::new(args.axis_design(i)?.build()?, sample))
        })
        .collect::<Result<Vec<_>, String>>()?;
    let cfg = LoopConfig {
        run_id: args.run_id.unwrap_or_else(ipc_contract::default_run_id),
        total_cycles: Some(plan.cycles),
        feedback_deadline_fraction: args.feedback_deadline,
        max_consecutive_misses: args.max_misses,
        stats_every: args.stats_every,
        start_lead: Duration::from_millis(args.start_lead_ms),
        feedback_spin: Duration::from_micros(args.spin_us.into()),
        ..LoopConfig::new(run)
    };
    cfg.validate().map_err(|e| e.to_string())?;
    install_signal_handlers()?;

    let ports = CorePorts::open(&args.bench).map_err(|e| e.to_string())?;
    let rt_report = rt_setup::apply(&RtConfig {
        fifo_priority: (args.priority != 0).then_some(args.priority),
        cpu: args.cpu,
        lock_memory: !args.no_mlock,
        ..RtConfig::default()
    });
    rt_report.warn_if_degraded("spoolbench-core");

    let report =
        rt::run(&ports, &mut axes, &cfg, rt_report.bits(), &STOP).map_err(|e| e.to_string())?;

    let s = &report.stats;
    let summary = CoreSummary {
        bench: args.bench.clone(),
        run_id: report.run_id,
        controller: kind.name().to_string(),
        case: case.number(),
        rate_hz: run.rate_hz(),
        axes: plan.axes,
        reason: report.reason,
        last_cycle: report.last_cycle,
        cycles_run: s.cycles_run,
        overruns: s.overruns,
        skipped_cycles: s.skipped_cycles,
        missed_feedback: s.missed_feedback,
        stale_feedback: s.stale_feedback,
        future_feedback: s.future_feedback,
        safe_state_entries: s.safe_state_entries,
        controller_faults: s.controller_faults,
        ipc_errors: s.ipc_errors,
        feedback_spun: s.feedback_spun,
        feedback_blocked: s.feedback_blocked,
        wake_latency: LatencySummary::of(&s.wake_latency),
        exec: LatencySummary::of(&s.exec),
        feedback_rtt: LatencySummary::of(&s.feedback_rtt),
        rt: rt_report,
    };
    let json = serde_json::to_string(&summary).map_err(|e| format!("summary JSON: {e}"))?;
    // the daemon reading this may be gone (SIGKILLed): a closed pipe is reported, not a panic
    if let Err(e) = writeln!(std::io::stdout(), "{json}") {
        let _ = writeln!(
            std::io::stderr(),
            "spoolbench-core: summary not delivered: {e}"
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    // iceoryx2's own warnings (e.g. "no config file") are noise here; IOX2_LOG_LEVEL overrides
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match run(CoreArgs::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("spoolbench-core: {e}");
            ExitCode::from(2)
        }
    }
}
