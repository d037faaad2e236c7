//! Finding and starting the bench's processes: the sibling binaries of the current executable,
//! the core (started by the daemon, one per run), and signals to our own children by pid.

use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};

use anyhow::{bail, Context};

use controllers::Actuator;
use ipc_contract::CoreArgs;

use super::config::BenchConfig;
use super::scenario::ValidScenario;

/// Core binary name.
pub const CORE_BIN: &str = "spoolbench-core";
/// Daemon binary name.
pub const DAEMON_BIN: &str = "spoolbench-daemon";
/// Plant emulator binary name.
pub const EMULATOR_BIN: &str = "spoolbench-plant-emulator";

/// `name` next to the current executable (for a test binary in `target/<profile>/deps`, also
/// one directory up).
pub fn sibling_binary(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find the current executable")?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    let mut tried = Vec::new();
    for d in [Some(dir), dir.parent()].into_iter().flatten() {
        let p = d.join(name);
        if p.is_file() {
            return Ok(p);
        }
        tried.push(p);
    }
    bail!(
        "{name} not found (looked for {}); build every binary of the workspace: \
         cargo build --release --workspace --bins",
        tried
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// The release directory of the workspace at `workspace_root` (`$CARGO_TARGET_DIR` honoured).
pub fn release_dir(workspace_root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root.join("target"))
        .join("release")
}

/// The release binaries for the tests that run the bench's processes, once per process:
/// `$SPOOLBENCH_TEST_BIN_DIR` if set (another build), else [`build_release_bins`] of this
/// workspace. Panics if the build fails (a test cannot run without it).
pub fn test_release_bins() -> &'static Path {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| match std::env::var_os("SPOOLBENCH_TEST_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => {
            let root = Path::new(env!("CARGO_MANIFEST_DIR"))
                .parent()
                .expect("daemon/ is inside the workspace");
            build_release_bins(root).unwrap_or_else(|e| panic!("{e:#}"))
        }
    })
}

/// Builds the bench's binaries in release (`cargo build --release --bins` of the daemon, core,
/// plant-emulator and cli packages) for tests that run the processes; returns [`release_dir`].
pub fn build_release_bins(workspace_root: &Path) -> anyhow::Result<PathBuf> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = std::process::Command::new(&cargo)
        .current_dir(workspace_root)
        .args(["build", "--release", "--bins"])
        .args([
            "-p",
            "daemon",
            "-p",
            "rt-core",
            "-p",
            "plant-emulator",
            "-p",
            "cli",
        ])
        .status()
        .with_context(|| format!("cannot run {cargo} build"))?;
    if !status.success() {
        bail!("cargo build --release of the bench binaries failed ({status})");
    }
    Ok(release_dir(workspace_root))
}

/// Sends `sig` to our own child `pid`.
pub fn signal_pid(pid: u32, sig: libc::c_int) {
    if let Ok(pid) = libc::pid_t::try_from(pid) {
        if pid > 0 {
            // SAFETY: plain syscall on the id of a process we started.
            unsafe {
                libc::kill(pid, sig);
            }
        }
    }
}

/// VmRSS of process `pid`, KiB (None when it is gone or /proc says nothing).
pub fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
}

/// Child pids of process `pid`, from every thread's `/proc/PID/task/TID/children` (the
/// daemon's core is a child of one of its threads).
pub fn children(pid: u32) -> Vec<u32> {
    let mut out = vec![];
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in tasks.flatten() {
            let text = std::fs::read_to_string(t.path().join("children")).unwrap_or_default();
            out.extend(
                text.split_whitespace()
                    .filter_map(|s| s.parse::<u32>().ok()),
            );
        }
    }
    out
}

/// "exit status 0", "killed by signal 9".
pub fn describe_exit(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown exit".to_owned(),
    }
}

/// The core's arguments for one run: the scenario, the `[core]` settings, and the device's
/// command path (`actuator`: its range and step, from the device profile's axis), which the
/// core's controller drives as its actuator.
pub fn core_args(
    cfg: &BenchConfig,
    sc: &ValidScenario,
    run_id: u64,
    actuator: &Actuator,
) -> CoreArgs {
    let c = &cfg.core;
    let first = &sc.named_axes[0].args;
    CoreArgs {
        rate_hz: sc.timing.rate_hz(),
        controller: first.controller,
        axes: sc.axes(),
        axis_specs: sc.named_axes[1..].iter().map(|a| a.args.clone()).collect(),
        params: first.params,
        case: first.case,
        stimulus: first.stimulus.clone(),
        duration_s: Some(sc.duration_s),
        delay_periods: sc.delay_periods,
        pilot_limit_v: actuator.limit_v,
        pilot_lsb_v: actuator.resolution_v,
        priority: c.priority,
        cpu: c.cpu,
        feedback_deadline: c.feedback_deadline,
        max_misses: c.max_misses,
        spin_us: cfg.hot_path.core_spin_us,
        start_lead_ms: c.start_lead_ms,
        run_id: Some(run_id),
        ..CoreArgs::new(&cfg.bench_id)
    }
}

/// Starts the core for one run with `args` (stdout piped: its JSON summary).
pub fn spawn_core(cfg: &BenchConfig, args: &CoreArgs) -> anyhow::Result<tokio::process::Child> {
    let bin = match &cfg.core.binary {
        Some(b) => b.clone(),
        None => sibling_binary(CORE_BIN)?,
    };
    let mut cmd = tokio::process::Command::new(&bin);
    cmd.args(args.to_args())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .kill_on_drop(true);
    cmd.spawn()
        .with_context(|| format!("cannot start {}", bin.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_core_gets_the_scenario_the_settings_and_the_bus_command_path() {
        use can_protocol::scale::PILOT_LSB_V;
        use can_protocol::PilotCommand;
        let cfg = BenchConfig::default();
        let timing = timing::RunTiming::new(2000.0).unwrap();
        let sc = ValidScenario {
            case: reference::Case::Two,
            controller: controllers::ControllerKind::C1Qs,
            timing,
            delay_periods: 0.5,
            duration_s: 1.5,
            cycles: 3000,
            name: "x".into(),
            stimulus: None,
            named_axes: crate::axes_settings::validate_scenario_axes(
                &[],
                &ipc_contract::AxisArgs {
                    controller: controllers::ControllerKind::C1Qs,
                    case: reference::Case::Two,
                    stimulus: None,
                    params: None,
                },
                2000.0,
            )
            .unwrap(),
        };
        let axis = crate::relay::spoolbench::SpoolbenchProfile::axis();
        let args = core_args(&cfg, &sc, 7, &axis.actuator);
        let argv = std::iter::once("spoolbench-core".to_string()).chain(args.to_args());
        let back = <CoreArgs as clap::Parser>::parse_from(argv);
        assert_eq!(back, args);
        assert_eq!(
            (back.rate_hz, back.duration_s, back.run_id),
            (2000.0, Some(1.5), Some(7))
        );
        assert_eq!(back.priority, cfg.core.priority);
        // the command path is the bus's, and the core's defaults are that same path
        let design = back.run_plan().unwrap().design;
        assert_eq!(design.actuator.limit_v, PilotCommand::PILOT_MAX_V);
        assert_eq!(design.actuator.resolution_v, PILOT_LSB_V);
        let defaults = CoreArgs::new("b").run_plan().unwrap().design;
        assert_eq!(defaults.actuator, design.actuator);
    }
}
