//! `spoolbench replay` and `spoolbench sim --timing-from` on real bench runs (emulator, daemon,
//! core over CAN-over-UDP on loopback, `spoolbench run`): an undisturbed-as-the-host-allows
//! run and one per fault of the fault matrix (random loss, bursts, delay, stuck LVDT, silence).
//! Each must replay its controller bit for bit from the log and reproduce its /control offline
//! with its recorded timing, whatever the host's load made of the run (misses, late frames,
//! skipped cycles, safe states are all in the log).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};

/// One bench at a time: two would share the two CPUs and disturb each other's timing.
static SERIAL: Mutex<()> = Mutex::new(());

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is inside the workspace")
        .to_owned()
}

fn spoolbench() -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| daemon::launch::build_release_bins(&workspace_root()).unwrap())
        .join("spoolbench")
}

/// Runs case 3 with C1-pred at 1 kHz for 2 s with `faults` (the emulator's `[faults]` fields,
/// TOML; empty: none) and returns its log.
fn bench_run(tag: &str, faults: &str) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("spoolbench-replay-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut cmd = Command::new(spoolbench());
    cmd.args(["run", "--duration", "2", "--name", tag, "--log-dir"])
        .arg(dir.join("runs"));
    if !faults.is_empty() {
        let plan = dir.join("faults.toml");
        std::fs::write(&plan, faults).unwrap();
        cmd.arg("--faults").arg(&plan);
    }
    let out = cmd.output().expect("spoolbench run starts");
    let mcap = dir.join("runs").join(format!("{tag}.mcap"));
    // a fault may fail the run's verdict (exit 1); the log is what is checked here
    assert!(
        mcap.exists(),
        "no log from `spoolbench run` ({}):\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!(
        "{tag}: {}",
        String::from_utf8_lossy(&out.stderr)
            .lines()
            .find(|l| l.starts_with("run "))
            .unwrap_or("")
    );
    (dir, mcap)
}

/// `spoolbench ARGS`: its exit status and first line of output.
fn verdict(args: &[&str], mcap: &Path) -> (bool, String) {
    let out = Command::new(spoolbench())
        .args(args)
        .arg(mcap)
        .output()
        .expect("spoolbench starts");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text.trim().to_owned())
}

fn assert_reproduced(tag: &str, faults: &str) {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let (dir, mcap) = bench_run(tag, faults);
    let (ok, line) = verdict(&["replay"], &mcap);
    assert!(ok, "{tag}: replay: {line}");
    assert!(line.contains("reproduced from the log: yes"), "{line}");
    eprintln!("{tag}: {line}");
    let (ok, line) = verdict(&["sim", "--timing-from"], &mcap);
    assert!(ok, "{tag}: sim --timing-from: {line}");
    assert!(line.contains("recorded timing: yes"), "{line}");
    eprintln!("{tag}: {line}");
    // the report carries the replay verdict
    let (_, report) = verdict(&["report"], &mcap);
    assert!(
        report.contains("controller behaviour reproduced from the log: yes"),
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_plain_run_replays_and_reproduces_offline() {
    assert_reproduced("plain", "");
}

#[test]
fn a_run_with_random_feedback_loss_replays_and_reproduces_offline() {
    assert_reproduced(
        "loss",
        "seed = 42\n[loss]\ntarget = \"feedback\"\nrate = 0.02\nfrom_cycle = 300\ncycles = 1500\n",
    );
}

#[test]
fn a_run_with_loss_bursts_replays_and_reproduces_offline() {
    assert_reproduced(
        "bursts",
        "seed = 7\n[loss]\ntarget = \"feedback\"\nburst_rate = 0.002\nburst_frames = 20\n\
         from_cycle = 300\ncycles = 1500\n",
    );
}

#[test]
fn a_run_with_delayed_feedback_and_safe_states_replays_and_reproduces_offline() {
    // 5 ms late for 300 cycles: every feedback misses, the core goes safe, then recovers
    assert_reproduced(
        "delay",
        "[delay]\ntarget = \"feedback\"\ndelay_us = 5000\nfrom_cycle = 500\ncycles = 300\n",
    );
}

#[test]
fn a_run_with_a_stuck_lvdt_replays_and_reproduces_offline() {
    assert_reproduced("stuck", "[stuck_lvdt]\nfrom_cycle = 1000\n");
}

#[test]
fn a_run_with_a_silent_valve_replays_and_reproduces_offline() {
    assert_reproduced("silence", "[silence]\nfrom_cycle = 800\ncycles = 100\n");
}
