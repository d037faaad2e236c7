//! Shared harness of the fault tests: release binaries, a loopback bench whose emulator the test
//! starts, kills and restarts itself (with a fault plan in its TOML), and checks on process
//! exits and logs ("nothing panics").
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

use daemon::launch::{build_release_bins, release_dir};
use daemon::orchestrate::{loopback_bench, BenchProcesses};
use daemon::{BenchConfig, RunResult, Scenario};
use mcap_log::{read_run, RunFile};

pub const RATE_HZ: f64 = 1000.0;
pub const DELAY_PERIODS: f64 = 1.0;
/// The core's hold limit in these benches (`[core] max_misses`, set by [`Bench::new`]).
pub const MAX_MISSES: u32 = 10;

/// One bench at a time: two would share the two CPUs and disturb each other's timing.
static SERIAL: Mutex<()> = Mutex::new(());

pub fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("daemon/ is inside the workspace")
        .to_owned()
}

/// The release binaries (built once per test process: a debug emulator and controller miss
/// 1 kHz deadlines on a loaded host). `SPOOLBENCH_FAULTS_EMULATOR` may name another emulator
/// binary.
pub struct Bins {
    /// Directory with `spoolbench-daemon`, `spoolbench-core`, `spoolbench`.
    pub dir: PathBuf,
    pub emulator: PathBuf,
}

pub fn bins() -> &'static Bins {
    static BINS: OnceLock<Bins> = OnceLock::new();
    BINS.get_or_init(|| {
        let root = workspace_root();
        let dir = if std::env::var_os("SPOOLBENCH_FAULTS_NO_BUILD").is_none() {
            build_release_bins(&root).unwrap()
        } else {
            release_dir(&root)
        };
        let emulator = std::env::var_os("SPOOLBENCH_FAULTS_EMULATOR")
            .map(PathBuf::from)
            .unwrap_or_else(|| dir.join("spoolbench-plant-emulator"));
        Bins { dir, emulator }
    })
}

pub fn scratch_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("spoolbench-faults-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The paper's two spools as a bench names them: `hp` (slot 0) and `lp` (slot 1).
pub fn spool_axes() -> Vec<daemon::axes_settings::BenchAxis> {
    use daemon::axes_settings::BenchAxis;
    vec![
        BenchAxis {
            name: "hp".into(),
            slot: 0,
        },
        BenchAxis {
            name: "lp".into(),
            slot: 1,
        },
    ]
}

/// A run's two spools: `hp` on the scenario's controller, `lp` on C1-qs.
pub fn spool_scenario_axes() -> Vec<daemon::axes_settings::ScenarioAxis> {
    use daemon::axes_settings::ScenarioAxis;
    vec![
        ScenarioAxis {
            name: Some("hp".into()),
            ..Default::default()
        },
        ScenarioAxis {
            name: Some("lp".into()),
            controller: Some("C1-qs".into()),
            ..Default::default()
        },
    ]
}

pub fn scenario(name: &str, duration_s: f64) -> Scenario {
    Scenario {
        case: 3,
        controller: "C1-pred".into(),
        rate_hz: RATE_HZ,
        delay_periods: DELAY_PERIODS,
        duration_s: Some(duration_s),
        name: Some(name.into()),
        stimulus: None,
        axes: vec![],
    }
}

/// An emulator process the test owns.
pub struct Emulator {
    child: Option<Child>,
    pub log: PathBuf,
    pub stats: PathBuf,
}

impl Emulator {
    /// Starts the emulator on `transport` with `toml` as its config file (e.g. a `[faults]`
    /// table).
    pub fn start(dir: &Path, tag: &str, transport: &str, toml: &str) -> Self {
        Self::start_at(dir, tag, transport, toml, Some(RATE_HZ))
    }

    /// As [`Emulator::start`], with `--rate` (the only rate it serves) or without it (it takes
    /// the rate each run announces).
    pub fn start_at(
        dir: &Path,
        tag: &str,
        transport: &str,
        toml: &str,
        rate_hz: Option<f64>,
    ) -> Self {
        let config = dir.join(format!("{tag}-plant.toml"));
        std::fs::write(&config, toml).unwrap();
        let log = dir.join(format!("{tag}-emulator.log"));
        let stats = dir.join(format!("{tag}-emulator-stats.json"));
        let _ = std::fs::remove_file(&stats);
        let mut cmd = Command::new(&bins().emulator);
        cmd.arg("--transport").arg(transport);
        if let Some(r) = rate_hz {
            cmd.arg("--rate").arg(r.to_string());
        }
        let child = cmd
            .arg("--delay")
            .arg(DELAY_PERIODS.to_string())
            .arg("--config")
            .arg(&config)
            .arg("--stats")
            .arg(&stats)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .expect("cannot start the emulator");
        Self {
            child: Some(child),
            log,
            stats,
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// Its exit status once it has exited by itself, waiting up to `timeout`.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let child = self.child.as_mut()?;
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(s)) = child.try_wait() {
                self.child = None;
                return Some(s);
            }
            if Instant::now() > deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// SIGTERM (it prints its counters), then its exit status and counters.
    pub fn stop(&mut self) -> (Option<ExitStatus>, Option<serde_json::Value>) {
        let status = self.child.take().map(|mut c| {
            // SAFETY: kill() on our own child's pid.
            unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
            let deadline = Instant::now() + Duration::from_secs(5);
            loop {
                if let Ok(Some(s)) = c.try_wait() {
                    break s;
                }
                if Instant::now() > deadline {
                    let _ = c.kill();
                    break c.wait().unwrap();
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        });
        let stats = std::fs::read_to_string(&self.stats)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
        (status, stats)
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A loopback bench: the daemon (and through it the core) from the release build, the emulator
/// left to the test.
pub struct Bench {
    pub dir: PathBuf,
    pub cfg: BenchConfig,
    /// The emulator's transport URL.
    pub emulator_transport: String,
}

impl Bench {
    pub fn new(tag: &str) -> Self {
        let dir = scratch_dir(tag);
        let mut cfg = loopback_bench(&format!("faults-{tag}-{}", std::process::id()), &dir)
            .expect("loopback bench");
        let emu = cfg.emulator.take().expect("loopback bench has an emulator");
        // the hold limit the matrix is written for, whatever the loopback default is
        cfg.core.max_misses = MAX_MISSES;
        Self {
            dir,
            cfg,
            emulator_transport: emu.transport,
        }
    }

    pub fn emulator(&self, tag: &str, toml: &str) -> Emulator {
        Emulator::start(&self.dir, tag, &self.emulator_transport, toml)
    }

    /// An emulator with `--rate rate_hz`, or (None) one that takes each run's rate.
    pub fn emulator_at(&self, tag: &str, toml: &str, rate_hz: Option<f64>) -> Emulator {
        Emulator::start_at(&self.dir, tag, &self.emulator_transport, toml, rate_hz)
    }

    pub fn daemon(&self, tag: &str) -> BenchProcesses {
        BenchProcesses::start_from(&self.cfg, tag, RATE_HZ, DELAY_PERIODS, Some(&bins().dir))
            .expect("bench start")
    }
}

/// Runs `sc` and reads its log.
pub fn run(daemon: &BenchProcesses, sc: &Scenario) -> (RunResult, RunFile) {
    let r = daemon
        .api
        .run(sc, Duration::from_secs(60))
        .expect("the run finishes");
    let log = read_run(&r.mcap).expect("the run log is readable");
    (r, log)
}

/// No log of the bench says a thread panicked.
pub fn assert_no_panic(logs: &[&Path]) {
    for p in logs {
        let text = std::fs::read_to_string(p).unwrap_or_default();
        assert!(
            !text.contains("panicked"),
            "{} reports a panic:\n{text}",
            p.display()
        );
    }
}

/// The exit status of a process that should have ended by itself, cleanly.
/// Ends a run's bench: the daemon stopped, then the emulator; neither panicked and the emulator
/// exited cleanly. The emulator's exit counters.
pub fn stop_bench(daemon: BenchProcesses, emu: &mut Emulator) -> serde_json::Value {
    let daemon_log = daemon.daemon_log.clone();
    drop(daemon);
    let (status, stats) = emu.stop();
    assert_no_panic(&[&daemon_log, &emu.log]);
    assert_clean_exit("emulator", status);
    stats.expect("emulator exit counters")
}

pub fn assert_clean_exit(what: &str, status: Option<ExitStatus>) {
    let s = status.unwrap_or_else(|| panic!("{what} did not exit"));
    assert!(s.success(), "{what} exited with {s}");
}

/// Reads `stats[key]` as u64.
pub fn stat(stats: &serde_json::Value, path: &[&str]) -> u64 {
    let mut v = stats;
    for k in path {
        v = &v[*k];
    }
    v.as_u64()
        .unwrap_or_else(|| panic!("emulator stats lack {path:?}: {stats}"))
}

/// Maximal runs of consecutive cycles satisfying `pred`, as (first cycle, length).
pub fn runs_of(log: &RunFile, pred: impl Fn(&mcap_log::CycleRecord) -> bool) -> Vec<(u64, u64)> {
    let mut out = vec![];
    let mut cur: Option<(u64, u64)> = None;
    for c in &log.cycles {
        if pred(c) {
            cur = Some(match cur {
                Some((s, n)) => (s, n + 1),
                None => (c.cycle, 1),
            });
        } else if let Some(r) = cur.take() {
            out.push(r);
        }
    }
    out.extend(cur);
    out
}

/// The hold rule on the /control log: a stretch of cycles without fresh feedback holds the
/// last command (enabled, flagged stale) for at most `MAX_MISSES` cycles; after that the
/// command is the safe one (disabled). Returns the longest enabled-stale stretch.
pub fn assert_hold_limit(log: &RunFile) -> u64 {
    let held = runs_of(log, |c| c.stale && c.enabled);
    let longest = held.iter().map(|r| r.1).max().unwrap_or(0);
    assert!(
        longest <= u64::from(MAX_MISSES),
        "the last command was held for {longest} cycles (limit {MAX_MISSES}): {held:?}"
    );
    longest
}

pub fn event_count(log: &RunFile, code: &str) -> u64 {
    log.events
        .iter()
        .filter(|e| e.code.as_str() == code)
        .count() as u64
}

/// The PilotCommands the daemon sent, from the raw frames of the log.
pub fn pilot_commands_sent(log: &RunFile) -> Vec<can_protocol::PilotCommand> {
    pilot_commands_sent_timed(log)
        .into_iter()
        .map(|(_, c)| c)
        .collect()
}

/// The PilotCommands the daemon sent with their send times (CLOCK_MONOTONIC ns, the clock of
/// the log's events).
pub fn pilot_commands_sent_timed(log: &RunFile) -> Vec<(u64, can_protocol::PilotCommand)> {
    use can_protocol::{decode_unchecked, CanFrame, CanId, Message};
    log.frames
        .iter()
        .filter(|f| f.direction == mcap_log::Direction::Tx && !f.extended)
        .filter(|f| f.id == u32::from(can_protocol::spec::PILOT_COMMAND.id))
        .filter_map(|f| {
            let frame = CanFrame::new_data(CanId::Standard(f.id as u16), f.data()).ok()?;
            match decode_unchecked(&frame) {
                Ok((Message::PilotCommand(c), _)) => Some((f.t_monotonic_ns, c)),
                _ => None,
            }
        })
        .collect()
}

/// Every feedback the core missed has exactly one cause, each counted where it is seen (the
/// core's own count on one side, the relay's causes on the other): no timing tolerance.
pub fn assert_missed_explained(tag: &str, log: &RunFile) {
    let s = log.summary.as_ref().unwrap();
    assert_eq!(
        s.missed_feedback,
        s.missed_triggers_unsent
            + s.missed_core_late
            + s.late_frames
            + s.missed_feedback_rejected
            + s.missed_feedback_missing
            + s.missed_at_end,
        "{tag}: the core's misses and their causes disagree"
    );
    assert_eq!(event_count(log, "missed_unexplained"), 0, "{tag}");
}

/// The cycle of the first "the core commands the safe state" event at or after `from`.
pub fn first_core_safe_state(log: &RunFile, from: u64) -> Option<u64> {
    log.events
        .iter()
        .filter(|e| e.cycle >= from && e.code.as_str() == "safe_state")
        .find(|e| e.text.contains("the core commands the safe state"))
        .map(|e| e.cycle)
}

/// The cycle of the first trip of the frozen-position check (either cause) at or after
/// `from`: the relay's latch from then on, whatever the core commands.
pub fn first_sensor_trip(log: &RunFile, from: u64) -> Option<u64> {
    log.events
        .iter()
        .filter(|e| e.cycle >= from)
        .find(|e| matches!(e.code.as_str(), "sensor_stuck" | "sensor_saturated"))
        .map(|e| e.cycle)
}
