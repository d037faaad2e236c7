//! Benches started at the same moment do not collide: two `spoolbench run` into one log
//! directory, and two `spoolbench test` of one plan into one log directory, all pass, each
//! with a run log, a config and a daemon log of its own.
//!
//! The processes are the release build (`cargo build --release`, done by the test);
//! `SPOOLBENCH_TEST_BIN_DIR` points the test at another build (to show a build that collides).

mod support;
use support::{bin_dir, scratch};

use std::path::Path;
use std::process::{Command, Output};

/// Starts every command at once and waits for all.
fn all_at_once(cmds: Vec<Command>) -> Vec<Output> {
    let children: Vec<_> = cmds
        .into_iter()
        .map(|mut c| {
            c.stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    children
        .into_iter()
        .map(|c| c.wait_with_output().unwrap())
        .collect()
}

fn files_ending(dir: &Path, suffix: &str) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(suffix))
        .collect();
    v.sort();
    v
}

#[test]
fn two_runs_started_together_each_get_a_bench_of_their_own() {
    let dir = scratch("two-runs");
    let run = || {
        let mut c = Command::new(bin_dir().join("spoolbench"));
        c.current_dir(&dir).args([
            "run",
            "--case",
            "3",
            "--controller",
            "C1-pred",
            "--rate",
            "500",
            "--duration",
            "1",
        ]);
        c
    };
    let outs = all_at_once(vec![run(), run()]);
    let mut logs = Vec::new();
    for o in &outs {
        let err = String::from_utf8_lossy(&o.stderr);
        let row: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        // the run ended with a verdict (1: "fail", e.g. a loop a loaded host starved of
        // feedback: its misses are counted by cause in its log), not with an error (2)
        let verdict = err
            .split_once("(verdict ")
            .and_then(|(_, v)| v.split_once(')'))
            .map_or("?", |(v, _)| v);
        let expected = if verdict == "fail" { Some(1) } else { Some(0) };
        assert_eq!(o.status.code(), expected, "{} ({verdict}): {err}", o.status);
        assert_eq!(row[0]["controller"], "C1-pred");
        let log = err
            .lines()
            .find_map(|l| l.rsplit_once("log: ").map(|(_, p)| p.trim().to_owned()))
            .unwrap_or_else(|| panic!("no log path in {err}"));
        assert!(Path::new(&log).is_file(), "{log}");
        logs.push(log);
    }
    assert_ne!(logs[0], logs[1], "both runs wrote one log");
    let runs = dir.join("runs");
    assert_eq!(files_ending(&runs, ".mcap").len(), 2);
    let configs = files_ending(&runs, "-bench.toml");
    let daemon_logs = files_ending(&runs, "-daemon.log");
    assert_eq!(
        (configs.len(), daemon_logs.len()),
        (2, 2),
        "{configs:?} {daemon_logs:?}"
    );
    // each config names a bench of its own: id, API port, transport ports
    let read = |n: &str| -> daemon::BenchConfig {
        toml::from_str(&std::fs::read_to_string(runs.join(n)).unwrap()).unwrap()
    };
    let (a, b) = (read(&configs[0]), read(&configs[1]));
    assert_ne!(a.bench_id, b.bench_id);
    assert_ne!(a.api, b.api);
    assert_ne!(a.transport, b.transport);
    std::fs::remove_dir_all(&dir).unwrap();
}

const PLAN: &str = r#"
[plan]
name = "together"
bench = "bench"

[[step]]
name = "case3"
case = 3
controller = "C1-pred"
rate_hz = 500.0
delay_periods = 1.0
duration_s = 1.0
criteria = ["complete == 1"]
"#;

#[test]
fn two_plans_run_together_both_pass() {
    let dir = scratch("two-plans");
    std::fs::write(dir.join("together.toml"), PLAN).unwrap();
    let test = || {
        let mut c = Command::new(bin_dir().join("spoolbench"));
        c.current_dir(&dir).args(["test", "together.toml"]);
        c
    };
    let outs = all_at_once(vec![test(), test()]);
    for o in &outs {
        assert!(
            o.status.success(),
            "{}: {}\n{}",
            o.status,
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(String::from_utf8_lossy(&o.stdout).contains("1 pass, 0 fail"));
    }
    let logs = dir.join("runs/test-together");
    assert_eq!(
        files_ending(&logs, ".mcap"),
        ["together-case3-2.mcap", "together-case3.mcap"]
    );
    assert!(
        files_ending(&logs, ".claim").is_empty(),
        "claims are released"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
