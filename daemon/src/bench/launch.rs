//! Finding and starting the bench's processes: the sibling binaries of the current executable,
//! the core (started by the daemon, one per run), and signals to our own children by pid.

use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};

use anyhow::{bail, Context};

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

/// "exit status 0", "killed by signal 9".
pub fn describe_exit(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown exit".to_owned(),
    }
}

/// Starts the core for one run (stdout piped: its JSON summary).
pub fn spawn_core(
    cfg: &BenchConfig,
    sc: &ValidScenario,
    run_id: u64,
) -> anyhow::Result<tokio::process::Child> {
    let bin = match &cfg.core.binary {
        Some(b) => b.clone(),
        None => sibling_binary(CORE_BIN)?,
    };
    let c = &cfg.core;
    let mut cmd = tokio::process::Command::new(&bin);
    cmd.arg("--bench")
        .arg(&cfg.bench_id)
        .arg("--rate")
        .arg(sc.rate_hz.to_string())
        .arg("--controller")
        .arg(sc.controller.name())
        .arg("--case")
        .arg(sc.case.number().to_string())
        .arg("--duration")
        .arg(sc.duration_s.to_string())
        .arg("--delay")
        .arg(sc.delay_periods.to_string())
        .arg("--priority")
        .arg(c.priority.to_string())
        .arg("--feedback-deadline")
        .arg(c.feedback_deadline.to_string())
        .arg("--max-misses")
        .arg(c.max_misses.to_string())
        .arg("--start-lead-ms")
        .arg(c.start_lead_ms.to_string())
        .arg("--run-id")
        .arg(run_id.to_string());
    if let Some(cpu) = c.cpu {
        cmd.arg("--cpu").arg(cpu.to_string());
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .kill_on_drop(true);
    cmd.spawn()
        .with_context(|| format!("cannot start {}", bin.display()))
}
